"""
Reference trajectories (17) from twice differentiable curves ``(xr(t), yr(t))``.

Each trajectory gives, at any time ``t`` [s] on the trajectory clock (vectorised over arrays
of times), the reference pose ``xr, yr, thr``, the reference controls ``vr, wr`` of (17) and
the derivatives ``xr', yr', xr'', yr''`` that the DFL law (24) needs.  A trajectory is
described by a kind and numbers (:class:`p3at_nmpc.config.SharedConfig`), never by code.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from .config import SharedConfig

__all__ = ['ReferencePoint', 'Trajectory', 'Circle', 'FigureEight', 'ArcSpline', 'OnSpline',
           'Waypoints', 'Standstill', 'make_trajectory']


@dataclass(frozen=True)
class ReferencePoint:
    """The reference (17) at one time or at an array of times (every field the same shape)."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    w: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    ddx: np.ndarray
    ddy: np.ndarray

    def pose(self) -> np.ndarray:
        """``[xr, yr, thr]`` with a trailing axis of 3."""
        return np.stack([self.x, self.y, self.theta], axis=-1)

    def controls(self) -> np.ndarray:
        """``[vr, wr]`` with a trailing axis of 2."""
        return np.stack([self.v, self.w], axis=-1)


class Trajectory:
    """A reference trajectory; subclasses give the position and its two time derivatives."""

    #: Time after which the trajectory repeats [s]; ``inf`` for an open curve.
    period: float = float('inf')

    def _derivatives(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """Return ``x, y, x', y', x'', y''`` at times ``t``."""
        raise NotImplementedError

    def __call__(self, t: float | np.ndarray) -> ReferencePoint:
        """Evaluate the reference (17) at time(s) ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        x, y, dx, dy, ddx, ddy = self._derivatives(t)
        v2 = dx * dx + dy * dy
        v = np.sqrt(v2)
        moving = v2 > 1e-12
        w = np.where(moving, (ddy * dx - ddx * dy) / np.where(moving, v2, 1.0), 0.0)
        theta = self._heading(t, dx, dy, moving)
        return ReferencePoint(x, y, theta, v, w, dx, dy, ddx, ddy)

    def positions(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the reference positions ``xr, yr`` at time(s) ``t`` only (half the cost)."""
        x, y, *_ = self._derivatives(np.asarray(t, dtype=float))
        return x, y

    def _heading(self, t: np.ndarray, dx: np.ndarray, dy: np.ndarray,
                 moving: np.ndarray) -> np.ndarray:
        """Return the reference heading thr = atan2(yr', xr') (17)."""
        return np.arctan2(dy, dx)

    def nearest_time(self, point: np.ndarray, around: float, resolution: float = 0.02) -> float:
        """
        Return the time whose reference position lies nearest to ``point`` (2,).

        Searched within half a period of ``around`` (a minute either way of an open curve),
        never before 0, every ``resolution`` seconds.
        """
        half = 0.5 * self.period if np.isfinite(self.period) else 60.0
        times = np.arange(max(0.0, around - half), around + half + resolution, resolution)
        r = self(times)
        return float(times[int(np.argmin(np.hypot(r.x - point[0], r.y - point[1])))])

    def path(self, samples: int = 200, duration: float | None = None) -> np.ndarray:
        """Return ``samples`` reference poses (samples, 3) over one period (or ``duration``)."""
        span = duration if duration is not None else self.period
        if not np.isfinite(span):
            raise ValueError('an open trajectory needs a duration for its path')
        return self(np.linspace(0.0, span, samples)).pose()


class _Periodic(Trajectory):
    """A closed curve of size ``radius`` about ``center`` at angular rate ``W = speed / R``."""

    def __init__(self, center: tuple[float, float], radius: float, speed: float) -> None:
        """Place the curve of size ``radius`` [m] about ``center``, run at ``speed`` [m/s]."""
        self.cx, self.cy = float(center[0]), float(center[1])
        self.radius = float(radius)
        self.omega = float(speed) / self.radius
        self.period = 2.0 * np.pi / self.omega


class Circle(_Periodic):
    """``xr = cx + R cos(W t)``, ``yr = cy + R sin(W t)``, ``W = speed / R`` (anticlockwise)."""

    def _derivatives(self, t):
        r, om = self.radius, self.omega
        c, s = np.cos(om * t), np.sin(om * t)
        return (self.cx + r * c, self.cy + r * s, -r * om * s, r * om * c,
                -r * om * om * c, -r * om * om * s)


class FigureEight(_Periodic):
    """``xr = cx + R sin(W t)``, ``yr = cy + R sin(W t) cos(W t)``, ``W = speed / R``."""

    def _derivatives(self, t):
        r, om = self.radius, self.omega
        s1, c1 = np.sin(om * t), np.cos(om * t)
        s2, c2 = np.sin(2.0 * om * t), np.cos(2.0 * om * t)
        return (self.cx + r * s1, self.cy + 0.5 * r * s2, r * om * c1, r * om * c2,
                -r * om * om * s1, -2.0 * r * om * om * s2)


class ArcSpline:
    """
    A C2 cubic spline through points, parametrised by its arc length ``s`` [m].

    With ``X(u)`` the spline in its chord parameter ``u``, the unit tangent is
    ``X_s = X' / |X'|`` and ``X_ss = (X'' - (X'.X'') X' / |X'|^2) / |X'|^2``; a trajectory
    that runs along it with ``s(t)`` has ``xr' = X_s s'`` and ``xr'' = X_ss s'^2 + X_s s''``
    (17).  Periodic when ``closed``; otherwise natural at an end, or clamped to a heading
    there (``start_heading``, ``end_heading`` [rad]).
    """

    def __init__(self, points: np.ndarray, closed: bool = False,
                 start_heading: float | None = None, end_heading: float | None = None) -> None:
        """Fit the spline through ``points`` (n, 2) [m]; ValueError if it cannot be."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(pts) < 2 or (closed and len(pts) < 3):
            raise ValueError(f'a spline needs at least {3 if closed else 2} points')
        if closed and np.hypot(*(pts[0] - pts[-1])) > 1e-9:
            pts = np.vstack([pts, pts[:1]])
        chords = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chords < 1e-9):
            raise ValueError('consecutive points must differ')
        u_knots = np.concatenate([[0.0], np.cumsum(chords)])
        if closed:
            bc: Any = 'periodic'
        else:
            bc = (_end_condition(start_heading), _end_condition(end_heading))
        self._spline = CubicSpline(u_knots, pts, bc_type=bc)
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        u_fine = np.linspace(0.0, u_knots[-1], max(4096, 32 * len(u_knots)))
        speed_u = np.hypot(*self._d1(u_fine).T)
        if np.any(speed_u < 1e-6):
            raise ValueError('the spline has a cusp; move the points apart')
        s_fine = np.concatenate([[0.0], np.cumsum(
            0.5 * (speed_u[1:] + speed_u[:-1]) * np.diff(u_fine))])
        self._u_of_s = CubicSpline(s_fine, u_fine)
        self.length = float(s_fine[-1])
        self.closed = closed
        self.knots = np.interp(u_knots, u_fine, s_fine)  # the points' arc lengths [m]

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``X, X_s, X_ss`` (each ``s.shape + (2,)``) at arc lengths ``s`` (clipped)."""
        if self.closed:
            s = np.mod(s, self.length)
        u = self._u_of_s(np.clip(s, 0.0, self.length))
        p, d1, d2 = self._spline(u), self._d1(u), self._d2(u)
        norm2 = np.sum(d1 * d1, axis=-1)[..., None]
        tangent = d1 / np.sqrt(norm2)
        normal = (d2 - np.sum(d1 * d2, axis=-1)[..., None] * d1 / norm2) / norm2
        return p, tangent, normal

    def position(self, s: np.ndarray) -> np.ndarray:
        """Return ``X`` alone (``s.shape + (2,)``) at arc lengths ``s`` (clipped)."""
        if self.closed:
            s = np.mod(s, self.length)
        return self._spline(self._u_of_s(np.clip(s, 0.0, self.length)))

    def curvature(self, s: np.ndarray) -> np.ndarray:
        """Return the signed curvature ``X_s x X_ss`` [1/m] at arc lengths ``s``."""
        _, d1, d2 = self.at(s)
        return d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]


def _end_condition(heading: float | None) -> tuple[int, tuple[float, float]]:
    """Return a natural end condition (no heading), or one clamped to ``heading``."""
    if heading is None:
        return (2, (0.0, 0.0))
    return (1, (math.cos(heading), math.sin(heading)))


class OnSpline(Trajectory):
    """A trajectory along an :class:`ArcSpline`; subclasses give ``s(t), s'(t), s''(t)``."""

    spline: ArcSpline

    def _arc(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the arc length ``s`` and its derivatives ``s', s''`` at times ``t``."""
        raise NotImplementedError

    def _derivatives(self, t):
        s, ds, dds = self._arc(t)
        p, d1, d2 = self.spline.at(s)
        vel = d1 * ds[..., None]
        acc = d2 * (ds ** 2)[..., None] + d1 * dds[..., None]
        return (p[..., 0], p[..., 1], vel[..., 0], vel[..., 1], acc[..., 0], acc[..., 1])

    def positions(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the reference positions ``xr, yr`` at time(s) ``t`` only."""
        p = self.spline.position(self._arc(np.asarray(t, dtype=float))[0])
        return p[..., 0], p[..., 1]

    def _heading(self, t, dx, dy, moving):
        """
        Return the spline's tangent direction (also where the reference stands still).

        Where it moves (``s' > 0``) the velocity lies along the tangent: no second
        evaluation of the spline.
        """
        if np.all(moving):
            return np.arctan2(dy, dx)
        tangent = self.spline.at(self._arc(t)[0])[1]
        return np.where(moving, np.arctan2(dy, dx), np.arctan2(tangent[..., 1], tangent[..., 0]))


class Waypoints(OnSpline):
    """
    An :class:`ArcSpline` through waypoints, run at a constant ``speed`` (``s = speed t``).

    The spline is periodic when ``closed`` (the trajectory then repeats); an open curve stops
    at its last point (vr = 0 there, heading held).
    """

    def __init__(self, xs, ys, speed: float, closed: bool = True) -> None:
        """Fit the spline through ``(xs, ys)`` [m], run at ``speed`` [m/s]."""
        pts = np.column_stack([np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)])
        if len(pts) < 3:
            raise ValueError('a waypoint trajectory needs at least 3 points')
        try:
            self.spline = ArcSpline(pts, closed)
        except ValueError as err:
            raise ValueError(f'waypoints: {err}') from None
        self.length = self.spline.length
        self.speed = float(speed)
        self.closed = closed
        self.duration = self.length / self.speed
        self.period = self.duration if closed else float('inf')

    def _arc(self, t):
        s = self.speed * t
        moving = np.ones_like(s) if self.closed else (s < self.length).astype(float)
        return s, self.speed * moving, np.zeros_like(s)

    def path(self, samples: int = 200, duration: float | None = None) -> np.ndarray:
        """Return the reference poses over the whole curve (or ``duration``)."""
        return super().path(samples, duration if duration is not None else self.duration)


class Standstill(Trajectory):
    """A reference that stands at ``pose`` [x, y, theta] (a path-following loop's waiting)."""

    def __init__(self, pose) -> None:
        """Stand at ``pose``."""
        self.pose = np.asarray(pose, dtype=float).reshape(3)

    def _derivatives(self, t):
        zero = np.zeros_like(t)
        return (zero + self.pose[0], zero + self.pose[1], zero, zero, zero, zero)

    def _heading(self, t, dx, dy, moving):
        return np.zeros_like(t) + self.pose[2]

    def path(self, samples: int = 200, duration: float | None = None) -> np.ndarray:
        """Return the one pose (1, 3)."""
        return self.pose[None, :].copy()


def make_trajectory(config: SharedConfig) -> Trajectory:
    """Build the trajectory named by ``trajectory.kind`` from the shared configuration."""
    if config.trajectory_kind == 'circle':
        return Circle(config.trajectory_center, config.trajectory_radius,
                      config.trajectory_speed)
    if config.trajectory_kind == 'figure_eight':
        return FigureEight(config.trajectory_center, config.trajectory_radius,
                           config.trajectory_speed)
    if config.trajectory_kind == 'path':  # the route comes later, on ``plan``
        return Standstill(config.initial_estimate)
    return Waypoints(config.trajectory_waypoints_x, config.trajectory_waypoints_y,
                     config.trajectory_speed, config.trajectory_closed)

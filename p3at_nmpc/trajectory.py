"""
Reference trajectories (17) from twice differentiable curves ``(xr(t), yr(t))``.

Each trajectory gives, at any time ``t`` [s] on the trajectory clock (vectorised over arrays
of times), the reference pose ``xr, yr, thr``, the reference controls ``vr, wr`` of (17) and
the derivatives ``xr', yr', xr'', yr''`` that the DFL law (24) needs.  A trajectory is
described by a kind and numbers (:class:`p3at_nmpc.config.SharedConfig`), never by code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from .config import SharedConfig

__all__ = ['ReferencePoint', 'Trajectory', 'Circle', 'FigureEight', 'Waypoints',
           'make_trajectory']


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


class Waypoints(Trajectory):
    """
    A C2 cubic spline through waypoints, re-parametrised by arc length at ``speed``.

    The spline is periodic when ``closed`` (the trajectory then repeats); an open curve stops
    at its last point (vr = 0 there, heading held).  With ``X(u)`` the spline in its chord
    parameter ``u`` and ``s = speed * t`` the arc length, ``u'(t) = speed / |X'(u)|`` and
    ``u''(t) = -speed^2 (X'.X'') / |X'|^4``, so ``xr' = X' u'`` and
    ``xr'' = X'' u'^2 + X' u''``.
    """

    def __init__(self, xs, ys, speed: float, closed: bool = True) -> None:
        """Fit the spline through ``(xs, ys)`` [m], run at ``speed`` [m/s]."""
        pts = np.column_stack([np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)])
        if len(pts) < 3:
            raise ValueError('a waypoint trajectory needs at least 3 points')
        if closed and np.hypot(*(pts[0] - pts[-1])) > 1e-9:
            pts = np.vstack([pts, pts[:1]])
        chords = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chords < 1e-9):
            raise ValueError('consecutive waypoints must differ')
        u_knots = np.concatenate([[0.0], np.cumsum(chords)])
        self._spline = CubicSpline(u_knots, pts, bc_type='periodic' if closed else 'natural')
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        u_fine = np.linspace(0.0, u_knots[-1], 64 * len(u_knots) * 16)
        speed_u = np.hypot(*self._d1(u_fine).T)
        if np.any(speed_u < 1e-6):
            raise ValueError('the waypoint spline has a cusp; move the waypoints apart')
        s_fine = np.concatenate([[0.0], np.cumsum(
            0.5 * (speed_u[1:] + speed_u[:-1]) * np.diff(u_fine))])
        self._u_of_s = CubicSpline(s_fine, u_fine)
        self.length = float(s_fine[-1])
        self.speed = float(speed)
        self.closed = closed
        self.duration = self.length / self.speed
        self.period = self.duration if closed else float('inf')
        self._end_heading = float(np.arctan2(*self._d1(u_knots[-1])[::-1]))

    def _derivatives(self, t):
        s = self.speed * t
        if self.closed:
            s = np.mod(s, self.length)
        ended = s >= self.length
        u = self._u_of_s(np.clip(s, 0.0, self.length))
        p, d1, d2 = self._spline(u), self._d1(u), self._d2(u)
        norm2 = np.sum(d1 * d1, axis=-1)
        du = self.speed / np.sqrt(norm2)
        ddu = -self.speed ** 2 * np.sum(d1 * d2, axis=-1) / norm2 ** 2
        vel = d1 * du[..., None]
        acc = d2 * (du ** 2)[..., None] + d1 * ddu[..., None]
        vel = np.where(ended[..., None], 0.0, vel)
        acc = np.where(ended[..., None], 0.0, acc)
        return (p[..., 0], p[..., 1], vel[..., 0], vel[..., 1], acc[..., 0], acc[..., 1])

    def _heading(self, t, dx, dy, moving):
        return np.where(moving, np.arctan2(dy, dx), self._end_heading)

    def path(self, samples: int = 200, duration: float | None = None) -> np.ndarray:
        """Return the reference poses over the whole curve (or ``duration``)."""
        return super().path(samples, duration if duration is not None else self.duration)


def make_trajectory(config: SharedConfig) -> Trajectory:
    """Build the trajectory named by ``trajectory.kind`` from the shared configuration."""
    if config.trajectory_kind == 'circle':
        return Circle(config.trajectory_center, config.trajectory_radius,
                      config.trajectory_speed)
    if config.trajectory_kind == 'figure_eight':
        return FigureEight(config.trajectory_center, config.trajectory_radius,
                           config.trajectory_speed)
    return Waypoints(config.trajectory_waypoints_x, config.trajectory_waypoints_y,
                     config.trajectory_speed, config.trajectory_closed)

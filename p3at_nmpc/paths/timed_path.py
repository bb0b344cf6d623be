"""
A route in time: the reference (17) along a spline through a planner's poses.

A planner's path is a route, not a schedule.  :class:`TimedPath` runs an
:class:`~p3at_nmpc.trajectory.ArcSpline` through it with a speed profile ``v(s)`` over the
arc length ``s``:

- ``v(s) <= speed`` (the nominal ``trajectory.speed``, at most ``limits.v_max``);
- ``v(s) <= w_limit / |kappa(s)|``: the reference's turn rate ``wr = kappa v`` stays within
  ``w_limit`` (a fraction of ``limits.w_max``, so that the controller has room to correct);
- ``|dv/dt| <= a_max``: ``v(s)^2`` changes by at most ``2 a_max`` per metre, forwards from
  the robot's speed ``v0`` at the start and backwards from rest at the goal.

With the speed constant-accelerated between grid points (``ds`` apart), the time of each
grid point follows exactly (``2 ds / (v_i + v_i+1)``) and so do ``s(t), s'(t) = v`` and
``s''(t) = dv/dt`` between them; :class:`~p3at_nmpc.trajectory.ArcSpline` turns those into
``xr, yr, thr, vr, wr`` and the derivatives that the NMPC (23) and the DFL law (24) read:
neither controller knows that its reference came from a planner.

Both envelopes are cumulative minima (``v_i^2 = min_j (vlim_j^2 + 2 a |s_i - s_j|)`` over
the grid points behind, or ahead), so a profile of 20,000 points costs a few milliseconds.
:class:`StampedPath` instead keeps the schedule that the poses' stamps give (a monotone
interpolation of arc length against time).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.interpolate import PchipInterpolator

from ..trajectory import ArcSpline, OnSpline

__all__ = ['ProfileLimits', 'speed_profile', 'TimedPath', 'StampedPath']

#: Spacing of the profile's grid [m], and the most points it has (a longer route: coarser).
GRID_SPACING = 0.01
GRID_POINTS = 20_001


@dataclass(frozen=True)
class ProfileLimits:
    """The bounds of a speed profile."""

    speed: float  # the nominal speed [m/s]
    a_max: float  # the bound on |dv/dt| [m/s^2]
    w_limit: float  # the bound on the reference's |wr| = |kappa| v [rad/s]

    def __post_init__(self) -> None:
        """Refuse bounds that leave no motion."""
        if not (self.speed > 0.0 and self.a_max > 0.0 and self.w_limit > 0.0):
            raise ValueError(f'speed profile bounds must be positive: {self}')


def speed_profile(s: np.ndarray, curvature: np.ndarray, limits: ProfileLimits,
                  v0: float = 0.0) -> np.ndarray:
    """
    Return the speeds ``v`` [m/s] at the grid of arc lengths ``s`` (increasing, from 0).

    ``v[0] = v0`` (the robot's speed, kept even where it exceeds the bounds: a speed cannot
    jump), ``v[-1] = 0`` (rest at the goal), the module text's bounds in between.
    """
    s = np.asarray(s, dtype=float)
    kappa = np.abs(np.asarray(curvature, dtype=float))
    padded = np.concatenate([kappa[:1], kappa, kappa[-1:]])
    kappa = np.maximum.reduce([padded[:-2], kappa, padded[2:]])  # both intervals of a point
    with np.errstate(divide='ignore'):
        v_lim = np.minimum(limits.speed, limits.w_limit / kappa)
    v_lim[0] = max(float(v0), 0.0)
    v_lim[-1] = 0.0
    two_a = 2.0 * limits.a_max
    forward = np.minimum.accumulate(v_lim ** 2 - two_a * s) + two_a * s
    backward = (np.minimum.accumulate((v_lim ** 2 + two_a * s)[::-1]) - two_a * s[::-1])[::-1]
    v2 = np.minimum(forward, backward)
    v2[0] = v_lim[0] ** 2
    return np.sqrt(np.maximum(v2, 0.0))


class _OnRoute(OnSpline):
    """A trajectory along a route's spline that ends at rest at its last point."""

    duration: float

    @property
    def length(self) -> float:
        """Return the route's arc length [m]."""
        return self.spline.length

    def remaining(self, t: float) -> float:
        """Return the arc length [m] left from the reference at time ``t`` to the goal."""
        return float(self.spline.length - self._arc(np.asarray(float(t)))[0])

    def nearest_time(self, point: np.ndarray, around: float, resolution: float = 0.02) -> float:
        """Return the time (within the route's duration) nearest to ``point``."""
        times = np.arange(0.0, self.duration + resolution, resolution)
        r = self(times)
        return float(times[int(np.argmin(np.hypot(r.x - point[0], r.y - point[1])))])

    def path(self, samples: int = 200, duration: float | None = None) -> np.ndarray:
        """Return ``samples`` reference poses from the start to the goal (or ``duration``)."""
        return self(np.linspace(0.0, duration if duration is not None else self.duration,
                                samples)).pose()


class TimedPath(_OnRoute):
    """A route's spline run with the speed profile of the module text."""

    def __init__(self, spline: ArcSpline, limits: ProfileLimits, v0: float = 0.0) -> None:
        """Time ``spline`` within ``limits``, starting at speed ``v0`` [m/s]."""
        self.spline = spline
        self.limits = limits
        n = int(min(GRID_POINTS, max(2, math.ceil(spline.length / GRID_SPACING) + 1)))
        self.s = np.linspace(0.0, spline.length, n)
        self.v = speed_profile(self.s, spline.curvature(self.s), limits, v0)
        ds = np.diff(self.s)
        self.t = np.concatenate([[0.0], np.cumsum(2.0 * ds / np.maximum(
            self.v[1:] + self.v[:-1], 1e-12))])
        self._a = (self.v[1:] ** 2 - self.v[:-1] ** 2) / (2.0 * ds)
        self.duration = float(self.t[-1])

    def _arc(self, t):
        i = np.clip(np.searchsorted(self.t, t, side='right') - 1, 0, len(self._a) - 1)
        tau = np.clip(t - self.t[i], 0.0, None)
        a = self._a[i]
        v = np.maximum(self.v[i] + a * tau, 0.0)
        s = np.minimum(self.s[i] + self.v[i] * tau + 0.5 * a * tau * tau, self.s[i + 1])
        ended = t >= self.duration
        return (np.where(ended, self.spline.length, s), np.where(ended, 0.0, v),
                np.where(ended, 0.0, a))


class StampedPath(_OnRoute):
    """A route's spline run on the schedule of its poses' stamps (``path.use_stamps``)."""

    def __init__(self, spline: ArcSpline, times: np.ndarray) -> None:
        """Reach the spline's knots at ``times`` [s] (increasing, from 0)."""
        times = np.asarray(times, dtype=float)
        if times.shape != spline.knots.shape or np.any(np.diff(times) <= 0.0):
            raise ValueError("the poses' stamps must increase, one per pose")
        self.spline = spline
        self._s = PchipInterpolator(times - times[0], spline.knots, extrapolate=False)
        self._ds = self._s.derivative(1)
        self._dds = self._s.derivative(2)
        self.duration = float(times[-1] - times[0])

    def _arc(self, t):
        inside = (t >= 0.0) & (t <= self.duration)
        tc = np.clip(t, 0.0, self.duration)
        s = np.where(t > self.duration, self.spline.length, np.nan_to_num(self._s(tc)))
        return (s, np.where(inside, np.nan_to_num(self._ds(tc)), 0.0),
                np.where(inside, np.nan_to_num(self._dds(tc)), 0.0))

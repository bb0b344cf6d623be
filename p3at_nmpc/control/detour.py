"""
The DFL's obstacle detour (paper section IV.B, Fig. 2), planned from the robot's state.

The paper replaces the reference while it is within ``r_o + d1 + d2`` of an obstacle by a
path along the circle of radius ``r_o + d1`` from ``p1`` to ``p2``, after which the original
reference resumes.  Placed by where the *reference* is, that detour steers a robot that is
off its reference -- still converging from its start, lagging after a stop, pushed aside --
straight into the obstacle: the law (24) pulls it towards a target on the far side.  Here
the detour is placed by where the *robot* is:

- **When** (:func:`needs_detour`): the robot is inside the zone ``||p - p_o|| < r_o + d1 +
  d2`` and the obstacle stands in its way: the nominal reference comes inside ``r_o + d1``
  within the time the robot takes to cross the zone, or the segment from the robot to the
  point it is pulled to passes inside ``r_o + d1``.
- **From** ``p1`` = the robot's position, with the robot's velocity, at the trigger time
  ``t1``, **to** ``p2`` = the nominal reference at ``t2``: the time the nominal leaves the
  zone after passing the obstacle (or now, if it is past it already), stretched when the
  robot, lagging, could not cover the detour by then at 1.5 times the nominal speed; ``p2``
  is then the nominal further on, so the robot rejoins the reference on time.
- **Round** the side with the shorter turn about the centre; when both are about as long
  (a robot heading at the centre), the obstacle is passed on the right of the robot's way
  (anticlockwise about the centre), unless the robot already turns about it the other way.

The path runs in polar coordinates ``(rho, phi)`` about ``p_o``:

- ``phi(s)``, ``s = (t - t1) / (t2 - t1)``, is the cubic Hermite curve from ``p1``'s angle to
  ``p2``'s (on the chosen side) with the robot's and the nominal's angular rates at the ends;
- ``rho`` falls (or rises) from the robot's radius to ``r_o + d1`` as a cubic Hermite ramp that
  starts with the robot's radial speed and ends flat, stays there, and ramps to the nominal's
  radius at ``t2`` likewise.  A ramp that starts moving towards ``r_o + d1`` reaches it within
  ``sigma |b'| <= 3`` of its length and never crosses it; so from a robot outside ``r_o + d1``
  the path never comes closer than ``d1`` to the obstacle surface -- unless the robot is so
  close and so fast inwards that stopping its radial motion in the shortest ramp (0.5 s, so
  that the law tracks a bounded acceleration) carries it a little across.

Position and velocity equal the robot's at ``t1`` and the nominal's at ``t2``, so the law (24)
is kicked neither when the detour starts nor when the reference resumes.

The same idea hands the robot to the DFL from another controller (the hybrid's NMPC, which
leaves the robot some decimetres behind its reference past an obstacle): a :class:`Rejoin`
(:func:`plan_rejoin`) runs from the robot's position and velocity at ``t1`` to the nominal's
at ``t2``, a cubic Hermite curve in x and y, so that the law starts on its target instead of
pulling at the whole error with its lightly damped gains.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

import numpy as np

from ..obstacles import Obstacle

__all__ = ['Detour', 'Rejoin', 'needs_detour', 'plan_detour', 'plan_rejoin',
           'segment_distance']

#: ``times (K,) -> (positions (K, 2), velocities (K, 2))`` of the nominal reference.
Nominal = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

#: Two turns about the centre this close in length [rad] are a tie, decided by the rule above.
_TIE = math.pi / 6.0
#: A robot turns about the centre "already" when its tangential speed is this share of v.
_TURNING = 0.2
#: A detour is stretched in time when its length would need more than this times the speed.
_STRETCH = 1.5
#: A radial ramp lasts at least this long [s]: the law (24) tracks a bounded acceleration.
_SHORTEST_RAMP = 0.5


@dataclass(frozen=True)
class Detour:
    """A reference replacement round one obstacle from ``t1`` to ``t2`` (see the module text)."""

    center: tuple[float, float]
    r_inner: float  # r_o + d1
    t1: float
    t2: float
    rho: tuple[float, float, float, float]  # rho(t1), rho(t2), rho'(t1), rho'(t2) [m, m/s]
    phi: tuple[float, float, float, float]  # phi(t1), phi(t2), phi'(t1), phi'(t2) [rad, rad/s]

    def point(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (each (2,)) of the detour at time ``t``."""
        span = self.t2 - self.t1
        s = min(max((t - self.t1) / span, 0.0), 1.0)
        phi1, phi2, dphi1, dphi2 = self.phi
        phi, phi_s, phi_ss = _hermite(s, phi1, phi2, dphi1 * span, dphi2 * span)
        rho, rho_s, rho_ss = self._radius(s, span)
        e = np.array([math.cos(phi), math.sin(phi)])
        e_perp = np.array([-e[1], e[0]])
        position = np.asarray(self.center) + rho * e
        velocity = (rho_s * e + rho * phi_s * e_perp) / span
        acceleration = ((rho_ss - rho * phi_s ** 2) * e +
                        (2.0 * rho_s * phi_s + rho * phi_ss) * e_perp) / span ** 2
        return position, velocity, acceleration

    def _radius(self, s: float, span: float) -> tuple[float, float, float]:
        """``rho, drho/ds, d2rho/ds2``: ramp in, hold ``r_inner``, ramp out (module text)."""
        rho1, rho2, rate1, rate2 = self.rho
        shortest = min(0.5, _SHORTEST_RAMP / span)
        ramp_in = _Ramp(rho1 - self.r_inner, rate1 * span, shortest)
        ramp_out = _Ramp(rho2 - self.r_inner, -rate2 * span, shortest)
        if s < ramp_in.length:
            b, b_s, b_ss = ramp_in(s)
            return self.r_inner + b, b_s, b_ss
        if s > 1.0 - ramp_out.length:
            b, b_s, b_ss = ramp_out(1.0 - s)
            return self.r_inner + b, -b_s, b_ss
        return self.r_inner, 0.0, 0.0


class _Ramp:
    """``height * b(u / length)``: a cubic Hermite from (height, slope) at 0 to (0, 0)."""

    def __init__(self, height: float, slope: float, shortest: float) -> None:
        self.height = height
        self.slope = slope / height if abs(height) > 1e-9 else 0.0  # of b, per unit u
        self.length = max(min(0.5, 3.0 / -self.slope), shortest) if self.slope < 0.0 else 0.5

    def __call__(self, u: float) -> tuple[float, float, float]:
        if abs(self.height) <= 1e-9:
            return 0.0, 0.0, 0.0
        b, b_u, b_uu = _hermite(u / self.length, 1.0, 0.0, self.length * self.slope, 0.0)
        return (self.height * b, self.height * b_u / self.length,
                self.height * b_uu / self.length ** 2)


@dataclass(frozen=True)
class Rejoin:
    """A reference from the robot's state at ``t1`` to the nominal's at ``t2`` (module text)."""

    t1: float
    t2: float
    start: tuple[float, float, float, float]  # x, y, x', y' at t1 [m, m/s]
    end: tuple[float, float, float, float]  # the nominal's at t2

    def point(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (each (2,)) of the path at time ``t``."""
        span = self.t2 - self.t1
        s = min(max((t - self.t1) / span, 0.0), 1.0)
        out = [_hermite(s, self.start[i], self.end[i], self.start[2 + i] * span,
                        self.end[2 + i] * span) for i in (0, 1)]
        return (np.array([out[0][0], out[1][0]]), np.array([out[0][1], out[1][1]]) / span,
                np.array([out[0][2], out[1][2]]) / span ** 2)


def plan_rejoin(robot: np.ndarray, velocity: np.ndarray, nominal: Nominal, t: float,
                duration: float) -> Rejoin:
    """Return the :class:`Rejoin` from the robot at ``t`` to the nominal at ``t + duration``."""
    (p2,), (v2,) = nominal(np.array([t + duration]))
    return Rejoin(float(t), float(t + duration), (*map(float, robot), *map(float, velocity)),
                  (*map(float, p2), *map(float, v2)))


def _hermite(s: float, p0: float, p1: float, m0: float, m1: float
             ) -> tuple[float, float, float]:
    """Evaluate the cubic Hermite curve on [0, 1] and its first two derivatives at ``s``."""
    s2, s3 = s * s, s * s * s
    value = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 +
             (s3 - s2) * m1)
    first = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 +
             (3 * s2 - 2 * s) * m1)
    second = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1)
    return value, first, second


def segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Return the distance from point ``c`` to the segment ``a``-``b``."""
    d = b - a
    length2 = float(d @ d)
    s = 0.0 if length2 <= 0.0 else min(max(float((c - a) @ d) / length2, 0.0), 1.0)
    return float(np.hypot(*(a + s * d - c)))


def needs_detour(obstacle: Obstacle, robot: np.ndarray, target: np.ndarray,
                 nominal: Nominal, t: float, d1: float, d2: float, speed: float,
                 resolution: float = 0.05) -> bool:
    """
    Whether the robot at ``robot`` (2,), pulled towards ``target`` (2,), must detour at ``t``.

    See the module text; ``speed`` [m/s] sets how far ahead the nominal is looked at.
    """
    center = obstacle.center
    r_inner = obstacle.radius + d1
    r_outer = r_inner + d2
    if float(np.hypot(*(robot - center))) >= r_outer:
        return False
    if segment_distance(robot, target, center) < r_inner:
        return True
    ahead = min(2.0 * r_outer / max(speed, 0.05), 20.0)
    positions, _ = nominal(t + np.arange(0.0, ahead + resolution, resolution))
    return bool(np.min(np.hypot(*(positions - center).T)) < r_inner)


def _exit_time(nominal: Nominal, center: np.ndarray, r_outer: float, t: float,
               max_duration: float, resolution: float) -> float | None:
    """
    Return when the nominal leaves the zone after passing the obstacle (``t``: past it).

    The first time at or after ``t`` at which the nominal is outside ``r_outer`` and moving
    away from the centre, refined where it crosses ``r_outer`` (to within 1e-6 of
    ``resolution``); None if it does not happen within ``max_duration``.  The grid is
    searched in windows of :data:`_WINDOW` points, so that the cost follows the time to the
    exit, not ``max_duration`` (a route's reference costs some microseconds a point).
    """
    times = t + np.arange(0.0, max_duration + resolution, resolution)
    before = None  # the distance at the point before the window
    for start in range(0, len(times), _WINDOW):
        end = min(start + _WINDOW + 1, len(times))  # one point on, for "moving away"
        positions, _ = nominal(times[start:end])
        dist = np.hypot(*(positions - center).T)
        away = np.diff(dist) >= 0.0
        if end == len(times):
            away = np.append(away, True)
        candidates = np.flatnonzero((dist[:len(away)] >= r_outer) & away)
        if candidates.size:
            k = int(candidates[0])
            previous = dist[k - 1] if k > 0 else before
            if previous is None or previous >= r_outer:
                return float(times[start + k])
            return _crossing(nominal, center, r_outer, float(times[start + k - 1]),
                             float(times[start + k]))
        before = dist[len(away) - 1]
    return None


#: Grid points per window of :func:`_exit_time` (5 s at the default resolution).
_WINDOW = 250


def _crossing(nominal: Nominal, center: np.ndarray, r_outer: float, lo: float,
              hi: float) -> float:
    """Return the first time in ``[lo, hi]`` the nominal is outside ``r_outer`` (+1e-6 span)."""
    for _ in range(4):  # each round narrows the span 32-fold
        times = np.linspace(lo, hi, 33)
        positions, _ = nominal(times)
        outside = np.flatnonzero(np.hypot(*(positions - center).T) >= r_outer)
        k = int(outside[0]) if outside.size else 32
        lo, hi = float(times[max(k - 1, 0)]), float(times[k])
    return hi


def _polar(q: np.ndarray, velocity: np.ndarray) -> tuple[float, float, float, float]:
    """Return ``rho, phi, rho', phi'`` of a point ``q`` (relative to the centre) moving."""
    rho = max(float(np.hypot(*q)), 1e-9)
    phi = math.atan2(q[1], q[0])
    return (rho, phi, float(q @ velocity) / rho,
            float(q[0] * velocity[1] - q[1] * velocity[0]) / (rho * rho))


def plan_detour(obstacle: Obstacle, robot: np.ndarray, velocity: np.ndarray,
                nominal: Nominal, t: float, d1: float, d2: float, speed: float,
                max_duration: float = 120.0, resolution: float = 0.02) -> Detour | None:
    """
    Plan the :class:`Detour` round ``obstacle`` from the robot's position and velocity at ``t``.

    ``nominal(times)`` gives the nominal reference's positions and velocities; ``speed``
    [m/s] is the speed at which the detour should be driven (the nominal's, at least a
    little).  Returns None when the nominal does not leave the zone within ``max_duration``
    (no detour can rejoin it).
    """
    center = obstacle.center
    r_inner = obstacle.radius + d1
    t_exit = _exit_time(nominal, center, r_inner + d2, t, max_duration, resolution)
    if t_exit is None:
        return None
    rho1, phi1, rate1, turn1 = _polar(robot - center, velocity)
    speed = max(speed, 0.05)

    def towards(t2: float) -> tuple[tuple[float, float, float, float], float, float]:
        (p2,), (v2,) = nominal(np.array([t2]))
        end = _polar(p2 - center, v2)
        sweep = _sweep(phi1, end[1], turn1 * rho1, float(np.hypot(*velocity)))
        return end, sweep, abs(sweep) * r_inner + abs(rho1 - r_inner) + abs(end[0] - r_inner)

    t2 = max(t_exit, t + 1e-3)
    for _ in range(4):  # stretch the detour until it can be driven at the speed
        end, sweep, length = towards(t2)
        needed = t + length / (_STRETCH * speed)
        if needed <= t2 + 1e-9:
            break
        t2 = needed
    end, sweep, _ = towards(t2)
    rho2, phi2, rate2, turn2 = end
    return Detour((float(center[0]), float(center[1])), r_inner, t, t2,
                  (rho1, rho2, rate1, rate2), (phi1, phi1 + sweep, turn1, turn2))


def _sweep(phi1: float, phi2: float, tangential: float, speed: float) -> float:
    """Return the signed turn about the centre from ``phi1`` to ``phi2`` (module text)."""
    ccw = math.fmod(phi2 - phi1, 2.0 * math.pi)
    if ccw < 0.0:
        ccw += 2.0 * math.pi
    cw = ccw - 2.0 * math.pi
    if abs(ccw - math.pi) >= _TIE:
        return ccw if ccw < math.pi else cw
    if abs(tangential) > _TURNING * speed and tangential < 0.0:
        return cw
    return ccw

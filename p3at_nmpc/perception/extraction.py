"""
Circular obstacles found in one laser scan: clean, segment, fit a circle, place it in odom.

1. :func:`clean_scan` refuses a scan whose geometry is wrong (:class:`ScanRefused`, one line)
   and keeps the valid returns, counting what it drops by kind (REP-117): NaN (an erroneous
   reading), below ``range_min`` or ``-inf`` (too close), above ``range_max`` or ``+inf`` (no
   return), and beyond the range perception uses (``obstacles.scan.max_range``).
2. :func:`segment` splits the returns into clusters with the adaptive breakpoint detector of
   Borges & Aldon (2004, "Line extraction in 2D range images for mobile robotics", J. Intell.
   Robot. Syst. 40: 267-297): consecutive returns ``p_{k-1}``, ``p_k``, ``dphi`` apart, belong
   to one surface while

       ||p_k - p_{k-1}|| <= D_max = r_{k-1} sin(dphi) / sin(lambda - dphi) + 3 sqrt(2) sigma_r,

   the distance at which a surface seen at the shallowest incidence ``lambda`` would put the
   next return, plus three standard deviations of the difference of two noisy ranges
   (Borges & Aldon add ``3 sigma_r``: at 0.5 deg and 0.01 m noise that split a 0.6 m disc
   0.4 m from the laser, 147 returns, in 5 % of the scans, this in 0.7 %, and the join of
   step 4 mends those); the threshold grows with the range.  A ray
   between them that saw nothing or something too close (free space, another object) always
   splits; NaN rays are bridged.
3. :func:`fit_circle` fits a circle to a cluster: the algebraic fit of Kasa (1976, least
   squares on ``x^2 + y^2 + D x + E y + F = 0``, in coordinates centred and scaled on the
   cluster), then Gauss-Newton steps on the geometric distances ``|p_k - c| - r``.
4. :func:`find_circles` keeps a circle only if it passes, in this order (the reason of a
   refusal is counted):

   - ``wall``: the circle must explain the cluster better than the best straight line (total
     least squares) by ``SSR_line - SSR_circle >= (wall_sigmas sigma_r)^2``.  On a straight
     surface both residuals are noise and the difference is ``sigma^2`` times a chi-square of
     one degree of freedom (or less: the noise across an oblique wall is below ``sigma_r``):
     at the default 4.5 sigma a wall gives a circle with probability below 7e-6 per cluster
     (measured over 3,352 wall clusters: at most 3.0 sigma).  A wall therefore gives no
     circle, whatever radius the fit would return (a nearly straight cluster fits a huge
     radius, refused next anyway);
   - ``radius``: ``radius_min <= r <= radius_max``;
   - ``in_front``: the robot sees the near side of a cylinder, so the centre lies *behind* the
     visible surface, farther from the laser than the returns' mean range (a concave arc,
     the inside of a corner, is not an obstacle seen from outside);
   - ``residual``: the RMS geometric residual at most ``fit_tolerance`` (a convex corner, two
     objects in one cluster).

   Two circles of neighbouring clusters whose centres lie inside each other's disc are one
   obstacle whose arc the detector split (two solid cylinders cannot overlap so): they are
   refitted as one, with the returns between them (counted ``joined``); should the joint
   circle be refused, the circle of more returns stays.

5. :func:`extract` places each circle in odom from the robot pose and the laser mount, and
   drops (``on_robot``) a circle whose centre lies within its radius of the robot's or the
   laser's position: the robot is never inside what it sees, so such a circle is a phantom.

Numbers: every input float is handled (NaN, +-inf, subnormal, 1e308): a scan whose geometry
cannot be read is refused; otherwise the returns used lie within ``max_range`` of the laser,
so the fits only ever see bounded, finite points.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import math
from typing import Any, NamedTuple, Sequence

import numpy as np

from .config import PerceptionConfig
from .laser import laser_pose
from ..config import WORLD

__all__ = ['MAX_RAYS', 'MIN_INCREMENT', 'ScanRefused', 'Returns', 'Circle', 'clean_scan',
           'segment', 'fit_circle', 'find_circles', 'extract']

#: A scan of more rays is refused: 10,000 is 0.036 deg over a full turn.
MAX_RAYS = 10_000
#: The smallest angle increment accepted [rad] (0.06 mm between rays at 60 m).
MIN_INCREMENT = 1e-6
#: Gauss-Newton steps of the geometric circle fit (it converges in two or three).
_GN_STEPS = 5
#: A Gauss-Newton step this small (in units of the cluster's RMS spread: 0.1 mm for a
#: 0.1 m cluster, a hundredth of the range noise) ends the iteration.
_GN_CONVERGED = 1e-3
#: A cluster whose points all lie within this of their mean is degenerate [m].
_TINY = 1e-6


class ScanRefused(ValueError):
    """A scan whose geometry cannot be read; the message is one line."""


@dataclass(frozen=True)
class Returns:
    """
    The valid returns of one scan, in ray order, and what was dropped.

    ``index`` is each return's ray number, ``angles`` its angle in the laser frame [rad],
    ``ranges`` its range [m]; ``blocked[k]`` says that a ray between returns ``k`` and
    ``k + 1`` saw nothing, something too close or something beyond the range used, so the two
    are not one surface.  The counts are of rays: ``nan``, ``too_close`` (below
    ``range_min``, ``-inf``), ``no_return`` (above ``range_max``, ``+inf``), ``far`` (valid,
    but beyond the range used).
    """

    index: np.ndarray
    angles: np.ndarray
    ranges: np.ndarray
    blocked: np.ndarray
    nan: int = 0
    too_close: int = 0
    no_return: int = 0
    far: int = 0
    rays: int = 0  # the scan's ray count: returns at ray 0 or rays - 1 lie on its edges

    @property
    def points(self) -> np.ndarray:
        """Return the returns as points in the laser frame, shape (n, 2) [m]."""
        return self.ranges[:, None] * np.column_stack([np.cos(self.angles),
                                                       np.sin(self.angles)])

    def count_into(self, counts: Counter) -> None:
        """Add the dropped rays to ``counts`` by kind."""
        for kind in ('nan', 'too_close', 'no_return', 'far'):
            counts[kind] += getattr(self, kind)


class Circle(NamedTuple):
    """A detected obstacle: ``centre`` (2,) [m], ``radius`` [m], from ``n_points`` returns."""

    centre: np.ndarray
    radius: float
    n_points: int


def _number(name: str, value: Any) -> float:
    """Return ``value`` as a finite float, or refuse the scan naming it."""
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ScanRefused(f'{name} is not a number: {_text(value)}') from None
    if not math.isfinite(number):
        raise ScanRefused(f'{name} is not finite: {number}')
    return number


def _text(value: Any) -> str:
    """Return a short one-line repr (for messages)."""
    text = ' '.join(repr(value).split())
    return text if len(text) <= 60 else text[:60] + '...'


def _check_geometry(n: int, angle_min: float, angle_increment: float, range_min: float,
                    range_max: float, angle_max: float | None, max_points: int) -> None:
    """Refuse the scan geometry of :func:`clean_scan` (see there)."""
    if angle_increment < MIN_INCREMENT:
        raise ScanRefused(f'angle_increment {angle_increment:.6g} rad is below '
                          f'{MIN_INCREMENT:g} (rays must go counter-clockwise)')
    if abs(angle_min) > 2.0 * math.pi:
        raise ScanRefused(f'angle_min {angle_min:.6g} rad is outside [-2 pi, 2 pi]')
    if range_min < 0.0 or range_min >= range_max:
        raise ScanRefused(f'range interval [{range_min:.6g}, {range_max:.6g}] m is empty or '
                          'negative')
    if n > max_points:
        raise ScanRefused(f'{n} rays: more than {max_points}')
    if (n - 1) * angle_increment > 2.0 * math.pi + 1e-6:
        raise ScanRefused(f'{n} rays at {angle_increment:.6g} rad span more than a full turn')
    if angle_max is not None:
        steps = (angle_max - angle_min) / angle_increment
        expected = round(steps) + 1 if abs(steps) < 1e9 else None
        if expected is None or abs(n - expected) > 1:
            raise ScanRefused(f'{n} rays, but angle_min {angle_min:.6g} to angle_max '
                              f'{angle_max:.6g} at {angle_increment:.6g} rad makes '
                              f'{"too many" if expected is None else expected}')


def clean_scan(ranges: Any, angle_min: float, angle_increment: float, range_min: float,
               range_max: float, angle_max: float | None = None, max_points: int = MAX_RAYS,
               usable_range: float = math.inf) -> Returns:
    """
    Return the valid returns of a ``sensor_msgs/LaserScan``'s fields, or refuse the scan.

    Ray ``k`` points at ``angle_min + k angle_increment``.  Refused (:class:`ScanRefused`):
    a non-finite or non-numeric field; an increment below :data:`MIN_INCREMENT` (zero,
    negative); ``|angle_min| > 2 pi``; ``range_min < 0`` or ``range_min >= range_max``; ranges
    that are not a flat list of numbers; more than ``max_points`` rays, or rays spanning more
    than a full turn; with ``angle_max`` given, a ray count that differs by more than one
    from ``round((angle_max - angle_min) / angle_increment) + 1``.  Returns between
    ``range_min`` and ``range_max`` (inclusive) are valid; those beyond ``usable_range`` are
    counted ``far`` and treated as no return.
    """
    angle_min = _number('angle_min', angle_min)
    angle_increment = _number('angle_increment', angle_increment)
    range_min = _number('range_min', range_min)
    range_max = _number('range_max', range_max)
    if angle_max is not None:
        angle_max = _number('angle_max', angle_max)
    try:
        r = np.asarray(ranges, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ScanRefused(f'ranges are not numbers: {_text(ranges)}') from None
    if r.ndim != 1:
        raise ScanRefused(f'ranges must be a flat list, got shape {r.shape}')
    _check_geometry(r.size, angle_min, angle_increment, range_min, range_max, angle_max,
                    max_points)
    nan = np.isnan(r)
    too_close = r < range_min
    no_return = r > range_max
    valid = ~(nan | too_close | no_return)
    far = valid & (r > usable_range)
    valid &= ~far
    index = np.flatnonzero(valid)
    seen_between = np.cumsum(too_close | no_return | far)
    return Returns(index=index, angles=angle_min + angle_increment * index, ranges=r[index],
                   blocked=np.diff(seen_between[index]) > 0, nan=int(nan.sum()),
                   too_close=int(too_close.sum()), no_return=int(no_return.sum()),
                   far=int(far.sum()), rays=int(r.size))


def segment(returns: Returns, config: PerceptionConfig) -> list[slice]:
    """
    Split the returns into clusters: slices of consecutive returns of one surface.

    The adaptive breakpoint detector of Borges & Aldon (module text) with ``lambda =
    breakpoint_lambda`` and ``sigma_r = range_sigma``; a blocked gap always splits, and so
    does an angular gap of ``lambda`` or more.
    """
    n = returns.ranges.size
    if n == 0:
        return []
    points = returns.points
    step = np.hypot(*np.diff(points, axis=0).T)
    dphi = np.diff(returns.angles)
    lam = config.breakpoint_lambda
    with np.errstate(divide='ignore', invalid='ignore'):
        d_max = (returns.ranges[:-1] * np.sin(dphi) / np.sin(lam - dphi)
                 + 3.0 * math.sqrt(2.0) * config.range_sigma)
    breaks = returns.blocked | (dphi >= lam) | ~(step <= d_max)
    edges = np.concatenate([[0], np.flatnonzero(breaks) + 1, [n]])
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _geometric_residuals(u: np.ndarray, v: np.ndarray,
                         p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the distances ``|(u, v)_k - c|`` and residuals ``|...| - r`` for ``p = (c, r)``."""
    d = np.hypot(u - p[0], v - p[1])
    return d, d - p[2]


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float, float, float] | None:
    """
    Fit a circle to points (n, 2), n >= 3: ``(centre, radius, SSR_circle, SSR_line)``.

    In coordinates ``(u, v)`` centred on the points' mean and scaled by their RMS spread,
    Kasa's fit ``u^2 + v^2 = 2 a u + 2 b v + c`` has ``c = mean(u^2 + v^2)`` and

        [S_uu S_uv; S_uv S_vv] [a; b] = 1/2 [sum u (u^2 + v^2); sum v (u^2 + v^2)],

    ``r^2 = c + a^2 + b^2``; then at most :data:`_GN_STEPS` Gauss-Newton steps on the
    geometric residuals (a step that does not lower their sum of squares, or one below
    :data:`_GN_CONVERGED`, ends the iteration).  ``SSR_line`` is the best straight line's
    residual sum of squares (the smaller eigenvalue of the scatter matrix), for the wall test.
    None when the points are degenerate (within :data:`_TINY` of one place, or on one line)
    or the fit is not finite.
    """
    mean = points.mean(axis=0)
    x, y = points[:, 0] - mean[0], points[:, 1] - mean[1]
    sxx, syy, sxy = float(x @ x), float(y @ y), float(x @ y)
    n = len(x)
    ssr_line = max(0.5 * (sxx + syy) - math.hypot(0.5 * (sxx - syy), sxy), 0.0)
    scale = math.sqrt((sxx + syy) / n)
    if not scale > _TINY:
        return None
    u, v = x / scale, y / scale
    suu, svv, suv = sxx / scale ** 2, syy / scale ** 2, sxy / scale ** 2
    det = suu * svv - suv * suv
    if not det > 1e-12 * n * n:  # collinear (suu + svv = n)
        return None
    zz = u * u + v * v
    bu, bv = 0.5 * float(u @ zz), 0.5 * float(v @ zz)
    a, b = (bu * svv - bv * suv) / det, (bv * suu - bu * suv) / det
    p = np.array([a, b, math.sqrt(1.0 + a * a + b * b)])  # c = (suu + svv) / n = 1
    d, res = _geometric_residuals(u, v, p)
    cost = float(res @ res)
    for _ in range(_GN_STEPS):
        safe = np.maximum(d, 1e-12)
        jac = np.column_stack([(p[0] - u) / safe, (p[1] - v) / safe, np.full(n, -1.0)])
        try:
            step = np.linalg.solve(jac.T @ jac, -(jac.T @ res))
        except np.linalg.LinAlgError:  # singular normal equations: keep the iterate
            break
        trial = p + step
        d_trial, res_trial = _geometric_residuals(u, v, trial)
        trial_cost = float(res_trial @ res_trial)
        if not trial_cost < cost:
            break
        p, d, res, cost = trial, d_trial, res_trial, trial_cost
        if not np.max(np.abs(step)) > _GN_CONVERGED:
            break
    if not (np.all(np.isfinite(p)) and p[2] > 0.0):
        return None
    return p[:2] * scale + mean, float(p[2] * scale), cost * scale * scale, ssr_line


def _circle_of(points: np.ndarray, ranges: np.ndarray,
               config: PerceptionConfig) -> tuple[Circle | None, str]:
    """Return a cluster's circle in the laser frame, or None and the reason of its refusal."""
    fit = fit_circle(points)
    if fit is None:
        return None, 'degenerate'
    centre, radius, ssr_circle, ssr_line = fit
    if ssr_line - ssr_circle < (config.wall_sigmas * config.range_sigma) ** 2:
        return None, 'wall'
    if not config.radius_min <= radius <= config.radius_max:
        return None, 'radius'
    if not math.hypot(*centre) > float(np.mean(ranges)):
        return None, 'in_front'
    if ssr_circle > config.fit_tolerance ** 2 * len(points):
        return None, 'residual'
    return Circle(centre, radius, len(points)), ''


def find_circles(returns: Returns, config: PerceptionConfig,
                 counts: Counter | None = None) -> list[Circle]:
    """
    Return the circles of a scan's clusters in the laser frame (module text, steps 2 to 4).

    Clusters of fewer than ``min_points`` returns are counted ``small_cluster``; a cluster on
    the scan's first or last ray is cut by the field of view and counted ``at_edge`` (the arc
    of a disc leaving the view is short and its fit biased towards the laser: 10-20 cm on the
    LMS200's edge while the robot passes a disc); refused circles by their reason, into
    ``counts`` when given.
    """
    counts = Counter() if counts is None else counts
    points = returns.points
    kept: list[tuple[Circle, slice]] = []
    edges = {0, returns.rays - 1}
    for cluster in segment(returns, config):
        if cluster.stop - cluster.start < config.min_points:
            counts['small_cluster'] += 1
            continue
        if {int(returns.index[cluster.start]), int(returns.index[cluster.stop - 1])} & edges:
            counts['at_edge'] += 1
            continue
        circle, reason = _circle_of(points[cluster], returns.ranges[cluster], config)
        if circle is None:
            counts[reason] += 1
        elif kept and _overlap(kept[-1][0], circle):
            counts['joined'] += 1
            kept[-1] = _join(kept[-1], (circle, cluster), points, returns.ranges, config)
        else:
            kept.append((circle, cluster))
    return [circle for circle, _ in kept]


def _overlap(a: Circle, b: Circle) -> bool:
    """Whether each circle's centre lies inside the other's disc."""
    return math.hypot(*(a.centre - b.centre)) < min(a.radius, b.radius)


def _join(a: tuple[Circle, slice], b: tuple[Circle, slice], points: np.ndarray,
          ranges: np.ndarray, config: PerceptionConfig) -> tuple[Circle, slice]:
    """Refit the returns from ``a``'s to ``b``'s (after it) as one circle, or keep the larger."""
    both = slice(a[1].start, b[1].stop)
    joined, _ = _circle_of(points[both], ranges[both], config)
    if joined is not None:
        return joined, both
    return max(a, b, key=lambda pair: pair[0].n_points)


def _pose(name: str, value: Any) -> np.ndarray:
    """Return a pose ``[x, y, angle]`` as a finite (3,) array within the world, or refuse."""
    try:
        pose = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise ScanRefused(f'{name} is not numbers: {_text(value)}') from None
    if pose.shape != (3,) or not np.all(np.abs(pose) <= WORLD):
        raise ScanRefused(f'{name} must be 3 finite numbers within +-{WORLD:g}, got '
                          f'{_text(value)}')
    return pose


def extract(ranges: Any, angle_min: float, angle_increment: float, range_min: float,
            range_max: float, robot_pose: Sequence[float],
            mount: Sequence[float] = (0.16, 0.0, 0.0),
            config: PerceptionConfig = PerceptionConfig(), *, angle_max: float | None = None,
            counts: Counter | None = None) -> list[Circle]:
    """
    Return the obstacles of one scan as circles in odom: ``(centre (2,), radius, n_points)``.

    The scan's fields are those of :func:`clean_scan` (which may refuse it); ``robot_pose``
    ``[x, y, theta]`` is the robot's pose in odom when the scan was taken, ``mount``
    ``[x, y, yaw]`` the laser's pose on the robot.  A circle whose centre lies within its
    radius of the robot or of the laser is dropped (``on_robot``).  ``counts`` (a Counter),
    when given, receives the dropped rays, clusters and circles by kind.
    """
    returns = clean_scan(ranges, angle_min, angle_increment, range_min, range_max, angle_max,
                         usable_range=config.max_range)
    pose = _pose('robot pose', robot_pose)
    mount = _pose('laser mount', mount)
    counts = Counter() if counts is None else counts
    returns.count_into(counts)
    lx, ly, yaw = laser_pose(pose, mount)
    laser = np.array([lx, ly])
    rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    found = []
    for circle in find_circles(returns, config, counts):
        centre = laser + rotation @ circle.centre
        if (math.hypot(*(centre - pose[:2])) <= circle.radius
                or math.hypot(*(centre - laser)) <= circle.radius):
            counts['on_robot'] += 1
            continue
        found.append(Circle(centre, circle.radius, circle.n_points))
    return found

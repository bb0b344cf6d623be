"""
The simulated laser scanner: a SICK LMS200 on the P3-AT, casting rays at circular obstacles.

The laser sits at ``sensors.scan.mount`` ``(m_x, m_y, m_psi)`` in ``base_link``; at the robot
pose ``(x, y, theta)`` of (1) it is at

    p_L = (x, y) + R(theta) (m_x, m_y),    psi_L = theta + m_psi,

and ray ``k`` leaves it at the angle ``a_k = angle_min + k angle_increment`` from ``psi_L``
(``k = 0 .. n-1``, the last ray at or below ``angle_max``; all rays of a scan are taken at one
instant: ``time_increment`` 0).  A ray ``p_L + s d`` (``|d| = 1``, ``s >= 0``) meets the disc
of centre ``p_o`` and radius ``r_o`` of (18) where ``s^2 - 2 b s + c = 0`` with
``b = d . (p_o - p_L)`` and ``c = |p_o - p_L|^2 - r_o^2``: the first return is

    s = b - sqrt(b^2 - c) = c / (b + sqrt(b^2 - c))    (b > 0, b^2 > c),

written in the second form, which does not cancel when the laser is near the surface.  A
tangent ray (``b^2 = c``) grazes the disc and returns nothing, as a beam of no width would.
:func:`ray_distances` does this for every ray and obstacle at once (numpy, rays x obstacles).

:func:`scan_ranges` turns the true distances into what the scanner reports, with the
conventions of REP-117:

- ``+inf``: no return within ``range_max`` (nothing in the ray's way, or only farther);
- ``-inf``: a return closer than ``range_min`` ("too close to quantify");
- otherwise the distance plus Gaussian noise of standard deviation ``sigma``, clipped to
  ``[range_min, range_max]``.  Which of the three a ray reports is decided on the true
  distance: noise never turns a return into no return or the reverse, never makes it negative,
  and never puts a finite range where no obstacle is.  The clip biases only returns within a
  few ``sigma`` of the limits.

The laser inside an obstacle (``c < 0``, the robot driven into it) is covered by it: every ray
returns at distance 0, below ``range_min``, so the whole scan reads ``-inf``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math
from typing import Sequence

import numpy as np

from ..config import ConfigError, param
from ..obstacles import Obstacle

__all__ = ['LaserConfig', 'Scan', 'laser_pose', 'ray_distances', 'scan_ranges']

#: Slack on the ray count, so that a span that is a whole number of increments in decimal
#: (pi at 0.5 deg) keeps its last ray despite rounding.
_COUNT_SLACK = 1e-6


@dataclass(frozen=True)
class LaserConfig:
    """
    The simulated SICK LMS200 (plant only): its rate, field of view, resolution and noise.

    The defaults are the LMS200's 180 deg at 0.5 deg in millimetre mode (Technical
    Description, SICK 2006): 361 rays, 26.7 ms a scan (two interlaced mirror turns at 75 Hz),
    8.191 m the largest range.
    """

    enabled: bool = param(True, 'publish the laser scan (sensors.enabled false silences it '
                          'too)',
                          name='sensors.scan.enabled')
    rate: float = param(
        10.0, 'scan rate [Hz]: the LMS200 at 0.5 deg scans 180 deg in 26.7 ms (37.5 Hz over '
        "RS-422); over the P3-AT's RS-232 link at 38.4 kbaud it delivers about 5 Hz; 10 Hz, "
        'the control rate, costs a fleet of ten on two cores 5 % of a core to perceive',
        name='sensors.scan.rate', lo=0.0, lo_open=True, hi=100.0)
    angle_min: float = param(-0.5 * math.pi, 'angle of the first ray from the laser x axis '
                             '[rad] (the LMS200: -90 deg)', name='sensors.scan.angle_min',
                             lo=-math.pi, hi=math.pi)
    angle_max: float = param(0.5 * math.pi, 'angle of the last ray [rad] (the LMS200: +90 deg); '
                             'rays lie every angle_increment from angle_min up to this',
                             name='sensors.scan.angle_max', lo=-math.pi, hi=math.pi)
    angle_increment: float = param(
        math.radians(0.5), 'angle between rays [rad] (the LMS200: 0.25, 0.5 or 1 deg; 0.5 deg '
        'over 180 deg)', name='sensors.scan.angle_increment', lo=1e-3, hi=math.pi)
    range_min: float = param(0.05, 'returns closer than this read -inf (REP-117: too close) '
                             '[m]', name='sensors.scan.range_min', lo=0.0, lo_open=True,
                             hi=100.0)
    range_max: float = param(8.0, 'returns farther than this read +inf (REP-117: none) [m] '
                             '(the LMS200 in mm mode: 8.191 m)', name='sensors.scan.range_max',
                             lo=0.0, lo_open=True, hi=100.0)
    sigma: float = param(
        0.01, 'range noise, standard deviation [m]: the LMS200 (mm mode) has a 5 mm statistical '
        'error (1 sigma) and up to +-15 mm systematic error; 0.01 widens the first to cover '
        'the second, which the simulation has no bias for (and is Table I s_R)',
        name='sensors.scan.sigma', lo=0.0, hi=1.0)

    def __post_init__(self) -> None:
        """Refuse an empty field of view or range interval (one-line :class:`ConfigError`)."""
        if self.angle_min >= self.angle_max:
            raise ConfigError(f"parameter 'sensors.scan.angle_min' = {self.angle_min} must be "
                              f"below 'sensors.scan.angle_max' = {self.angle_max}")
        if self.range_min >= self.range_max:
            raise ConfigError(f"parameter 'sensors.scan.range_min' = {self.range_min} must be "
                              f"below 'sensors.scan.range_max' = {self.range_max}")

    @property
    def count(self) -> int:
        """Return the number of rays ``n``."""
        span = (self.angle_max - self.angle_min) / self.angle_increment
        return int(math.floor(span + _COUNT_SLACK)) + 1

    @cached_property
    def angles(self) -> np.ndarray:
        """Return the ray angles ``a_k`` from the laser's x axis, shape (n,) [rad], read-only."""
        angles = self.angle_min + self.angle_increment * np.arange(self.count)
        angles.flags.writeable = False
        return angles

    @property
    def last_angle(self) -> float:
        """Return the angle of the last ray (``angle_max`` up to the increment) [rad]."""
        return self.angle_min + self.angle_increment * (self.count - 1)

    @property
    def period(self) -> float:
        """Return the time between scans, ``1 / rate`` [s]."""
        return 1.0 / self.rate


@dataclass(frozen=True)
class Scan:
    """
    One scan taken at time ``t`` [s]: ``ranges`` [m] (REP-117, see the module text).

    Ray ``k`` points at ``angle_min + k angle_increment`` [rad] in the laser's frame; the
    fields are those of ``sensor_msgs/LaserScan`` (``angle_max`` as received, None: the
    last ray's angle).  A received scan is kept as it came: perception checks it.
    """

    t: float
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    angle_max: float | None = None

    @property
    def angles(self) -> np.ndarray:
        """Return the ray angles in the laser's frame, shape (n,) [rad]."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


def laser_pose(pose: np.ndarray, mount: Sequence[float]) -> np.ndarray:
    """Return the laser's pose ``[x, y, psi]`` in the world: the robot ``pose`` and the mount."""
    x, y, theta = (float(v) for v in pose)
    mx, my, mpsi = (float(v) for v in mount)
    c, s = math.cos(theta), math.sin(theta)
    return np.array([x + c * mx - s * my, y + s * mx + c * my, theta + mpsi])


def ray_distances(origin: np.ndarray, angles: np.ndarray,
                  obstacles: Sequence[Obstacle]) -> np.ndarray:
    """
    Return the distance along each ray to the nearest obstacle surface, shape (n,) [m].

    ``origin`` is the laser pose ``[x, y, psi]``; ``angles`` (n,) are from ``psi``.  ``inf``
    where a ray meets nothing (a tangent ray too), ``0`` for every ray when the laser is inside
    an obstacle.  The module text gives the intersection.
    """
    angles = np.asarray(angles, dtype=float).reshape(-1)
    if not len(obstacles):
        return np.full(angles.shape, np.inf)
    heading = origin[2] + angles
    d = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # (n, 2)
    centres = np.array([[o.x, o.y] for o in obstacles], dtype=float)  # (m, 2)
    radii = np.array([o.radius for o in obstacles], dtype=float)
    m = centres - np.asarray(origin[:2], dtype=float)
    c = np.einsum('ij,ij->i', m, m) - radii**2  # (m,): < 0 inside
    b = d @ m.T  # (n, m)
    disc = b * b - c
    hit = (b > 0.0) & (disc > 0.0)
    root = np.sqrt(np.where(hit, disc, 0.0))
    with np.errstate(divide='ignore', invalid='ignore'):
        s = np.where(hit, c / (b + root), np.inf)
    s = np.where(c < 0.0, 0.0, s)  # inside: covered
    return s.min(axis=1)


def scan_ranges(distances: np.ndarray, config: LaserConfig,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """
    Return the ranges the scanner reports for the true ``distances`` (REP-117, module text).

    ``rng`` draws one standard normal per ray (whatever the rays hit, so that the stream does
    not depend on the world); None: no noise.
    """
    distances = np.asarray(distances, dtype=float)
    noise = (rng.standard_normal(distances.shape) if rng is not None
             else np.zeros(distances.shape))
    measured = np.clip(distances + config.sigma * noise, config.range_min, config.range_max)
    ranges = np.where(distances > config.range_max, np.inf, measured)
    return np.where(distances < config.range_min, -np.inf, ranges)

"""
A ray caster for the perception tests: discs and wall segments seen by a SICK LMS200.

Independent of :mod:`p3at_nmpc.perception.laser` (which the plant uses), so that the
extraction is checked against geometry written twice.  The scanner is the LMS200 of the
simulation: 361 rays over 180 deg at 0.5 deg, returns from 0.05 to 8 m with Gaussian range
noise of 0.01 m, ``+inf`` for no return (REP-117), at the mount ``(0.16, 0, 0)`` of the
robot.  A ray ``l + s d`` meets the circle ``|p - c| = r`` at ``s = b - sqrt(b^2 - q)``
(``b = d . (c - l)``, ``q = |c - l|^2 - r^2``) and the segment ``a + t (e - a)``,
``0 <= t <= 1``, where the 2x2 system ``l + s d = a + t (e - a)`` solves with ``s >= 0``.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

#: The LMS200's scan geometry, as the keyword arguments of ``clean_scan`` / ``extract``.
SCAN = {'angle_min': -0.5 * math.pi, 'angle_increment': math.radians(0.5),
        'range_min': 0.05, 'range_max': 8.0}
RAYS = 361
ANGLE_MAX = 0.5 * math.pi
SIGMA = 0.01
MOUNT = (0.16, 0.0, 0.0)


def laser_frame(pose: Sequence[float], mount: Sequence[float] = MOUNT
                ) -> tuple[np.ndarray, np.ndarray]:
    """Return the laser's position (2,) and the unit directions (RAYS, 2) of its rays."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    origin = np.array([x + c * mount[0] - s * mount[1], y + s * mount[0] + c * mount[1]])
    angles = theta + mount[2] + SCAN['angle_min'] + SCAN['angle_increment'] * np.arange(RAYS)
    return origin, np.column_stack([np.cos(angles), np.sin(angles)])


def true_distances(pose: Sequence[float], circles: Sequence[Sequence[float]] = (),
                   walls: Sequence[Sequence[float]] = (),
                   mount: Sequence[float] = MOUNT) -> np.ndarray:
    """Return each ray's distance to the first disc ``(x, y, r)`` or wall ``(x0, y0, x1, y1)``."""
    origin, d = laser_frame(pose, mount)
    best = np.full(RAYS, np.inf)
    for cx, cy, r in circles:
        rel = np.array([cx, cy]) - origin
        b = d @ rel
        disc = b * b - (rel @ rel - r * r)
        hit = (b > 0.0) & (disc > 0.0)
        s = np.where(hit, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        best = np.minimum(best, np.where(s >= 0.0, s, np.inf))
    for x0, y0, x1, y1 in walls:
        a = np.array([x0, y0]) - origin
        e = np.array([x1 - x0, y1 - y0])
        det = d[:, 1] * e[0] - d[:, 0] * e[1]  # det of [d, -e]
        with np.errstate(divide='ignore', invalid='ignore'):
            s = (a[1] * e[0] - a[0] * e[1]) / det
            t = (d[:, 0] * a[1] - d[:, 1] * a[0]) / det
        hit = (np.abs(det) > 1e-12) & (s >= 0.0) & (t >= 0.0) & (t <= 1.0)
        best = np.minimum(best, np.where(hit, s, np.inf))
    return best


def cast(pose: Sequence[float], circles: Sequence[Sequence[float]] = (),
         walls: Sequence[Sequence[float]] = (), rng: np.random.Generator | None = None,
         sigma: float = SIGMA, mount: Sequence[float] = MOUNT) -> np.ndarray:
    """
    Return the ranges (RAYS,) the laser reports at the robot pose: noisy distances, ``+inf``.

    Whether a ray returns is decided on its true distance (within ``range_max``); the noisy
    range is clipped to ``[range_min, range_max]``.
    """
    true = true_distances(pose, circles, walls, mount)
    rng = np.random.default_rng(0) if rng is None else rng
    noisy = np.clip(true + sigma * rng.standard_normal(RAYS), SCAN['range_min'],
                    SCAN['range_max'])
    return np.where(true <= SCAN['range_max'], noisy, np.inf)

"""
Whether a scan should have shown an obstacle: in the laser's field of view, in range, not hidden.

A tracked obstacle that a scan does not show is either gone or out of view: beside or behind
the robot once it has passed it, farther than the range perception uses, or behind a nearer
object.  Only the first is evidence against it; :func:`in_view` tells them apart, so that the
tracker (:mod:`.tracking`) drops an obstacle the laser looks at and does not find, and keeps
one it cannot see -- the obstacle the robot is passing, which has just left the 180 deg of
the LMS200 and which it must still not touch.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .laser import Scan

__all__ = ['in_view']


def in_view(scan: Scan, laser: Sequence[float], centre: Sequence[float], radius: float,
            usable_range: float, tolerance: float) -> bool:
    """
    Return whether ``scan`` should show a disc of ``radius`` at ``centre`` (odom) [m].

    ``laser`` is the laser's pose ``[x, y, psi]`` in odom when the scan was taken.  The whole
    disc must lie within the scan's angles and within ``[range_min, min(range_max,
    usable_range)]``, and the ray towards its centre must not read a return more than
    ``tolerance`` nearer than the disc's near side (something in front hides it) nor an
    unreadable value (NaN, or ``-inf``: too close to tell).  The scan's geometry is taken as
    checked (:func:`~.extraction.clean_scan`).
    """
    dx, dy = float(centre[0]) - float(laser[0]), float(centre[1]) - float(laser[1])
    distance = math.hypot(dx, dy)
    if not math.isfinite(distance) or distance <= radius:
        return False
    bearing = math.remainder(math.atan2(dy, dx) - float(laser[2]), math.tau)
    half = math.asin(radius / distance)
    ranges = np.asarray(scan.ranges, dtype=float).reshape(-1)
    last = scan.angle_min + scan.angle_increment * (len(ranges) - 1)
    angle_max = last if scan.angle_max is None else min(scan.angle_max, last)
    if bearing - half < scan.angle_min or bearing + half > angle_max:
        return False
    if (distance - radius < scan.range_min
            or distance + radius > min(scan.range_max, usable_range)):
        return False
    ray = ranges[int(round((bearing - scan.angle_min) / scan.angle_increment))]
    return not math.isnan(ray) and ray >= distance - radius - tolerance

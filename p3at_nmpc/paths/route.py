"""
A planner's path, checked: the poses of a ``nav_msgs/Path`` become a :class:`Route`.

:func:`check_route` refuses the whole path with one line saying why, or returns the route.

Refused (:class:`PathRefused`; the controller keeps the route it runs): a frame other than
the odometry frame, a non-finite or out-of-world coordinate, a single pose, two consecutive
poses at one place (a planner that repeats a pose has not said where to go between them),
more than ``max_poses`` poses or a route longer than ``max_length``, stamps that do not
increase when they are to be used (``use_stamps``).  An empty path is not refused: it is the
planner's way to cancel (:func:`check_route` returns None).  A route through a known
obstacle is accepted (the controller keeps the robot out by (19)); the controller warns
(:func:`obstacles_crossed`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..config import WORLD
from ..obstacles import clearance, Obstacle
from ..trajectory import ArcSpline

__all__ = ['PathRefused', 'Route', 'check_route', 'obstacles_crossed']

#: Two poses closer than this are one place [m].
SAME_PLACE = 1e-6


class PathRefused(ValueError):
    """A path that cannot be driven; the message says why, in one line."""


@dataclass(frozen=True)
class Route:
    """The places of a checked path, in the odometry frame."""

    points: np.ndarray  # (n, 2) positions [m], n >= 2
    yaw: np.ndarray  # (n,) the poses' headings [rad]
    times: np.ndarray | None = None  # (n,) from the first pose's stamp [s]; None: not used

    @property
    def goal(self) -> np.ndarray:
        """Return the goal pose ``[x, y, yaw]``: the last pose."""
        return np.array([*self.points[-1], self.yaw[-1]])

    @property
    def length(self) -> float:
        """Return the length of the polyline through the points [m]."""
        return float(np.hypot(*np.diff(self.points, axis=0).T).sum())


def check_route(poses: np.ndarray, frame: str, stamps: np.ndarray | None = None, *,
                odom_frame: str = 'odom', max_poses: int = 10_000,
                max_length: float = 1000.0) -> Route | None:
    """
    Check the poses (n, 3) ``[x, y, yaw]`` of a path in ``frame``; None for an empty path.

    ``stamps`` [s] (n,), when given, are the schedule to keep (``path.use_stamps``).
    Raises :class:`PathRefused` as the module text says.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    n = len(poses)
    if n == 0:
        return None
    if frame != odom_frame:
        raise PathRefused(f'frame {frame!r} is not the odometry frame {odom_frame!r} '
                          '(no transform is applied)')
    if n > max_poses:
        raise PathRefused(f'{n} poses exceed path.max_poses = {max_poses}')
    if not np.all(np.isfinite(poses)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(poses), axis=1))[0])
        raise PathRefused(f'pose {bad} is not finite: {poses[bad].tolist()}')
    if np.any(np.abs(poses[:, :2]) > WORLD):
        raise PathRefused(f'a pose lies outside the world (|x|, |y| <= {WORLD:g} m)')
    if n == 1:
        raise PathRefused("one pose is not a route (send the robot's pose first, or two "
                          'poses)')
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    if np.any(steps < SAME_PLACE):
        bad = int(np.flatnonzero(steps < SAME_PLACE)[0])
        raise PathRefused(f'poses {bad} and {bad + 1} repeat one place '
                          f'({poses[bad, 0]:g}, {poses[bad, 1]:g})')
    length = float(steps.sum())
    if length > max_length:
        raise PathRefused(f'the route is {length:.1f} m long, beyond path.max_length = '
                          f'{max_length:g} m')
    times = None
    if stamps is not None:
        stamps = np.asarray(stamps, dtype=float).reshape(-1)
        if stamps.shape != (n,) or not np.all(np.isfinite(stamps)) or \
                np.any(np.diff(stamps) <= 0.0):
            raise PathRefused("path.use_stamps: the poses' stamps must increase")
        times = stamps - stamps[0]
    return Route(poses[:, :2].copy(), poses[:, 2].copy(), times)


def obstacles_crossed(spline: ArcSpline, obstacles: Sequence[Obstacle],
                      spacing: float = 0.02) -> list[int]:
    """Return the indices of the obstacles whose inside (r_o) the route's spline enters."""
    if not obstacles:
        return []
    s = np.linspace(0.0, spline.length, max(2, int(spline.length / spacing) + 1))
    points = spline.at(s)[0]
    inside = [i for i, o in enumerate(obstacles)
              if np.min(clearance(points, (o,))) < 0.0]
    return inside

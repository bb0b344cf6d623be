"""
Following a planner's paths (``trajectory.kind: path``): routes, goals, re-planning.

:class:`PathFollower` is the control loop's part that a path-following controller adds; the
loop asks it what to track.  Its states, each one the ``status`` word of the controller's
diagnostics:

- ``waiting_for_path`` (OK): no route yet; the loop commands zero.
- ``following``: a route is tracked (the loop's own status words apply: ``tracking`` ...).
- ``goal_reached`` (OK): the estimate came within ``goal_tolerance`` of the last pose (and,
  with ``goal_yaw_tolerance``, of its heading) once the reference had come to rest there
  (so the robot has slowed with it, within ``limits.a_max``, and the zero command that
  follows is no step); the loop commands zero and holds there until the next path.
- ``cancelled`` (OK): an empty path stopped the route; zero until the next path.

A path is offered (:meth:`PathFollower.offer`) when it arrives and checked at once
(:func:`~p3at_nmpc.paths.route.check_route`): a refused one is counted and warned about
once, and the running route stays.  An accepted one waits for the next control tick, which
starts it (:meth:`PathFollower.start`) from where the loop is:

- following a route: from the current reference point, its heading (the spline's start is
  clamped to it) and its speed -- the reference, and so the command, has no jump;
- otherwise: from the robot's pose (the estimate at the tick), at the speed last commanded.

The route then joins the path at its first pose farther than :data:`JOIN` from that start
(a planner's path starts at the robot) and ends at its last pose (clamped to the pose's
heading when ``goal_yaw_tolerance`` is set); it is timed by
:class:`~p3at_nmpc.paths.timed_path.TimedPath` (or by the stamps, ``path.use_stamps``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from ..model import wrap_angle
from ..obstacles import Obstacle
from ..paths.route import check_route, obstacles_crossed, PathRefused, Route
from ..paths.timed_path import ProfileLimits, StampedPath, TimedPath
from ..trajectory import ArcSpline

__all__ = ['PathFollower', 'PathLimits', 'JOIN', 'WAITING', 'FOLLOWING', 'GOAL_REACHED',
           'CANCELLED']

WAITING, FOLLOWING, GOAL_REACHED, CANCELLED = ('waiting_for_path', 'following', 'goal_reached',
                                               'cancelled')

#: A route joins its path at the first pose at least this far from its start [m].
JOIN = 0.1

_CANCEL = object()  # a pending empty path


@dataclass(frozen=True)
class PathLimits:
    """What :class:`PathFollower` needs of the loop's and the shared parameters."""

    profile: ProfileLimits
    goal_tolerance: float = 0.1
    goal_yaw_tolerance: float = 0.0  # 0: the heading at the goal does not matter
    use_stamps: bool = False
    max_poses: int = 10_000
    max_length: float = 1000.0
    odom_frame: str = 'odom'


class PathFollower:
    """The states and the route of the module text."""

    def __init__(self, limits: PathLimits) -> None:
        """Wait for a first path."""
        self.limits = limits
        self.state = WAITING
        self.trajectory: TimedPath | StampedPath | None = None
        self.route: Route | None = None
        self.crossed: list[int] = []  # obstacles the running route goes through
        self.received = 0
        self.refused = 0
        self.refusal = ''  # why the latest refused path was refused
        self._pending: object = None
        self._last: tuple | None = None  # (stamp, poses) of the latest path offered

    # --- a path arrives -----------------------------------------------------------------

    def offer(self, poses: np.ndarray, frame: str, stamps: np.ndarray | None = None,
              stamp: float | None = None) -> str | None:
        """
        Take a path's poses (n, 3) in ``frame``; return why it is refused (None: taken).

        ``stamps`` are the poses' [s]; ``stamp`` the path's own.  The same path offered
        twice in a row (one message through two readers) counts once.
        """
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        key = (stamp, frame, poses.tobytes())
        if stamp is not None and key == self._last:
            return None
        self._last = key
        self.received += 1
        try:
            route = check_route(poses, frame, stamps if self.limits.use_stamps else None,
                                odom_frame=self.limits.odom_frame,
                                max_poses=self.limits.max_poses,
                                max_length=self.limits.max_length)
        except PathRefused as err:
            return self.refuse(str(err))
        self._pending = _CANCEL if route is None else route
        return None

    def refuse(self, reason: str) -> str:
        """Count a refused path and keep why; return the reason."""
        self.refused += 1
        self.refusal = reason
        return reason

    @property
    def pending(self) -> bool:
        """Whether a path waits for the next tick."""
        return self._pending is not None

    # --- the tick starts it --------------------------------------------------------------

    def start(self, reference: np.ndarray | None, pose: np.ndarray, speed: float,
              obstacles: Sequence[Obstacle]) -> str | None:
        """
        Start the pending path; return why it cannot be driven (None: started).

        ``reference`` is the current reference ``[xr, yr, thr, vr]`` while following (None
        otherwise), ``pose`` the robot's, ``speed`` the last commanded one.
        """
        pending, self._pending = self._pending, None
        if pending is _CANCEL:
            self.state, self.trajectory, self.route, self.crossed = CANCELLED, None, None, []
            return None
        route: Route = pending  # type: ignore[assignment]
        if reference is not None:
            start, heading, v0 = reference[:2], float(reference[2]), float(reference[3])
        else:
            start, heading, v0 = np.asarray(pose[:2], dtype=float), None, max(speed, 0.0)
        far = np.hypot(*(route.points - start).T) >= JOIN
        k = int(np.argmax(far)) if far.any() else len(route.points) - 1
        points = np.vstack([start, route.points[k:]])
        end = float(route.yaw[-1]) if self.limits.goal_yaw_tolerance > 0.0 else None
        try:
            spline = ArcSpline(points, start_heading=heading, end_heading=end)
            if route.times is None:
                trajectory = TimedPath(spline, self.limits.profile, v0)
            else:  # the start takes the time of the pose it replaces, or a leg at speed
                since = route.times[k - 1] if k else -spline.knots[1] / self.limits.profile.speed
                trajectory = StampedPath(spline, np.concatenate([[0.0],
                                                                 route.times[k:] - since]))
        except ValueError as err:
            return self.refuse(f'no smooth route through its poses: {err}')
        self.route, self.trajectory = route, trajectory
        self.crossed = obstacles_crossed(spline, obstacles)
        self.state = FOLLOWING
        return None

    # --- the goal -------------------------------------------------------------------------

    def distance_to_goal(self, pose: np.ndarray) -> float:
        """Return the distance [m] from ``pose`` to the goal (inf without a route)."""
        if self.route is None:
            return math.inf
        return float(math.hypot(*(np.asarray(pose[:2]) - self.route.points[-1])))

    def check_goal(self, pose: np.ndarray, t: float) -> bool:
        """Return whether the goal is reached at trajectory time ``t`` (the state says so)."""
        if self.state != FOLLOWING or self.trajectory is None:
            return False
        tolerance = self.limits.goal_tolerance
        if t < self.trajectory.duration or self.distance_to_goal(pose) > tolerance:
            return False
        yaw_tolerance = self.limits.goal_yaw_tolerance
        if yaw_tolerance > 0.0 and abs(wrap_angle(pose[2] - self.route.yaw[-1])) > yaw_tolerance:
            return False
        self.state = GOAL_REACHED
        return True

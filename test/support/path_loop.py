"""
The closed loop following a planner's paths (``trajectory.kind: path``) as processes.

:class:`PathLoop` is :class:`~support.fault_loop.Loop` with the shared overrides given to
every node (the route's obstacles, the robot's start), the controller waiting for ``plan``
instead of running a trajectory of its own, and the probe publishing paths on ``plan`` and
recording ``reference/path`` (the route the controller times, latched) besides the loop's
topics.  The controller may be started later (:meth:`PathLoop.start_controller`), so that a
test can publish before it exists.  The functions below it are the figures the path tests
print and bound: route geometry, distances to a polyline, the commanded acceleration.
"""

from __future__ import annotations

import math
from pathlib import Path
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Path as PathMsg
import numpy as np
from p3at_nmpc.app.launcher import NodeGroup, NodeSpec
from p3at_nmpc.app.params_file import load_parameters
from p3at_nmpc.config import from_values, SharedConfig
from p3at_nmpc.loop.control_loop import ControlLoopConfig
from p3at_nmpc.ros.conversions import path_msg, poses_from_path, stamp_to_seconds
from p3at_nmpc.ros.qos import LATCHED, RELIABLE
import pytest
from support.fault_loop import AWAY, Loop
from support.paths import CONFIG
from support.rosprobe import Probe

#: Every path test's shared overrides: the controller follows routes at 0.5 m/s.
PATH_KIND = {'trajectory.kind': 'path', 'trajectory.speed': 0.5}

_SHARED = from_values(SharedConfig, load_parameters([CONFIG], 'nmpc_controller'))
_LOOP = from_values(ControlLoopConfig, load_parameters([CONFIG], 'nmpc_controller'))
A_MAX = _SHARED.a_max  # the speed profile's bound on |dv/dt| [m/s^2]
DT = _SHARED.dt
GOAL_TOLERANCE = _LOOP.goal_tolerance  # [m]


class PathLoop(Loop):
    """Plant, estimator and (now or later) a path-following controller, and a probe."""

    def __init__(self, log_dir: Path, estimator: str, controller: str,
                 shared: dict[str, Any], start_controller: bool = True) -> None:
        """Start the nodes with ``shared`` on each; wait until the estimate flows."""
        self.group = NodeGroup(log_dir)
        values = {**AWAY, **PATH_KIND, **shared}
        self.specs = {'plant': NodeSpec('plant_node', [CONFIG], values),
                      'estimator': NodeSpec(estimator, [CONFIG], values),
                      'controller': NodeSpec(controller, [CONFIG], values)}
        self.nodes = {}
        self.probe = Probe('path_probe')
        for topic, kind in self.TOPICS:
            self.probe.subscribe(topic, kind)
        self.probe.subscribe('reference/path', PathMsg, LATCHED)
        self.plan = self.probe.publisher('plan', PathMsg, RELIABLE)  # a volatile writer
        self.start('plant')
        self.start('estimator')
        assert self.probe.spin_until(lambda: self.probe.messages['odometry/filtered'], 60.0), \
            self.logs()
        if start_controller:
            self.start_controller()

    def start_controller(self, timeout: float = 60.0) -> None:
        """Start the controller; wait for its status and for its ``plan`` reader."""
        started = time.time()
        self.start('controller')
        assert self.probe.spin_until(
            lambda: self.statuses('controller', started) and
            self.plan.get_subscription_count() >= 1, timeout), self.logs()

    def send(self, poses: np.ndarray, publisher: Any = None) -> float:
        """Publish a path of ``poses`` (n, 3) on ``plan``; return the wall-clock time."""
        msg = path_msg(self.probe.node.get_clock().now().to_msg(), poses)
        (publisher or self.plan).publish(msg)
        return time.time()

    def values(self) -> dict[str, str]:
        """Return the key-values of the controller's newest status."""
        return self.probe.diagnostic_values(self.name('controller'))

    def wait_status(self, predicate: Callable[[DiagnosticStatus, dict[str, str]], bool],
                    since: float, timeout: float) -> DiagnosticStatus | None:
        """Record until a status of the controller arrived after ``since`` meets ``predicate``."""
        def found() -> DiagnosticStatus | None:
            for status in self.statuses('controller', since):
                if predicate(status, {kv.key: kv.value for kv in status.values}):
                    return status
            return None
        self.probe.spin_until(lambda: found() is not None, timeout)
        return found()

    def route(self, since: float) -> np.ndarray:
        """Return the poses of the newest non-empty ``reference/path`` stamped after ``since``."""
        for msg in reversed(self.probe.messages['reference/path']):
            if msg.poses and stamp_to_seconds(msg.header.stamp) > since:
                return poses_from_path(msg)[0]
        pytest.fail(f'no reference/path after {since:.3f}')

    def route_started(self, since: float) -> float:
        """Return the stamp (the controller's tick) of the first new route after ``since``."""
        stamps = [stamp_to_seconds(m.header.stamp) for m in self.probe.messages['reference/path']
                  if m.poses]
        later = [s for s in stamps if s > since]
        assert later, f'no new route after {since:.3f}'
        return later[0]

    def plant_values(self) -> dict[str, str]:
        """Return the key-values of the plant's newest status."""
        return self.probe.diagnostic_values(self.name('plant'))


def headings(points: np.ndarray) -> np.ndarray:
    """Return poses (n, 3): ``points`` (n, 2) with the heading of the leg that leaves each."""
    points = np.asarray(points, dtype=float)
    legs = np.diff(points, axis=0)
    yaw = np.arctan2(legs[:, 1], legs[:, 0])
    return np.column_stack([points, np.append(yaw, yaw[-1])])


def polyline_length(points: np.ndarray) -> float:
    """Return the length [m] of the polyline through ``points`` (n, 2)."""
    return float(np.hypot(*np.diff(np.asarray(points)[:, :2], axis=0).T).sum())


def distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Return each point's (m, 2) distance [m] to the polyline ``line`` (n, 2): exact."""
    p = np.asarray(points, dtype=float)[:, None, :2]
    a = np.asarray(line, dtype=float)[None, :-1, :2]
    ab = np.asarray(line, dtype=float)[None, 1:, :2] - a
    length2 = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
    u = np.clip(np.sum((p - a) * ab, axis=-1) / length2, 0.0, 1.0)
    return np.hypot(*np.moveaxis(p - (a + u[..., None] * ab), -1, 0)).min(axis=1)


def max_rate(t: np.ndarray, v: np.ndarray, window: float) -> tuple[float, float]:
    """
    Return the largest ``|v(t + w) - v(t)| / w`` over windows of at least ``window`` [s].

    Each sample is paired with the first one at least ``window`` later; returns the rate and
    the start time of the window where it occurs (nan, nan: too few samples).
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    j = np.searchsorted(t, t + window)
    i = np.flatnonzero(j < len(t))
    if not len(i):
        return math.nan, math.nan
    j = j[i]
    rates = np.abs(v[j] - v[i]) / (t[j] - t[i])
    k = int(np.argmax(rates))
    return float(rates[k]), float(t[i[k]])


def obstacle_clearance(points: np.ndarray, obstacles: list[tuple[float, float, float]]) -> float:
    """Return the least distance [m] of ``points`` (n, 2) to the surfaces of the obstacles."""
    points = np.asarray(points, dtype=float)[:, :2]
    return float(min(np.min(np.hypot(*(points - (x, y)).T) - r) for x, y, r in obstacles))


def obstacle_overrides(obstacles: list[tuple[float, float, float]]) -> dict[str, list[float]]:
    """Return the shared parameters of circular obstacles ``(x, y, radius)``."""
    return {'obstacles.x': [o[0] for o in obstacles], 'obstacles.y': [o[1] for o in obstacles],
            'obstacles.radius': [o[2] for o in obstacles]}


def start_pose(pose: np.ndarray) -> dict[str, list[float]]:
    """Return the shared overrides that start the robot and its estimate at ``pose``."""
    pose = [float(c) for c in pose]
    return {'initial_pose': pose, 'initial_estimate': pose}


@pytest.fixture
def path_loop(tmp_path, compiled_nmpc) -> Callable[..., PathLoop]:
    """Return a function that starts a :class:`PathLoop`; everything is stopped afterwards."""
    loops: list[PathLoop] = []

    def start(controller: str = 'nmpc_node', estimator: str = 'ekf_node',
              shared: dict[str, Any] | None = None, start_controller: bool = True) -> PathLoop:
        loops.append(PathLoop(tmp_path, estimator, controller, shared or {}, start_controller))
        return loops[-1]

    yield start
    for started in loops:
        started.close()

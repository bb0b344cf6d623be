"""
Rebuild a run (:class:`~p3at_nmpc.evaluation.run_log.SimResult`) from a recorded rosbag2 bag.

The bag is read through the project's independent reader (``rosbags``,
:func:`p3at_nmpc.bag.reader.read_bag`), which shares no code with the bag writer, into the
streams of a :class:`~p3at_nmpc.evaluation.run_log.RunLog`; the samples are made from them
exactly as from an in-process run (alignment, holds, interpolation: see that module).
Topics (docs/design.md section 4, relative to ``namespace`` except ``/diagnostics``):

- ``ground_truth/odom``: the true pose; its header stamps are the sample times ``t_k``;
- ``odometry/filtered``: the estimate and its (x, y, yaw) covariance (entries 0, 1, 5 of the
  row-major 6x6 pose covariance);
- ``cmd_vel`` (Twist or TwistStamped): the command;
- ``reference/current``: the nominal reference pose, ``vr`` (twist.linear.x) and ``wr``
  (twist.angular.z);
- ``/diagnostics``: per-step figures of the node statuses, recognised by their keys
  (``solve_time_ms``: a controller; ``update_time_ms``: an estimator; ``min_clearance_m``:
  the plant's running minimum over every integration step), so that any controller or
  estimator node is understood; a switching controller's ``mode`` is taken from
  ``mode_since_s`` (node clock), so that each switch is placed where it happened, not at the
  next status;
- ``world/markers``: obstacles (namespace ``obstacles``, CYLINDER, scale.x = diameter) and
  landmarks (namespace ``landmarks``) as they stand at the end of the bag.

A message's time is its header stamp, or, for a message without one (Twist) or with a zero
stamp, its log time mapped onto the stamp clock by interpolating the ground truth's (log
time, stamp) pairs, so that a simulated clock faster than the recorder's is followed too.
``collisions`` is the plant's last report, or the entries into an obstacle the samples show.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
from typing import Any

import numpy as np

from ..bag.reader import BagReadError, read_bag
from ..config import SharedConfig
from ..evaluation.metrics import World
from ..evaluation.run_log import RunLog, SimResult
from ..obstacles import Obstacle

__all__ = ['BagRun', 'read_run', 'TOPICS']

#: The topics a run is rebuilt from (relative names are put under the namespace).
TOPICS = {
    'truth': 'ground_truth/odom',
    'estimate': 'odometry/filtered',
    'command': 'cmd_vel',
    'reference': 'reference/current',
    'markers': 'world/markers',
    'diagnostics': '/diagnostics',
}

_COVARIANCE_INDEX = np.array([0, 1, 5])
_CYLINDER, _DELETE, _DELETE_ALL = 3, 2, 3


@dataclass
class BagRun:
    """A run rebuilt from a bag, with its world and what its nodes last reported."""

    run: SimResult
    world: World
    reported: dict[str, dict[str, str]]  # diagnostic status name -> its last key/values
    counts: dict[str, int]  # messages read per topic


def _topic(namespace: str, name: str) -> str:
    if name.startswith('/'):
        return name
    prefix = namespace.strip('/')
    return f'/{prefix}/{name}' if prefix else f'/{name}'


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose(msg: Any) -> list[float]:
    pose = msg.pose.pose
    return [pose.position.x, pose.position.y, _yaw(pose.orientation)]


class _Clock:
    """Message times on the ground truth's stamp clock [ns]."""

    def __init__(self, log_ns: np.ndarray, stamp_ns: np.ndarray) -> None:
        self.log = log_ns.astype(float)
        self.stamp = stamp_ns.astype(float)

    def __call__(self, msg: Any, log_ns: int) -> int:
        header = getattr(msg, 'header', None)
        if header is not None and (header.stamp.sec or header.stamp.nanosec):
            return _stamp_ns(header.stamp)
        if log_ns <= self.log[0]:
            return int(self.stamp[0] + (log_ns - self.log[0]))
        if log_ns >= self.log[-1]:
            return int(self.stamp[-1] + (log_ns - self.log[-1]))
        return int(np.interp(log_ns, self.log, self.stamp))


def _timed(entries: list[tuple[int, Any]], clock: _Clock) -> tuple[np.ndarray, list[Any]]:
    """Return the messages of a topic and their times, sorted by time."""
    times = np.array([clock(msg, log) for log, msg in entries], dtype=np.int64)
    order = np.argsort(times, kind='stable')
    return times[order], [entries[i][1] for i in order]


def _in_namespace(status: Any, namespace: str) -> bool:
    """Whether a diagnostic status comes from a node in ``namespace`` (unknown: yes)."""
    for fqn in (status.hardware_id, status.name):
        if fqn.startswith('/'):
            return fqn.split(' ')[0].rsplit('/', 1)[0] == namespace
    return True


def _number(values: dict[str, str], key: str) -> float:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def _world(times: np.ndarray, arrays: list[Any], epsilon: float) -> World:
    """Return the obstacles and landmarks that the marker arrays leave at the end."""
    markers: dict[tuple[str, int], Any] = {}
    for array in arrays:
        for m in array.markers:
            if m.action == _DELETE_ALL:
                markers.clear()
            elif m.action == _DELETE:
                markers.pop((m.ns, m.id), None)
            else:
                markers[(m.ns, m.id)] = m
    ordered = [markers[key] for key in sorted(markers)]
    obstacles = tuple(Obstacle(m.pose.position.x, m.pose.position.y, 0.5 * m.scale.x, epsilon)
                      for m in ordered if m.ns == 'obstacles' and m.type == _CYLINDER)
    landmarks = tuple((m.pose.position.x, m.pose.position.y) for m in ordered
                      if m.ns == 'landmarks')
    return World(obstacles, landmarks)


def read_run(bag_dir: str | os.PathLike[str], namespace: str = '',
             epsilon: float = SharedConfig().obstacle_epsilon) -> BagRun:
    """
    Rebuild the run recorded in ``bag_dir`` for the robot in ``namespace`` ('' for none).

    ``epsilon`` is the obstacles' relative back-off (the markers carry only the radius).
    Raises :class:`~p3at_nmpc.bag.reader.BagReadError` when the bag has no ground truth.
    """
    names = {key: _topic(namespace, name) for key, name in TOPICS.items()}
    messages = read_bag(bag_dir, names.values())
    counts = {names[key]: len(messages.get(names[key], [])) for key in names}
    truth = messages.get(names['truth'], [])
    if not truth:
        raise BagReadError(f"bag {os.fspath(bag_dir)} has no messages on {names['truth']} "
                           '(wrong namespace?)')
    log = np.array([t for t, _ in truth], dtype=np.int64)
    stamps = np.array([_stamp_ns(m.header.stamp) for _, m in truth], dtype=np.int64)
    clock = _Clock(log, stamps)
    stamps, truth_msgs = _timed(truth, clock)
    timed = {key: _timed(messages.get(names[key], []), clock)
             for key in ('estimate', 'command', 'reference', 'diagnostics', 'markers')}

    epoch = int(stamps[0])

    def seconds(times: np.ndarray) -> np.ndarray:
        return (times - epoch) * 1e-9

    log = RunLog()
    for t, m in zip(seconds(stamps), truth_msgs):
        log.truth.add(t, _pose(m))
    times, msgs = timed['estimate']
    for t, m in zip(seconds(times), msgs):
        cov = np.asarray(m.pose.covariance, dtype=float).reshape(6, 6)
        log.estimates.add(t, (_pose(m), cov[np.ix_(_COVARIANCE_INDEX, _COVARIANCE_INDEX)]))
    times, msgs = timed['command']
    for t, m in zip(seconds(times), msgs):
        twist = getattr(m, 'twist', m)  # TwistStamped or Twist
        log.commands.add(t, [twist.linear.x, twist.angular.z])
    times, msgs = timed['reference']
    for t, m in zip(seconds(times), msgs):
        log.references.add(t, _pose(m) + [m.twist.twist.linear.x, m.twist.twist.angular.z])
    world = _world(*timed['markers'], epsilon)
    reported: dict[str, dict[str, str]] = {}
    times, msgs = timed['diagnostics']
    prefix = _topic(namespace, '').rstrip('/')
    for t, array in zip(seconds(times), msgs):
        for st in array.status:
            if not _in_namespace(st, prefix):
                continue
            values = {kv.key: kv.value for kv in st.values}
            reported[st.name] = values
            if 'solve_time_ms' in values:
                log.steps.add(t, (1e-3 * _number(values, 'solve_time_ms'),
                                  _number(values, 'max_slack'),
                                  int(np.nan_to_num(_number(values, 'fallback_steps'))),
                                  values.get('status', '')))
            if values.get('mode'):
                since = _number(values, 'mode_since_s')
                at = (since * 1e9 - epoch) * 1e-9 if math.isfinite(since) else t
                log.modes.add(min(at, t), values['mode'])
            if 'update_time_ms' in values:
                log.updates.add(t, 1e-3 * _number(values, 'update_time_ms'))
            if 'min_clearance_m' in values:
                log.plant_minima.add(t, _number(values, 'min_clearance_m'))
    plant = [v for v in reported.values() if 'collisions' in v]
    if plant:
        log.collisions = int(_number(plant[-1], 'collisions'))
    return BagRun(log.samples(world.obstacles), world, reported, counts)

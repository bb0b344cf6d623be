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
- ``controller/compute_time`` (``std_msgs/Float64``, seconds): every control step's compute
  time (Fig. 7); a bag without it has only the diagnostics' one step a second;
- ``/diagnostics``: per-step figures of the node statuses, recognised by their keys
  (``solve_time_ms``: a controller; ``update_time_ms``: an estimator; ``min_clearance_m``:
  the plant's running minimum over every integration step), so that any controller or
  estimator node is understood; a switching controller's ``mode`` is taken from
  ``mode_since_s`` (node clock), so that each switch is placed where it happened, not at the
  next status;
- ``world/markers``: obstacles (namespace ``obstacles``, CYLINDER, scale.x = diameter; a
  moving one's velocity from its arrow in ``obstacles/velocity``) and landmarks (namespace
  ``landmarks``) as they stand at the end of the bag, moving ones placed at every sample's
  time from there;
- ``obstacles/detected``: what the controller avoided (known and perceived), as it changed.

A message's time is its header stamp, or, for a message without one (Twist) or with a zero
stamp, its log time mapped onto the stamp clock by interpolating the ground truth's (log
time, stamp) pairs, so that a simulated clock faster than the recorder's is followed too.
``collisions`` is the plant's last report, or the entries into an obstacle the samples show.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
import os
from typing import Any, Iterator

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
    'compute': 'controller/compute_time',
    'markers': 'world/markers',
    'perceived': 'obstacles/detected',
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
    epoch: float = 0.0  # [s] the stamp clock's reading at time 0 of the run's clock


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


def _shown(arrays: list[Any]) -> Iterator[dict[tuple[str, int], Any]]:
    """Yield the markers that stand after each array (DELETEALL, DELETE and ADD applied)."""
    markers: dict[tuple[str, int], Any] = {}
    for array in arrays:
        for m in array.markers:
            if m.action == _DELETE_ALL:
                markers.clear()
            elif m.action == _DELETE:
                markers.pop((m.ns, m.id), None)
            else:
                markers[(m.ns, m.id)] = m
        yield markers


def _obstacles(markers: dict[tuple[str, int], Any], ns: str, epsilon: float
               ) -> tuple[Obstacle, ...]:
    """Return the cylinders of ``ns``, each with the velocity its ``ns/velocity`` arrow shows."""
    found = []
    for key in sorted(markers):
        m = markers[key]
        if m.ns != ns or m.type != _CYLINDER:
            continue
        arrow = markers.get((f'{ns}/velocity', m.id))
        vx = vy = 0.0
        if arrow is not None and len(arrow.points) == 2:  # one second's travel
            vx, vy = arrow.points[1].x - arrow.points[0].x, arrow.points[1].y - arrow.points[0].y
        found.append(Obstacle(m.pose.position.x, m.pose.position.y, 0.5 * m.scale.x, epsilon,
                              vx, vy))
    return tuple(found)


def _world(times: np.ndarray, arrays: list[Any], epsilon: float) -> World:
    """
    Return the obstacles and landmarks that the marker arrays (at ``times`` [s]) leave at the end.

    The obstacles stand where the last array put them at its time: moving ones move on
    from there (and stood back along their velocity before it).
    """
    markers = next(reversed(list(_shown(arrays))), {})  # every item is the one dict
    landmarks = tuple((m.pose.position.x, m.pose.position.y)
                      for key, m in sorted(markers.items()) if m.ns == 'landmarks')
    return World(_obstacles(markers, 'obstacles', epsilon), landmarks,
                 at=float(times[-1]) if len(times) else 0.0)


def _perceived(times: np.ndarray, arrays: list[Any], epsilon: float
               ) -> tuple[tuple[float, tuple[Obstacle, ...]], ...]:
    """Return what the controller avoided after each of its ``obstacles/detected`` arrays."""
    return tuple((float(t), _obstacles(markers, 'obstacles/detected', epsilon))
                 for t, markers in zip(times, _shown(arrays)))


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
             for key in ('estimate', 'command', 'reference', 'compute', 'diagnostics',
                         'markers', 'perceived')}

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
    times, msgs = timed['compute']
    for t, m in zip(seconds(times), msgs):
        log.compute.add(t, m.data)
    times, arrays = timed['markers']
    world = _world(seconds(times), arrays, epsilon)
    times, arrays = timed['perceived']
    world = replace(world, perceived=_perceived(seconds(times), arrays, epsilon))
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
    return BagRun(log.samples(world.obstacles, world.at), world, reported, counts,
                  epoch * 1e-9)

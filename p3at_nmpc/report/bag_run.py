"""
Rebuild a :class:`~p3at_nmpc.loop.simulation.SimResult` from a recorded rosbag2 (MCAP) run.

The bag is read through the project's independent reader (``rosbags``,
:func:`p3at_nmpc.bag.reader.read_bag`), which shares no code with the bag writer.  Topics
(DESIGN section 4, relative to ``namespace`` except ``/diagnostics``):

- ``ground_truth/odom``: the true pose; its header stamps are the sample times ``t_k``;
- ``odometry/filtered``: the estimate and its (x, y, yaw) covariance (entries 0, 1, 5 of the
  row-major 6x6 pose covariance);
- ``cmd_vel`` (Twist or TwistStamped): the command;
- ``reference/current``: the nominal reference pose, ``vr`` (twist.linear.x) and ``wr``
  (twist.angular.z);
- ``/diagnostics``: per-step figures of the node statuses, recognised by their keys
  (``solve_time_ms``: a controller; ``update_time_ms``: an estimator; ``min_clearance_m``:
  the plant), so that any controller or estimator node is understood;
- ``world/markers``: obstacles (namespace ``obstacles``, CYLINDER, scale.x = diameter) and
  landmarks (namespace ``landmarks``) as they stand at the end of the bag.

Time and alignment.  A message's time is its header stamp, or, for a message without one
(Twist) or with a zero stamp, its log time mapped onto the stamp clock by interpolating the
ground truth's (log time, stamp) pairs, so that a simulated clock faster than the recorder's is
followed too.  Sample ``k`` covers ``[t_k, t_k+1)`` (the last one ``dt`` long, dt the median
spacing).  The estimate, the command and the reference of sample ``k`` are held from the latest
message before ``t_k+1`` (a zero-order hold evaluated at the end of the sample): the estimate
stamped with the measurement of ``t_k`` and the command and reference computed from it, which
arrive within the sample when the loop latency is below dt.  A diagnostic message is an event:
it fills the sample whose interval holds its time, and samples without one keep NaN (solve and
update times, slack), 0 (fallback steps) and '' (status), so the compute-time figures count only
the steps actually reported.  The run starts at the first sample that holds a reference (the
controller's trajectory clock has started); ``t`` counts from there.

Clearance is the ground-truth position's distance to the obstacles, sharpened by the plant's
``min_clearance_m`` (its minimum over every integration step): where the reported minimum
drops between two reports, the sample of that interval closest to an obstacle takes it.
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
from ..loop.simulation import SimResult
from ..model import wrap_angle
from ..obstacles import clearance, Obstacle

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


def _hold(times: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Index of the latest message before each sample's end (-1: none yet)."""
    return np.searchsorted(times, ends, side='left') - 1


def _sample_of(times: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Index of the sample whose interval holds each time (-1: outside the run)."""
    k = np.searchsorted(starts, times, side='right') - 1
    return np.where((k >= 0) & (times < ends[np.maximum(k, 0)]), k, -1)


def _interpolate(rows: np.ndarray, stamps: np.ndarray, times: np.ndarray,
                 values: list[Any]) -> np.ndarray:
    """
    Set ``rows`` to the reference interpolated at the ground-truth ``stamps``.

    The controller's timer is not in phase with the plant's samples, so holding the latest
    reference would pair a true pose with a reference up to one period older (an error of up
    to vr dt along the path); the reference is smooth, so it is interpolated instead (the
    heading unwrapped).  Return the mask of the samples inside the reference's time span.
    """
    inside = np.zeros(len(stamps), dtype=bool)
    if len(times) == 0:
        return inside
    table = np.asarray(values, dtype=float)
    table[:, 2] = np.unwrap(table[:, 2])
    inside = (stamps >= times[0]) & (stamps <= times[-1])
    for j in range(table.shape[1]):
        rows[inside, j] = np.interp(stamps[inside], times, table[:, j])
    rows[inside, 2] = wrap_angle(rows[inside, 2])
    return inside


def _fill(rows: np.ndarray, held: np.ndarray, values: list[Any]) -> None:
    """Set ``rows[k] = values[held[k]]`` wherever a message is held."""
    have = held >= 0
    if have.any():
        rows[have] = np.asarray(values, dtype=float)[held[have]]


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


def _sharpen_clearance(gaps: np.ndarray, reports: list[tuple[int, float]]) -> None:
    """Fold the plant's running minimum clearance into the samples where it dropped."""
    lowest, first = math.inf, 0
    for k, reported in reports:
        span = gaps[first:k + 1]
        if reported < lowest and span.size and reported < span.min():
            j = first + int(np.argmin(span))
            gaps[j] = reported
        lowest, first = min(lowest, reported), k + 1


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
    n = len(stamps)
    step = int(np.median(np.diff(stamps))) if n > 1 else 0
    ends = np.append(stamps[1:], stamps[-1] + step)
    timed = {key: _timed(messages.get(names[key], []), clock)
             for key in ('estimate', 'command', 'reference', 'diagnostics', 'markers')}

    x_true = np.array([_pose(m) for m in truth_msgs])
    x_hat = np.full((n, 3), np.nan)
    P = np.full((n, 3, 3), np.nan)
    u = np.full((n, 2), np.nan)
    reference = np.full((n, 5), np.nan)
    times, msgs = timed['estimate']
    _fill(x_hat, _hold(times, ends), [_pose(m) for m in msgs])
    _fill(P, _hold(times, ends), [np.asarray(m.pose.covariance, dtype=float).reshape(6, 6)[
        np.ix_(_COVARIANCE_INDEX, _COVARIANCE_INDEX)] for m in msgs])
    times, msgs = timed['command']
    twists = [getattr(m, 'twist', m) for m in msgs]  # TwistStamped or Twist
    _fill(u, _hold(times, ends), [[tw.linear.x, tw.angular.z] for tw in twists])
    times, msgs = timed['reference']
    covered = _interpolate(reference, stamps, times, [
        _pose(m) + [m.twist.twist.linear.x, m.twist.twist.angular.z] for m in msgs])

    world = _world(*timed['markers'], epsilon)
    gaps = np.asarray(clearance(x_true[:, :2], world.obstacles), dtype=float)
    solve_time = np.full(n, np.nan)
    update_time = np.full(n, np.nan)
    max_slack = np.full(n, np.nan)
    fallback = np.zeros(n, dtype=int)
    status = [''] * n
    reported: dict[str, dict[str, str]] = {}
    plant_reports = []
    times, msgs = timed['diagnostics']
    prefix = _topic(namespace, '').rstrip('/')
    for k, array in zip(_sample_of(times, stamps, ends), msgs):
        for st in array.status:
            if not _in_namespace(st, prefix):
                continue
            values = {kv.key: kv.value for kv in st.values}
            reported[st.name] = values
            if k < 0:
                continue
            if 'solve_time_ms' in values:
                solve_time[k] = 1e-3 * _number(values, 'solve_time_ms')
                max_slack[k] = _number(values, 'max_slack')
                fallback[k] = int(np.nan_to_num(_number(values, 'fallback_steps')))
                status[k] = values.get('status', '')
            if 'update_time_ms' in values:
                update_time[k] = 1e-3 * _number(values, 'update_time_ms')
            if 'min_clearance_m' in values:
                plant_reports.append((int(k), _number(values, 'min_clearance_m')))
    _sharpen_clearance(gaps, plant_reports)
    plant = [v for v in reported.values() if 'collisions' in v]
    inside = gaps < 0.0
    collisions = (int(_number(plant[-1], 'collisions')) if plant else
                  int(np.count_nonzero(inside[1:] & ~inside[:-1])))

    started = np.flatnonzero(covered)
    start = int(started[0]) if started.size else 0
    run = SimResult(
        t=(stamps[start:] - stamps[start]) * 1e-9, x_true=x_true[start:], x_hat=x_hat[start:],
        P=P[start:], u=u[start:], reference=reference[start:], solve_time=solve_time[start:],
        update_time=update_time[start:], clearance=gaps[start:], status=status[start:],
        max_slack=max_slack[start:], fallback_steps=fallback[start:], collisions=collisions)
    return BagRun(run, world, reported, counts)

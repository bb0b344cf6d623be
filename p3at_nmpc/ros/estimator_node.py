"""
The body that ``ekf_node`` and ``mhe_node`` share: messages in, odometry/filtered out.

Subscribes ``cmd_vel`` (Twist, or TwistStamped with ``cmd_vel_stamped: true``; reliable,
depth 10), ``sensors/heading`` (Imu) and ``sensors/landmarks`` (PointCloud2) with the
sensor-data profile, and publishes ``odometry/filtered`` (reliable, depth 10) and
``/diagnostics`` (DESIGN section 4).

Samples: the plant stamps the heading and the landmarks of one sample alike.  The two are
paired by stamp and fused as one measurement; one that waits longer than ``pair_timeout``
for its partner is fused alone (the partner, if it comes, is fused on its own: the EKF
fuses it at the same time, the MHE places it by its stamp).  A sample newer than the
estimate is first predicted to, under the time average of the zero-order-held commands in
between (a command older than ``cmd_vel_timeout`` counts as a stop, as the P3-AT's watchdog
does); a sample older than the estimate is handed to the estimator, which places it (MHE)
or drops and counts it (EKF, and the MHE beyond its window).  Times are kept as integer
nanoseconds and given to the estimator relative to the first sample, so no precision is
lost to float seconds since 1970.

``odometry/filtered`` is published after every processed sample once the estimator is
localised (a sample has fixed the pose or confirmed the prior: a heading-only first sample
leaves the position at the prior, which a controller must not act on), stamped with the
time of the newest sample used, with the pose covariance (x, y, yaw) and, as twist, the
command in effect.  A malformed message (PointCloud2 with missing fields, wrong sizes or an unknown
landmark id; an Imu without orientation; a message without a stamp, or stamped more than
``max_stamp_ahead`` ahead of the node's clock) is rejected with a throttled warning and
counted; the estimate is untouched by it, and its partner is fused alone.  A non-finite cmd_vel is
counted too, and taken as a stop, as the plant takes it.

The estimator checks every sample itself (:mod:`p3at_nmpc.estimation.consistency`): a
heading or landmark beyond its innovation gate is not fused and counts in
``messages_rejected`` (its sample, once) and ``elements_gated``; a prior or an estimate
grossly inconsistent with a sample is replaced by the pose that sample fixes, which is
logged and counted in ``reinitialisations``.  So a node restarted mid-run publishes a
right first estimate, not one pulled 0.2-0.4 m off by the mission's start pose.  A warning
of the estimator (the MHE's possible actuator fault) is reported as WARN, held until the
next publication of the diagnostics so that a short episode is not missed.
"""

from __future__ import annotations

from bisect import bisect_right, insort
from dataclasses import dataclass
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, PointCloud2

from .conversions import (command_from_twist, measurement_from_msgs, MessageError,
                          odometry_msg, parse_heading, parse_landmarks)
from .node_base import ConfiguredNode, OK, WARN
from ..config import SharedConfig
from ..estimation.common import EstimatorNodeConfig

__all__ = ['EstimatorNode']

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
_NS = 1_000_000_000
_STALE = 1.0  # [s] without a sample: the diagnostics warn


@dataclass
class _Sample:
    """The well-formed messages of one stamp received so far (None: not yet)."""

    received: float  # [s] node time of the first part
    heading: float | None = None
    landmarks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    parts: int = 0


def _nanoseconds(stamp: Time) -> int:
    return stamp.sec * _NS + stamp.nanosec


def _stamp(ns: int) -> Time:
    return Time(sec=ns // _NS, nanosec=ns % _NS)


class EstimatorNode(ConfiguredNode):
    """An estimator (``factory(shared, config)``) behind the topics of DESIGN section 4."""

    def __init__(self, node_name: str, config_class: type,
                 factory: Callable[[SharedConfig, Any], Any]) -> None:
        """Declare the parameters, build the estimator, and subscribe."""
        super().__init__(node_name, {'shared': (SharedConfig, ''),
                                     'node': (EstimatorNodeConfig, ''),
                                     'estimator': (config_class, '')})
        shared = self.config('shared')
        self.estimator = factory(shared, self.config('estimator'))
        self._samples: dict[int, _Sample] = {}
        self._commands: list[tuple[int, np.ndarray]] = []  # (ns, [v, w]), by time
        self._origin: int | None = None  # stamp of the first sample: the estimator's t = 0
        self._latest: int | None = None  # stamp of the estimate
        self.messages_rejected = 0
        self.points_skipped = 0
        self._reinitialisations = 0
        self._gated = 0
        self._warning = ''  # the estimator's latest warning, held until published
        self.update_time = 0.0
        self.update_time_max = 0.0
        cmd_type = TwistStamped if shared.cmd_vel_stamped else Twist
        self.create_subscription(cmd_type, 'cmd_vel', self._on_cmd_vel, RELIABLE)
        self.create_subscription(Imu, 'sensors/heading', self._on_heading,
                                 qos_profile_sensor_data)
        self.create_subscription(PointCloud2, 'sensors/landmarks', self._on_landmarks,
                                 qos_profile_sensor_data)
        self.odom_pub = self.create_publisher(Odometry, 'odometry/filtered', RELIABLE)
        timeout = self.config('node').pair_timeout
        if timeout > 0.0:
            self.create_timer(0.5 * timeout, self._fuse_waiting)
        self.get_logger().info(
            f'{type(self.estimator).__name__} with {len(shared.landmarks_x)} landmarks, '
            f'prior {list(shared.initial_estimate)}')

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _reject(self, topic: str, err: Exception) -> None:
        self.messages_rejected += 1
        self.get_logger().warning(f'rejected a {topic} message ({self.messages_rejected} so '
                                  f'far): {err}', throttle_duration_sec=5.0)

    def _on_cmd_vel(self, msg: Twist | TwistStamped) -> None:
        """Record the command clipped to (15), as the plant takes it; a non-finite one: stop."""
        try:
            u = command_from_twist(msg)
        except MessageError as err:
            self._reject('cmd_vel', err)
            u = np.zeros(2)
        shared = self.config('shared')  # clipped before averaging: 1e308 * 1e9 ns is inf
        u = np.clip(u, [shared.v_min, -shared.w_max], [shared.v_max, shared.w_max])
        stamped = isinstance(msg, TwistStamped) and (msg.header.stamp.sec or
                                                     msg.header.stamp.nanosec)
        insort(self._commands, (_nanoseconds(msg.header.stamp) if stamped else self._now(), u),
               key=lambda c: c[0])

    def _on_heading(self, msg: Imu) -> None:
        try:
            ns = self._sample_stamp(msg.header.stamp)
            heading = parse_heading(msg)
        except MessageError as err:
            self._reject('sensors/heading', err)
            return
        self._receive(ns, heading=heading)

    def _on_landmarks(self, msg: PointCloud2) -> None:
        try:
            ns = self._sample_stamp(msg.header.stamp)
            ids, ranges, bearings, skipped = parse_landmarks(msg, self.estimator.n_landmarks)
        except MessageError as err:
            self._reject('sensors/landmarks', err)
            return
        self.points_skipped += skipped
        self._receive(ns, landmarks=(ids, ranges, bearings))

    def _sample_stamp(self, stamp: Time) -> int:
        """Return a sensor message's stamp [ns]; MessageError if unset or too far ahead."""
        ns = _nanoseconds(stamp)
        if ns == 0:
            raise MessageError('header.stamp is not set')
        now = self._now()  # 0: a simulated clock that has not started yet
        ahead = self.config('node').max_stamp_ahead
        if now > 0 and ns - now > ahead * _NS:
            raise MessageError(f"stamped {(ns - now) / _NS:.6g} s ahead of this node's clock "
                               f'(max_stamp_ahead {ahead:g} s)')
        return ns

    def _receive(self, ns: int, **part: Any) -> None:
        """File one part of the sample stamped ``ns``; fuse it when it is complete."""
        sample = self._samples.setdefault(ns, _Sample(received=self._now() / _NS))
        for key, value in part.items():
            setattr(sample, key, value)
        sample.parts += 1
        if sample.parts >= 2 or self.config('node').pair_timeout == 0.0:
            for stamp in sorted(s for s in self._samples if s <= ns):
                self._fuse(stamp, self._samples.pop(stamp))

    def _fuse_waiting(self) -> None:
        """Fuse the samples whose partner has not come within ``pair_timeout``."""
        late = self._now() / _NS - self.config('node').pair_timeout
        for stamp in sorted(s for s, sample in self._samples.items() if sample.received <= late):
            self._fuse(stamp, self._samples.pop(stamp))

    def _fuse(self, ns: int, sample: _Sample) -> None:
        """Predict to the sample (if newer), correct with it, publish."""
        start = time.perf_counter()
        if self._origin is None:
            self._origin = self._latest = ns
        est = self.estimator
        if ns > self._latest:
            est.predict(self._mean_command(self._latest, ns), (ns - self._latest) / _NS)
            self._latest = ns
        dropped = est.stats.measurements_dropped
        est.correct(measurement_from_msgs((ns - self._origin) / _NS, sample.heading,
                                          sample.landmarks))
        self.update_time = time.perf_counter() - start
        self.update_time_max = max(self.update_time_max, self.update_time)
        self._forget_commands()
        self._report(est)
        if est.stats.measurements_dropped == dropped and est.localised:
            x, cov = est.estimate()
            v, w = self._mean_command(self._latest, self._latest + 1)  # in effect now
            self.odom_pub.publish(odometry_msg(_stamp(self._latest), x, cov, v, w))

    def _report(self, est: Any) -> None:
        """Log what the estimator's checks did with the sample; hold its warning."""
        stats = est.stats
        if stats.reinitialisations != self._reinitialisations:
            self._reinitialisations = stats.reinitialisations
            self.get_logger().warning(est.consistency.last_event)
        if stats.measurements_gated != self._gated:
            self._gated = stats.measurements_gated
            self.get_logger().warning(
                f'refused {stats.elements_gated} headings / landmarks so far: beyond the '
                'innovation gate', throttle_duration_sec=5.0)
        warning = est.warning
        if warning and warning != self._warning:
            self.get_logger().warning(warning, throttle_duration_sec=5.0)
        self._warning = warning or self._warning

    def publish_diagnostics(self) -> None:
        """Publish the status, then forget a warning that has been published."""
        super().publish_diagnostics()
        self._warning = self.estimator.warning

    def _mean_command(self, start: int, stop: int) -> np.ndarray:
        """Average the held commands over [start, stop) ns (a stale one counts as zero)."""
        timeout = int(self.config('node').cmd_vel_timeout * _NS)
        times = [c[0] for c in self._commands]
        i = bisect_right(times, start) - 1
        total, t = np.zeros(2), start
        while t < stop:
            end = min(stop, times[i + 1] if i + 1 < len(times) else stop)
            if i >= 0:
                held = min(end, times[i] + timeout) - t
                total += self._commands[i][1] * max(held, 0)
            t, i = end, i + 1
        return total / (stop - start)

    def _forget_commands(self) -> None:
        """Drop the commands that ended before the estimate's time."""
        times = [c[0] for c in self._commands]
        del self._commands[:max(bisect_right(times, self._latest) - 1, 0)]

    def check_config(self, key: str, config: Any) -> str | None:
        """Refuse a change of the number of landmarks: the solvers are built for it."""
        if key == 'shared' and len(config.landmarks_x) != self.estimator.n_landmarks:
            return (f"'landmarks.x' cannot change its length ({self.estimator.n_landmarks}) "
                    'while the node runs')
        return None

    def on_config_changed(self, key: str, config: Any) -> None:
        """Hand new noise, landmark positions or estimator settings to the estimator."""
        self.estimator.configure(self.config('shared'), self.config('estimator'))

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return the DESIGN section 4 keys, the estimator's counters and its own figures."""
        stats = self.estimator.stats
        level, message = OK, 'running'
        if self._latest is None:
            level, message = WARN, 'waiting for sensors/heading and sensors/landmarks'
        elif self._now() - self._latest > _STALE * _NS:
            level, message = WARN, f'no sensor sample for more than {_STALE:g} s'
        elif not self.estimator.localised:
            level, message = WARN, ('not publishing: waiting for a sample that fixes the pose '
                                    '(the heading and a landmark, or two landmarks)')
        elif self._warning or self.estimator.warning:
            level, message = WARN, self._warning or self.estimator.warning
        return level, message, {
            'update_time_ms': round(self.update_time * 1e3, 4),
            'update_time_ms_max': round(self.update_time_max * 1e3, 4),
            'measurements_used': stats.measurements_used,
            'messages_rejected': (self.messages_rejected + stats.measurements_dropped
                                  + stats.measurements_gated),
            'measurements_dropped': stats.measurements_dropped,
            'elements_skipped': stats.elements_skipped + self.points_skipped,
            'elements_gated': stats.elements_gated,
            'reinitialisations': stats.reinitialisations,
            **self.estimator.diagnostics()}

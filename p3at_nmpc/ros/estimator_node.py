"""
The body that ``ekf_node`` and ``mhe_node`` share: messages in, ``odometry/filtered`` out.

Takes the commands as the plant does (:class:`~.command_inputs.CommandInputs`:
``command.sources``, ``e_stop``; the estimate is predicted with the command the robot obeys),
subscribes ``sensors/heading`` (Imu) and ``sensors/landmarks`` (PointCloud2; one longer than
``max_message_bytes`` is refused unread) with the sensor-data profile, and publishes
``odometry/filtered`` (reliable, depth 10) and ``/diagnostics`` (docs/design.md, section 4).

Everything between the messages and the estimate -- pairing by stamp, the stamp checks, the
commands' hold and watchdog, prediction, the counters and the status -- is the
:class:`~p3at_nmpc.loop.estimator_loop.EstimatorLoop`'s, the same object the in-process
simulation runs; the node converts messages (:mod:`.conversions`, which refuses malformed
ones) and publishes what the loop returns.  Times are the node clock's, in nanoseconds.
"""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, PointCloud2

from .bounded import subscribe_bounded
from .command_inputs import CommandInputs
from .conversions import (command_from_twist, MessageError, odometry_msg, parse_heading,
                          parse_landmarks)
from .node_base import ConfiguredNode, level_byte, RosLog
from .qos import RELIABLE
from ..app import roster
from ..config import SharedConfig
from ..loop.command_mux import CommandConfig
from ..loop.estimator_loop import Estimate, EstimatorLoop, EstimatorLoopConfig, NS

__all__ = ['EstimatorNode']


def _nanoseconds(stamp: Time) -> int:
    return stamp.sec * NS + stamp.nanosec


def _stamp(ns: int) -> Time:
    return Time(sec=ns // NS, nanosec=ns % NS)


class EstimatorNode(ConfiguredNode):
    """An estimator of the roster behind the topics of the module text."""

    def __init__(self, entry: roster.Entry, **kwargs: Any) -> None:
        """
        Declare the parameters of ``entry``, build its estimator and loop, and subscribe.

        ``kwargs`` go to :class:`rclpy.node.Node` (``cli_args`` in a shared process).
        """
        super().__init__(entry.node, {'shared': (SharedConfig, ''),
                                      'node': (EstimatorLoopConfig, ''),
                                      'command': (CommandConfig, ''),
                                      'estimator': (roster.load(entry.sections[-1]), '')},
                         **kwargs)
        shared = self.config('shared')
        estimator = roster.load(entry.core)(shared, self.config('estimator'))
        self.loop = EstimatorLoop(estimator, shared, self.config('node'), RosLog(self),
                                  self.config('command'))
        self.inputs = CommandInputs(self, self.loop.mux, shared.cmd_vel_stamped,
                                    self._on_cmd_vel, lambda: self._now() / NS,
                                    lambda: self.loop.commands_changed(self._now()))
        self.create_subscription(Imu, 'sensors/heading', self._on_heading,
                                 qos_profile_sensor_data)
        subscribe_bounded(self, PointCloud2, 'sensors/landmarks', self._on_landmarks,
                          qos_profile_sensor_data, lambda: self.config('node').max_message_bytes,
                          lambda reason: self.loop.reject('sensors/landmarks', reason))
        self.odom_pub = self.create_publisher(Odometry, 'odometry/filtered', RELIABLE)
        timeout = self.config('node').pair_timeout
        if timeout > 0.0:
            self.create_timer(0.5 * timeout, self._fuse_waiting)
        self.get_logger().info(
            f'{type(self.estimator).__name__} with {len(shared.landmarks_x)} landmarks, '
            f'prior {list(shared.initial_estimate)}')

    @property
    def estimator(self) -> Any:
        """Return the estimator the loop runs."""
        return self.loop.estimator

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_cmd_vel(self, index: int, msg: Twist | TwistStamped, sequence: int | None) -> None:
        try:
            u = command_from_twist(msg)
        except MessageError as err:
            self.loop.reject('cmd_vel', str(err))
            u = None
        stamp = _nanoseconds(msg.header.stamp) if isinstance(msg, TwistStamped) else 0
        self.loop.on_command(u, stamp or None, self._now(), index, sequence)

    def _on_heading(self, msg: Imu) -> None:
        try:
            heading = parse_heading(msg)
        except MessageError as err:
            self.loop.reject('sensors/heading', str(err))
            return
        self._publish(self.loop.on_heading(_nanoseconds(msg.header.stamp), heading,
                                           self._now()))

    def _on_landmarks(self, msg: PointCloud2) -> None:
        try:
            ids, ranges, bearings, skipped = parse_landmarks(msg, self.estimator.n_landmarks)
        except MessageError as err:
            self.loop.reject('sensors/landmarks', str(err))
            return
        self._publish(self.loop.on_landmarks(_nanoseconds(msg.header.stamp),
                                             (ids, ranges, bearings), skipped, self._now()))

    def _fuse_waiting(self) -> None:
        self._publish(self.loop.poll(self._now()))

    def _publish(self, estimates: list[Estimate]) -> None:
        for e in estimates:
            self.odom_pub.publish(odometry_msg(_stamp(e.stamp), e.pose, e.covariance, e.v, e.w))

    def check_config(self, key: str, config: Any) -> str | None:
        """Refuse a change of the number of landmarks: the solvers are built for it."""
        if key == 'shared' and len(config.landmarks_x) != self.estimator.n_landmarks:
            return (f"'landmarks.x' cannot change its length ({self.estimator.n_landmarks}) "
                    'while the node runs')
        return None

    def on_config_changed(self, key: str, config: Any) -> None:
        """Hand new noise, landmarks or settings to the estimator and the loop."""
        self.estimator.configure(self.config('shared'), self.config('estimator'))
        self.loop.configure(self.config('shared'), self.config('node'))

    def publish_diagnostics(self) -> None:
        """Publish the status, then forget a warning that has been published."""
        super().publish_diagnostics()
        self.loop.published()

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return the loop's status."""
        status = self.loop.status()
        return level_byte(status.level), status.message, status.values

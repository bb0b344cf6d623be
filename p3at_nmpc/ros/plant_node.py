"""
``plant_node`` (node ``p3at_plant``): the simulated P3-AT over ROS.

Subscribes ``cmd_vel`` (Twist, or TwistStamped with ``cmd_vel_stamped: true``), integrates
the true state at ``rate`` Hz with a zero-order hold of the last valid command (clipped to
the bounds (15)), and publishes every ``dt`` seconds ``ground_truth/odom``,
``sensors/heading`` and ``sensors/landmarks``; ``world/markers`` (transient local) at start
and whenever the obstacles change; ``/diagnostics`` every second.

Watchdog: no valid command for ``cmd_vel_timeout`` seconds stops the robot (logged and
counted in ``watchdog_stops``).  A command with NaN or Inf is rejected, counted in
``cmd_vel_rejected``, logged at most once per second, and treated as a stop.

Time: by default the node runs in real time on its ROS clock.  With ``clock.publish: true``
it owns time instead: it publishes ``/clock`` and advances ``real_time_factor`` times faster
than the wall clock; the other nodes then run with ``use_sim_time: true``.
"""

from __future__ import annotations

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, PointCloud2
from visualization_msgs.msg import Marker, MarkerArray

from .conversions import (command_from_twist, heading_msg, landmarks_msg, MessageError,
                          ODOM_FRAME, odometry_msg)
from .node_base import ConfiguredNode, ERROR, OK, run_node, WARN
from ..config import SharedConfig
from ..obstacles import obstacles_from_config
from ..plant import ClockConfig, Plant, PlantConfig

__all__ = ['PlantNode', 'main']

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class PlantNode(ConfiguredNode):
    """The P3-AT simulator node: one :class:`Plant` behind the topics of DESIGN section 4."""

    def __init__(self) -> None:
        """Declare parameters, build the plant, and start the integration timer."""
        super().__init__('p3at_plant', {'shared': (SharedConfig, ''), 'plant': (PlantConfig, ''),
                                        'clock': (ClockConfig, '')})
        shared, config = self.config('shared'), self.config('plant')
        clock_config = self.config('clock')
        self.plant = Plant(shared, config)
        self.command = np.zeros(2)
        self.cmd_vel_rejected = 0
        self.watchdog_stops = 0
        self._last_command: Time | None = None
        self._stopped = True
        self._ticks = 0
        self._loop_rate = 0.0
        self._rate_window_start = self._wall_now()
        self._next_sample = 0.0

        cmd_type = TwistStamped if shared.cmd_vel_stamped else Twist
        self.create_subscription(cmd_type, 'cmd_vel', self._on_cmd_vel, RELIABLE)
        self.odom_pub = self.create_publisher(Odometry, 'ground_truth/odom', RELIABLE)
        self.heading_pub = self.create_publisher(Imu, 'sensors/heading', RELIABLE)
        self.landmarks_pub = self.create_publisher(PointCloud2, 'sensors/landmarks', RELIABLE)
        self.markers_pub = self.create_publisher(MarkerArray, 'world/markers', LATCHED)
        self.clock_pub = None
        period = 1.0 / config.rate
        if clock_config.publish:
            self.clock_pub = self.create_publisher(ClockMsg, '/clock', 10)
            self._sim_start = self._wall_now()
            self.create_timer(period / clock_config.real_time_factor, self._tick,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self._last_tick = self.get_clock().now()
            self._t0 = self._last_tick
            self.create_timer(period, self._tick)
        self._publish_markers()
        self._sample()
        self.get_logger().info(
            f'P3-AT at {list(np.round(self.plant.state, 3))}, {config.rate:g} Hz, sensors every '
            f'{shared.dt:g} s, {len(self.plant.landmarks)} landmarks, '
            f'{len(self.plant.obstacles)} obstacles, cmd_vel_timeout {config.cmd_vel_timeout:g} s')

    @staticmethod
    def _wall_now() -> float:
        return Clock(clock_type=ClockType.STEADY_TIME).now().nanoseconds * 1e-9

    def _now(self) -> Time:
        """Return the plant's time as a ROS time: simulated (clock mode) or the node clock."""
        if self.clock_pub is not None:
            return Time(nanoseconds=int(round(self.plant.t * 1e9)))
        return self.get_clock().now()

    def _on_cmd_vel(self, msg: Twist | TwistStamped) -> None:
        try:
            u = command_from_twist(msg)
        except MessageError as err:
            self.cmd_vel_rejected += 1
            self.command = np.zeros(2)
            self.get_logger().warning(f'rejected cmd_vel ({self.cmd_vel_rejected} so far): '
                                      f'{err}; stopping', throttle_duration_sec=1.0)
            return
        self.command = u
        self._last_command = self._now()
        if self._stopped:
            self._stopped = False

    def _held_command(self) -> np.ndarray:
        """Return the zero-order-held command, or zero once the watchdog has expired."""
        if self._last_command is None:
            return np.zeros(2)
        age = (self._now() - self._last_command).nanoseconds * 1e-9
        if age > self.config('plant').cmd_vel_timeout:
            if not self._stopped:
                self._stopped = True
                self.watchdog_stops += 1
                self.get_logger().warning(
                    f'no valid cmd_vel for {age:.2f} s (cmd_vel_timeout '
                    f'{self.config("plant").cmd_vel_timeout:g} s): stopping the robot')
            self.command = np.zeros(2)
        return self.command

    def _tick(self) -> None:
        """Integrate one period and publish the sensors when a sample time is reached."""
        if self.clock_pub is not None:
            step = 1.0 / self.config('plant').rate
            self.plant.step(self._held_command(), step)
            self.clock_pub.publish(ClockMsg(clock=self._now().to_msg()))
        else:
            now = self.get_clock().now()
            elapsed = (now - self._last_tick).nanoseconds * 1e-9
            self._last_tick = now
            if elapsed <= 0.0:
                return
            # After a stall (a suspended process), integrate at most one second.
            self.plant.step(self._held_command(), min(elapsed, 1.0))
            self.plant.t = (now - self._t0).nanoseconds * 1e-9
        self._count_tick()
        if self.plant.t + 1e-9 >= self._next_sample:
            self._sample()

    def _count_tick(self) -> None:
        self._ticks += 1
        wall = self._wall_now()
        if wall - self._rate_window_start >= 1.0:
            self._loop_rate = self._ticks / (wall - self._rate_window_start)
            self._ticks = 0
            self._rate_window_start = wall

    def _sample(self) -> None:
        """Publish ground truth and one sensor sample, all with the same stamp."""
        shared = self.config('shared')
        self._next_sample += shared.dt
        if self._next_sample <= self.plant.t:
            self._next_sample = self.plant.t + shared.dt
        stamp = self._now().to_msg()
        v, w = self.plant.velocity()
        self.odom_pub.publish(odometry_msg(stamp, self.plant.state, np.zeros((3, 3)), v, w))
        if not self.config('plant').sensors_enabled:
            return
        z = self.plant.measure()
        self.heading_pub.publish(heading_msg(stamp, z.heading, shared.sigma_heading))
        self.landmarks_pub.publish(landmarks_msg(stamp, z.landmark_ids, z.ranges, z.bearings))

    def _publish_markers(self) -> None:
        shared = self.config('shared')
        markers = MarkerArray()
        markers.markers.append(Marker(action=Marker.DELETEALL))
        stamp = self._now().to_msg()
        for i, obstacle in enumerate(self.plant.obstacles):
            markers.markers.append(self._marker(
                'obstacles', i, Marker.CYLINDER, obstacle.x, obstacle.y,
                2.0 * obstacle.radius, (0.8, 0.1, 0.1), stamp))
        for i, (x, y) in enumerate(zip(shared.landmarks_x, shared.landmarks_y)):
            markers.markers.append(self._marker('landmarks', i, Marker.CUBE, x, y, 0.2,
                                                (0.1, 0.3, 0.9), stamp))
        self.markers_pub.publish(markers)

    @staticmethod
    def _marker(ns: str, i: int, kind: int, x: float, y: float, size: float,
                rgb: tuple[float, float, float], stamp) -> Marker:
        m = Marker(ns=ns, id=i, type=kind, action=Marker.ADD)
        m.header.frame_id = ODOM_FRAME
        m.header.stamp = stamp
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), 0.25
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = float(size)
        m.scale.z = 0.5
        m.color.r, m.color.g, m.color.b = rgb
        m.color.a = 0.8
        m.lifetime = Duration(seconds=0).to_msg()
        return m

    def on_config_changed(self, key: str, config) -> None:
        """Apply runtime changes: obstacles and noise (shared), faults and sensors (plant)."""
        if key == 'shared':
            self.plant.shared = config
            self.plant.set_obstacles(obstacles_from_config(config))
            self._publish_markers()
        elif key == 'plant':
            self.plant.config = config

    def diagnostic_values(self):
        """Return counters and the loop rate for ``/diagnostics`` (DESIGN section 4 keys)."""
        p = self.plant
        level, message = OK, 'running'
        if self._stopped and self._last_command is not None:
            level, message = WARN, 'stopped: no valid cmd_vel within cmd_vel_timeout'
        if p.min_clearance < 0.0:
            level, message = ERROR, f'collision: {p.collisions} obstacle entries'
        return level, message, {
            'cmd_vel_rejected': self.cmd_vel_rejected, 'watchdog_stops': self.watchdog_stops,
            'collisions': p.collisions, 'min_clearance_m': round(p.min_clearance, 6),
            'loop_rate_hz': round(self._loop_rate, 2), 'sim_time_s': round(p.t, 3),
            'x': round(float(p.state[0]), 4), 'y': round(float(p.state[1]), 4),
            'theta': round(float(p.state[2]), 4)}


def main(args: list[str] | None = None) -> None:
    """Console script ``plant_node``."""
    run_node(PlantNode, args)


if __name__ == '__main__':
    main()

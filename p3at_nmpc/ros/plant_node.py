"""
``plant_node`` (node ``p3at_plant``): the simulated P3-AT over ROS.

Subscribes the command sources ``command.sources`` (default ``cmd_vel``; Twist, or
TwistStamped with ``cmd_vel_stamped: true``; best effort, depth 1, a lifespan: only the
newest counts, and a stamped one older than ``cmd_vel_timeout`` not at all) and
``e_stop`` (``std_msgs/Bool``, latched or not); a timer at ``rate`` Hz ticks the
:class:`~p3at_nmpc.loop.plant_loop.PlantLoop` (the same object the in-process simulation runs:
one commander (:mod:`p3at_nmpc.loop.command_mux`), the zero-order hold of the command in effect,
clipped to the bounds (15), the watchdog, the samples) and publishes every ``dt`` seconds
``ground_truth/odom``, ``sensors/heading`` and ``sensors/landmarks``; every
``1 / sensors.scan.rate`` seconds ``scan`` (``sensor_msgs/LaserScan`` in frame ``laser``,
stamped with its scan time; :mod:`p3at_nmpc.perception.laser`); ``world/markers`` (transient
local) at start, whenever the obstacles change, and every :data:`MARKER_PERIOD` while any
obstacle moves (where it is then); ``/diagnostics`` every second.  The streams are reliable,
depth 10.

A robot in a shared world (``world.peers``, :mod:`p3at_nmpc.peers`) subscribes each peer's
``/<peer>/ground_truth/odom`` (reliable): its laser sees the peers, and its diagnostics add
``robot_collisions`` and ``min_robot_distance_m``.

The laser's frame is at ``sensors.scan.mount`` in ``base_link``.  That is a shared parameter,
so every node knows it; no ``/tf_static`` transform is published, because ``tf2_msgs`` is not
among the package's dependencies (no tf2 package installs on the machines it runs on).

The command sources, the e-stop, the publishers read from the graph and the shedding of a
flood are :class:`~.command_inputs.CommandInputs`'s; a status that rises to ERROR there (a
contested or flooded source) is published at once.

Time: by default the node runs in real time on its ROS clock.  With ``clock.publish: true``
it owns time instead: it publishes ``/clock`` and advances ``real_time_factor`` times faster
than the wall clock; the other nodes then run with ``use_sim_time: true``.
"""

from __future__ import annotations

from typing import Any

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.qos import qos_profile_sensor_data
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, LaserScan, PointCloud2
from visualization_msgs.msg import Marker, MarkerArray

from .command_inputs import CommandInputs
from .conversions import (command_from_twist, heading_msg, landmarks_msg, MessageError,
                          odometry_msg, peer_state, scan_msg, stamp_to_seconds)
from .markers import marker, obstacle_markers
from .node_base import ConfiguredNode, level_byte, RosLog, run_node
from .qos import LATCHED, RELIABLE
from ..config import SharedConfig
from ..loop.command_mux import CommandConfig
from ..loop.plant_loop import PlantLoop, Sample
from ..obstacles import obstacles_from_config
from ..peers import PeersConfig
from ..perception.laser import LaserConfig, Scan
from ..plant import ClockConfig, Plant, PlantConfig

__all__ = ['PlantNode', 'main', 'MARKER_PERIOD']

#: While an obstacle moves, ``world/markers`` is published this often [s] (2 Hz).
MARKER_PERIOD = 0.5


class PlantNode(ConfiguredNode):
    """The P3-AT simulator node: a :class:`PlantLoop` behind the topics of the module text."""

    def __init__(self, **kwargs: Any) -> None:
        """
        Declare parameters, build the plant and its loop, and start the integration timer.

        ``kwargs`` go to :class:`rclpy.node.Node` (``cli_args`` in a shared process).
        """
        super().__init__('p3at_plant', {'shared': (SharedConfig, ''), 'plant': (PlantConfig, ''),
                                        'laser': (LaserConfig, ''),
                                        'clock': (ClockConfig, ''),
                                        'command': (CommandConfig, ''),
                                        'peers': (PeersConfig, '')}, **kwargs)
        shared, config = self.config('shared'), self.config('plant')
        clock_config, laser = self.config('clock'), self.config('laser')
        self.plant = Plant(shared, config)
        self.plant.peers.config = self.config('peers')
        self.odom_pub = self.create_publisher(Odometry, 'ground_truth/odom', RELIABLE)
        self.heading_pub = self.create_publisher(Imu, 'sensors/heading', RELIABLE)
        self.landmarks_pub = self.create_publisher(PointCloud2, 'sensors/landmarks', RELIABLE)
        # Best effort, as laser drivers publish (SensorDataQoS): a slow reader never blocks
        # the plant's loop on a scan.
        self.scan_pub = self.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
        self.markers_pub = self.create_publisher(MarkerArray, 'world/markers', LATCHED)
        self.clock_pub = None
        period = 1.0 / config.rate
        if clock_config.publish:
            self.clock_pub = self.create_publisher(ClockMsg, '/clock', 10)
            self.loop = PlantLoop(self.plant, 0.0, RosLog(self), self.config('command'), laser)
            self.create_timer(period / clock_config.real_time_factor, self._tick,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.loop = PlantLoop(self.plant, self._seconds(), RosLog(self),
                                  self.config('command'), laser)
            self.create_timer(period, self._tick)
        self.inputs = CommandInputs(self, self.loop.mux, shared.cmd_vel_stamped,
                                    self._on_command, self._seconds, self.publish_if_raised)
        for peer in self.plant.peers.config.peers:
            self.create_subscription(Odometry, f'/{peer.strip("/")}/ground_truth/odom',
                                     self._peer_callback(peer.strip('/')), RELIABLE)
        self._publish_markers()
        self.create_timer(MARKER_PERIOD, self._refresh_markers)
        self._publish_sample(self.loop.sample(self.loop.start))
        if self.loop.scanning:
            self._publish_scan(self.loop.scan(self.loop.start))
        scans = (f'{laser.count} rays at {laser.rate:g} Hz' if self.loop.scanning
                 else 'no scans')
        self.get_logger().info(
            f'P3-AT at {list(np.round(self.plant.state, 3))}, {config.rate:g} Hz, sensors every '
            f'{shared.dt:g} s, {len(self.plant.landmarks)} landmarks, '
            f'{len(self.plant.obstacles)} obstacles, laser {scans}, '
            f'cmd_vel_timeout {config.cmd_vel_timeout:g} s')

    def _seconds(self) -> float:
        """Return the plant's time [s]: simulated (clock mode) or the node clock's."""
        if self.clock_pub is not None:
            return self.loop.start + self.plant.t
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_command(self, index: int, msg: Twist | TwistStamped, sequence: int | None) -> None:
        stamp = (stamp_to_seconds(msg.header.stamp) or None
                 if isinstance(msg, TwistStamped) else None)
        try:
            self.loop.on_command(command_from_twist(msg), self._seconds(), source=index,
                                 sequence=sequence, stamp=stamp)
        except MessageError as err:
            self.loop.on_command(None, self._seconds(), str(err), index, sequence, stamp)

    def _peer_callback(self, name: str):
        def on_peer(msg: Odometry) -> None:
            pose, speed, stamp = peer_state(msg)  # an unreadable pose: counted as rejected
            self.loop.on_peer(name, pose, speed, stamp)
        return on_peer

    def _tick(self) -> None:
        """Integrate since the last tick and publish the samples of the sample times passed."""
        if self.clock_pub is not None:
            now = self._seconds() + 1.0 / self.config('plant').rate
            samples = self.loop.tick(now)
            self.clock_pub.publish(ClockMsg(clock=_time(now).to_msg()))
        else:
            samples = self.loop.tick(self._seconds())
        for sample in samples:
            self._publish_sample(sample)
        for scan in self.loop.drain_scans():
            self._publish_scan(scan)

    def _publish_sample(self, sample: Sample) -> None:
        """Publish ground truth and the sensor sample, all with the sample's stamp."""
        stamp = _time(sample.t).to_msg()
        v, w = sample.velocity
        self.odom_pub.publish(odometry_msg(stamp, sample.pose, np.zeros((3, 3)), v, w))
        z = sample.measurement
        if z is None:
            return
        self.heading_pub.publish(heading_msg(stamp, z.heading,
                                             self.config('shared').sigma_heading))
        self.landmarks_pub.publish(landmarks_msg(stamp, z.landmark_ids, z.ranges, z.bearings))

    def _publish_scan(self, scan: Scan) -> None:
        """Publish a scan with its own stamp."""
        self.scan_pub.publish(scan_msg(_time(scan.t).to_msg(), scan,
                                       self.config('laser').period))

    def _refresh_markers(self) -> None:
        """Publish the markers again while an obstacle moves (every MARKER_PERIOD)."""
        if self.plant.obstacles_moving:
            self._publish_markers()

    def _publish_markers(self) -> None:
        """Publish the obstacles where they are at the plant's time, and the landmarks."""
        shared = self.config('shared')
        stamp = _time(self.loop.start + self.plant.t).to_msg()
        markers = obstacle_markers(self.plant.obstacles_now, stamp)
        for i, (x, y) in enumerate(zip(shared.landmarks_x, shared.landmarks_y)):
            markers.markers.append(marker('landmarks', i, Marker.CUBE, x, y, 0.2,
                                          (0.1, 0.3, 0.9), stamp))
        self.markers_pub.publish(markers)

    def on_config_changed(self, key: str, config) -> None:
        """Apply runtime changes: obstacles and noise (shared), faults, sensors and laser."""
        if key == 'shared':
            self.plant.shared = config
            self.plant.set_obstacles(obstacles_from_config(config))
            self._publish_markers()
        elif key == 'plant':
            self.plant.config = config
        elif key == 'laser':
            self.loop.laser = config

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return the loop's status (docs/design.md, section 4 keys)."""
        status = self.loop.status()
        return level_byte(status.level), status.message, status.values


def _time(seconds: float) -> Time:
    """Return a ROS time of ``seconds`` (exact to the nanosecond)."""
    return Time(nanoseconds=int(round(seconds * 1e9)))


def main(args: list[str] | None = None) -> None:
    """Console script ``plant_node``."""
    run_node(PlantNode, args)


if __name__ == '__main__':
    main()

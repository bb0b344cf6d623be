"""
The shared body of the controller nodes: a control loop behind the topics.

The loop is :class:`~p3at_nmpc.loop.control_loop.ControlLoop`.
Subscribes ``odometry/filtered`` (``nav_msgs/Odometry``, reliable, depth 10); a timer at the
control period ``dt`` calls the loop's tick and publishes

- ``cmd_vel``: Twist, or TwistStamped when the shared ``cmd_vel_stamped`` is true (reliable,
  depth 10, lifespan :data:`~.qos.COMMAND_LIFESPAN`: :mod:`.qos`);
- ``reference/current``: the nominal reference pose and ``vr, wr`` at this step (Odometry);
- ``reference/path``: the whole nominal reference (Path, transient local), once at start;
- ``controller/predicted_path``: the controller's predicted poses (NMPC only);
- ``controller/compute_time``: ``std_msgs/Float64``, the step's compute time [s], at every
  step the controller computed (not the ticks the loop held), so that a bag has every step
  (Fig. 7), not only the one a second of the diagnostics;
- ``/diagnostics`` every second (via :class:`~.node_base.ConfiguredNode`), and at once when
  the loop's status rises to ERROR.

One commander, the controller's side: an engaged ``e_stop`` (``std_msgs/Bool``, latched or
not, until a ``false``), another node publishing on ``cmd_vel`` (read from the graph every
:data:`~.graph.GRAPH_PERIOD`; ERROR, naming it) and a ``cmd_vel`` nobody subscribes yet (DDS
discovery can take seconds: the commands would go nowhere while the reference ran away) hold
the loop (zero command, the trajectory clock stands), so that the mission starts, and resumes,
where the robot is.

Everything between the estimate and the command -- the trajectory clock, the odometry
timeout, latency compensation, the tracking-error monitor, the safety check, the diagnostic
levels and figures -- is the loop's (:mod:`p3at_nmpc.loop.control_loop`), the same object
the in-process simulation runs.  Times are the node clock's, in seconds (``use_sim_time``
works).  At shutdown the node commands zero once, and waits (at most 0.5 s) until every
reader has it.

Obstacles and the trajectory come from the shared (``/**``) parameters; obstacles may change
at run time (more than the NMPC's ``max_obstacles`` is refused), the trajectory may not.
With ``obstacles.from_scan`` (:mod:`p3at_nmpc.loop.perception_loop`) it subscribes ``scan``
(``sensor_msgs/LaserScan``, the sensor-data profile) and avoids what it finds there beside
its known ``obstacles.*``; what it avoids goes out on ``obstacles/detected``
(``visualization_msgs/MarkerArray``, velocities as arrows) at every step.
With ``trajectory.kind: path`` the controller follows the routes it receives on ``plan``
(``nav_msgs/Path``, volatile and transient-local writers alike; see
:mod:`p3at_nmpc.loop.path_follower`), or first the one of ``path.file``; ``reference/path``
is published again with each new route (the timed reference, start to goal).
"""

from __future__ import annotations

import time
from typing import Any

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool, Float64
from visualization_msgs.msg import MarkerArray

from .conversions import (MessageError, odometry_msg, path_msg, peer_state, pose_from_odometry,
                          poses_from_path, scan_from_msg, stamp_to_seconds, twist_msg)
from .graph import GRAPH_PERIOD, publishers
from .markers import obstacle_markers
from .node_base import ConfiguredNode, level_byte, RosLog
from .qos import COMMAND, COMMAND_READER, LATCHED, RELIABLE, subscribe_any_durability
from ..app import roster
from ..app.path_file import offer_path_file
from ..config import ConfigError, SharedConfig
from ..loop.control_loop import ControlLoop, ControlLoopConfig, path_follower, perception_loop
from ..loop.status import Status
from ..obstacles import obstacles_from_config
from ..peers import PeersConfig
from ..perception.config import PerceptionConfig
from ..perception.peer_predictions import PredictionConfig

__all__ = ['ControllerNode']

#: How long the shutdown waits for the readers to acknowledge the last zero command and
#: the last step's messages, in all [s].
SHUTDOWN_ACK_TIMEOUT = 0.5
#: ``obstacles/detected`` goes out when what the controller avoids changed, at most this
#: often [s] (2 Hz: for rviz and the bag, not for control).
DETECTED_PERIOD = 0.5


class ControllerNode(ConfiguredNode):
    """A tracking controller node; subclasses only name the node and the controller."""

    def __init__(self, entry: roster.Entry, predicted_path: bool = False,
                 **kwargs: Any) -> None:
        """
        Declare the parameters of the roster ``entry`` and build its controller.

        ``kwargs`` go to :class:`rclpy.node.Node` (``parameter_overrides``, in tests).
        """
        own = {f'controller.{i}': (roster.load(p), '')
               for i, p in enumerate(entry.own_sections[:-1])}
        own['controller'] = (roster.load(entry.own_sections[-1]), '')
        super().__init__(entry.node, {'shared': (SharedConfig, ''),
                                      'loop': (ControlLoopConfig, ''),
                                      'perception': (PerceptionConfig, ''),
                                      'peers': (PeersConfig, ''),
                                      'prediction': (PredictionConfig, ''), **own},
                         **kwargs)
        shared = self.config('shared')
        try:
            controller = roster.load(entry.core).from_shared(
                self.config('controller'), shared, *(self.config(k) for k in own
                                                     if k != 'controller'))
        except ValueError as err:
            raise ConfigError(str(err)) from None
        loop = self.config('loop')
        self.loop = ControlLoop(controller, loop, shared.dt, RosLog(self),
                                path_follower(loop, shared),
                                perception_loop(self.config('perception'), shared,
                                                self.config('peers'), self.config('prediction'),
                                                self.get_namespace()))
        self._detected_pub = None
        self._detected: tuple = ()
        self._detected_at = -float('inf')
        if self.loop.perception is not None:
            self.create_subscription(LaserScan, 'scan', self._on_scan, qos_profile_sensor_data)
            self._detected_pub = self.create_publisher(MarkerArray, 'obstacles/detected',
                                                       RELIABLE)
        for peer in self.config('peers').peers:
            peer = peer.strip('/')
            self.create_subscription(Path, f'/{peer}/controller/predicted_path',
                                     self._peer_plan(peer), RELIABLE)
            self.create_subscription(Odometry, f'/{peer}/odometry/filtered',
                                     self._peer_estimate(peer), RELIABLE)
        self._stamped = shared.cmd_vel_stamped
        self.create_subscription(Odometry, 'odometry/filtered', self._on_odometry, RELIABLE)
        self._cmd_type = TwistStamped if self._stamped else Twist
        self._cmd_pub = self.create_publisher(self._cmd_type, 'cmd_vel', COMMAND)
        subscribe_any_durability(self, Bool, 'e_stop', self._on_e_stop)
        self.create_timer(GRAPH_PERIOD, self._read_graph,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._ref_pub = self.create_publisher(Odometry, 'reference/current', RELIABLE)
        self._path_pub = self.create_publisher(Path, 'reference/path', LATCHED)
        self._predicted_pub = (self.create_publisher(Path, 'controller/predicted_path',
                                                     RELIABLE) if predicted_path else None)
        self._compute_pub = self.create_publisher(Float64, 'controller/compute_time', RELIABLE)
        self._compute_msg = Float64()  # reused: no allocation per step
        self._publish_reference_path()
        if self.loop.follower is not None:
            self._max_poses = loop.path_max_poses
            subscribe_any_durability(self, Path, 'plan', self._on_plan)
            if loop.path_file:
                offer_path_file(self.loop, loop.path_file)
        self.timer = self.create_timer(shared.dt, self._on_timer)
        waiting = ('plan' if self.loop.follower is not None and not loop.path_file
                   else 'odometry/filtered')
        self.get_logger().info(f'{controller.summary()}; control period {shared.dt:g} s; '
                               f'waiting for {waiting}')

    def _publish_reference_path(self) -> None:
        self._path_pub.publish(path_msg(self.get_clock().now().to_msg(),
                                        self.loop.reference_path()))

    @property
    def controller(self) -> Any:
        """Return the controller the loop runs."""
        return self.loop.controller

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            pose, _ = pose_from_odometry(msg)
        except MessageError as err:
            self.loop.reject_estimate(str(err))
            return
        self.loop.on_estimate(pose, stamp_to_seconds(msg.header.stamp), self._now())

    def _peer_plan(self, name: str):
        """Return the callback that gives the loop peer ``name``'s plan (unreadable: counted)."""
        def on_plan(msg: Path) -> None:
            try:
                poses, stamps = poses_from_path(msg)
            except MessageError:
                poses, stamps = np.zeros((0, 3)), np.zeros(0)  # refused and counted
            self.loop.on_peer_plan(name, stamps, poses)
        return on_plan

    def _peer_estimate(self, name: str):
        """Return the callback that gives the loop peer ``name``'s estimate."""
        def on_estimate(msg: Odometry) -> None:
            pose, speed, stamp = peer_state(msg)  # an unreadable pose: refused and counted
            self.loop.on_peer_estimate(name, stamp, pose, speed)
        return on_estimate

    def _on_plan(self, msg: Path) -> None:
        """Offer a planner's path to the loop (refused at once when it is too long)."""
        if len(msg.poses) > self._max_poses:
            self.loop.refuse_path(f'{len(msg.poses)} poses exceed path.max_poses = '
                                  f'{self._max_poses}')
            return
        try:
            poses, stamps = poses_from_path(msg)
        except MessageError as err:
            self.loop.refuse_path(f'a pose cannot be read: {err}')
            return
        self.loop.on_path(poses, msg.header.frame_id, stamps, stamp_to_seconds(msg.header.stamp))

    def _publish_detected(self, now: float, stamp: Any) -> None:
        """Publish what the loop avoids when it changed, at most every DETECTED_PERIOD."""
        obstacles = self.loop.obstacles
        if now - self._detected_at < DETECTED_PERIOD or obstacles == self._detected:
            return
        self._detected, self._detected_at = obstacles, now
        self._detected_pub.publish(obstacle_markers(obstacles, stamp, 'obstacles/detected',
                                                    (0.9, 0.6, 0.1)))

    def _on_scan(self, msg: LaserScan) -> None:
        """Give the loop's perception a scan (a bad one is refused there, and counted)."""
        self.loop.on_scan(scan_from_msg(msg))

    def _on_e_stop(self, msg: Bool) -> None:
        self.loop.hold('e_stop', 'e_stop engaged' if msg.data else None)

    def _read_graph(self) -> None:
        """Hold the loop while another node publishes on this controller's ``cmd_vel``."""
        topic = self._cmd_pub.topic_name
        found = publishers(self, topic, self._cmd_type, COMMAND_READER).reaching
        reason = None
        if len(found) > 1:
            reason = (f'{topic} has {len(found)} publishers ({", ".join(found)}): the robot '
                      'takes none of them')
        self.loop.hold('contested', reason, error=True)

    def _on_timer(self) -> None:
        unheard = None
        if self._cmd_pub.get_subscription_count() == 0:
            unheard = f'nobody subscribes {self._cmd_pub.topic_name} (yet)'
        self.loop.hold('unheard', unheard)
        now = self.get_clock().now()
        tick = self.loop.tick(now.nanoseconds * 1e-9)
        stamp = now.to_msg()
        self._cmd_pub.publish(twist_msg(tick.u[0], tick.u[1], self._stamped, stamp))
        if tick.info is not None:
            self._compute_msg.data = float(tick.info.solve_time)
            self._compute_pub.publish(self._compute_msg)
        if tick.alarm:
            self._publish_status(periodic=False)  # an error goes out at once
        ref = tick.reference
        if ref is not None:
            self._ref_pub.publish(odometry_msg(stamp, ref[:3], v=ref[3], w=ref[4]))
        if self._predicted_pub is not None and len(tick.predicted):
            self._predicted_pub.publish(path_msg(stamp, tick.predicted,
                                                 step=tick.info.predicted_dt))
        if tick.route_changed:
            self._publish_reference_path()
        if self._detected_pub is not None:
            self._publish_detected(now.nanoseconds * 1e-9, stamp)

    def check_config(self, key: str, config: Any) -> str | None:
        """Refuse more obstacles than the controller can take."""
        if key == 'shared':
            limit = getattr(self.controller, 'max_obstacles', None)
            count = len(config.obstacles_x)
            if limit is not None and count > limit:
                return (f'{count} obstacles exceed max_obstacles = {limit} (fixed at start; '
                        'restart with a larger max_obstacles)')
        return None

    def on_config_changed(self, key: str, config: Any) -> None:
        """Apply obstacle changes (shared), the loop's and the controller's parameters."""
        if key == 'shared':
            self.loop.set_obstacles(obstacles_from_config(config))
            self.get_logger().info(f'obstacles now {len(self.loop.obstacles)}')
        elif key == 'loop':
            self.loop.configure(config)
        elif key == 'perception':
            self.loop.configure_perception(config)
        elif key in ('peers', 'prediction'):
            self.loop.configure_peers(config)
        else:
            self.controller.update_config(config)

    def on_shutdown(self) -> None:
        """
        Command zero velocity once before the node goes, and see that the last step arrives.

        Destroyed right after publishing, a writer could drop a sample before a reliable
        reader has it (the plant then drove on until its watchdog stopped it; a recorder lost
        the last step's reference or compute time); so wait, at most SHUTDOWN_ACK_TIMEOUT in
        all, until every reader of the zero command and of the step's reference, compute
        time and plan has acknowledged them.
        """
        now = self.get_clock().now()
        u = self.loop.stop(now.nanoseconds * 1e-9)
        self._cmd_pub.publish(twist_msg(u[0], u[1], self._stamped, now.to_msg()))
        deadline = time.monotonic() + SHUTDOWN_ACK_TIMEOUT
        late = []
        for publisher in (self._cmd_pub, self._ref_pub, self._compute_pub, self._predicted_pub):
            left = max(0.0, deadline - time.monotonic())
            if publisher is not None and not publisher.wait_for_all_acked(
                    Duration(seconds=left)):
                late.append(publisher.topic_name)
        if late:
            self.get_logger().warning(f'the last messages on {", ".join(late)} were not '
                                      f'acknowledged within {SHUTDOWN_ACK_TIMEOUT:g} s')

    def publish_diagnostics(self) -> None:
        """Publish the status (every second); the loop starts its figures afresh."""
        self._publish_status(periodic=True)

    def _publish_status(self, periodic: bool) -> None:
        status = self.loop.status()
        self.publish_status(status)
        self.loop.published(status, periodic)

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return the loop's status (computing it resets nothing)."""
        status: Status = self.loop.status()
        return level_byte(status.level), status.message, status.values

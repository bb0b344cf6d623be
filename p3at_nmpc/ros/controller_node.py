"""
The shared body of ``nmpc_node`` and ``dfl_node``: a controller behind the topics.

A timer at the control period ``dt`` reads the latest ``odometry/filtered``
(``nav_msgs/Odometry``), calls the controller and publishes

- ``cmd_vel``: Twist, or TwistStamped when the shared ``cmd_vel_stamped`` is true (reliable,
  depth 10);
- ``reference/current``: the nominal reference pose and ``vr, wr`` at this step (Odometry);
- ``reference/path``: the whole nominal reference (Path, transient local), once at start;
- ``controller/predicted_path``: the controller's predicted poses (NMPC only);
- ``/diagnostics`` every second (via :class:`~.node_base.ConfiguredNode`), with the keys
  ``solve_time_ms, solve_time_ms_max, status, iterations, max_slack, deadline_misses,
  fallback_steps`` (DESIGN section 4).

The trajectory clock starts at the first valid odometry: ``t = 0`` is the node-clock time
at which that message arrived, so the reference starts where the robot is told to begin,
however late the rest of the system comes up.  No odometry yet, or none received for
``odom_timeout`` seconds (measured on the node clock, so ``use_sim_time`` works), commands
zero velocity and logs a warning at most every two seconds.  A malformed or non-finite
odometry message is ignored (and counted).  At shutdown the node commands zero once.

Obstacles and the trajectory come from the shared (``/**``) parameters; obstacles may change
at run time (more than the NMPC's ``max_obstacles`` is refused), the trajectory may not.
"""

from __future__ import annotations

from typing import Any, Callable

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from .conversions import MessageError, odometry_msg, path_msg, pose_from_odometry, twist_msg
from .node_base import ConfiguredNode, ERROR, OK, WARN
from ..config import ConfigError, SharedConfig
from ..obstacles import obstacles_from_config

__all__ = ['ControllerNode']

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: Samples of the published reference path (one period, or the whole open curve).
PATH_SAMPLES = 400


class ControllerNode(ConfiguredNode):
    """A tracking controller node; subclasses only name the node and the controller."""

    def __init__(self, node_name: str, config_class: type,
                 factory: Callable[[Any, SharedConfig], Any],
                 predicted_path: bool = False, **kwargs: Any) -> None:
        """
        Declare parameters, build the controller with ``factory(config, shared)``.

        ``kwargs`` go to :class:`rclpy.node.Node` (``parameter_overrides``, in tests).
        """
        super().__init__(node_name, {'shared': (SharedConfig, ''),
                                     'controller': (config_class, '')}, **kwargs)
        shared = self.config('shared')
        try:
            self.controller = factory(self.config('controller'), shared)
        except ValueError as err:
            raise ConfigError(str(err)) from None
        self._stamped = shared.cmd_vel_stamped
        self._pose: np.ndarray | None = None
        self._received: Time | None = None
        self._t0: Time | None = None
        self._odom_rejected = 0
        self._info = None
        self._solve_max = 0.0
        self._deadline_misses = 0
        self._waiting = 'no odometry yet'
        self.create_subscription(Odometry, 'odometry/filtered', self._on_odometry, RELIABLE)
        self._cmd_pub = self.create_publisher(TwistStamped if self._stamped else Twist,
                                              'cmd_vel', RELIABLE)
        self._ref_pub = self.create_publisher(Odometry, 'reference/current', RELIABLE)
        self._path_pub = self.create_publisher(Path, 'reference/path', LATCHED)
        self._predicted_pub = (self.create_publisher(Path, 'controller/predicted_path',
                                                     RELIABLE) if predicted_path else None)
        self._publish_reference_path()
        self.timer = self.create_timer(shared.dt, self._on_timer)
        self.get_logger().info(f'{self.controller.summary()}; control period {shared.dt:g} s; '
                               'waiting for odometry/filtered')

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            pose, _ = pose_from_odometry(msg)
        except MessageError as err:
            self._odom_rejected += 1
            self.get_logger().warning(f'ignored odometry/filtered ({self._odom_rejected} so '
                                      f'far): {err}', throttle_duration_sec=2.0)
            return
        self._pose = pose
        self._received = self.get_clock().now()
        if self._t0 is None:
            self._t0 = self._received
            self.get_logger().info('first valid odometry: the trajectory clock starts now')

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        timeout = self.config('controller').odom_timeout
        if self._received is None:
            self._stop('no odometry yet on odometry/filtered', now)
            return
        age = (now - self._received).nanoseconds * 1e-9
        if age > timeout:
            self._stop(f'odometry/filtered is {age:.2f} s old (odom_timeout {timeout:g} s)',
                       now)
            return
        self._waiting = ''
        t = (now - self._t0).nanoseconds * 1e-9
        u, info = self.controller.compute(self._pose, t)
        self._info = info
        self._solve_max = max(self._solve_max, info.solve_time)
        if info.solve_time > self.config('shared').dt:
            self._deadline_misses += 1
        stamp = now.to_msg()
        if not np.all(np.isfinite(u)):  # the controllers never return one; never pass it on
            u = np.zeros(2)
        self._cmd_pub.publish(twist_msg(u[0], u[1], self._stamped, stamp))
        ref = info.reference
        if np.all(np.isfinite(ref)):
            self._ref_pub.publish(odometry_msg(stamp, ref[:3], v=ref[3], w=ref[4]))
        if (self._predicted_pub is not None and len(info.predicted) and
                np.all(np.isfinite(info.predicted))):
            self._predicted_pub.publish(path_msg(stamp, info.predicted))

    def _stop(self, reason: str, now: Time) -> None:
        """Command zero velocity and say why (warning throttled to one per two seconds)."""
        self._waiting = reason
        self._cmd_pub.publish(twist_msg(0.0, 0.0, self._stamped, now.to_msg()))
        self.get_logger().warning(f'{reason}: commanding zero velocity',
                                  throttle_duration_sec=2.0)

    def _publish_reference_path(self) -> None:
        trajectory = self.controller.trajectory
        self._path_pub.publish(path_msg(self.get_clock().now().to_msg(),
                                        trajectory.path(PATH_SAMPLES)))

    def check_config(self, key: str, config: Any) -> str | None:
        """Refuse more obstacles than the controller can take."""
        if key == 'shared':
            limit = getattr(self.controller.config, 'max_obstacles', None)
            count = len(config.obstacles_x)
            if limit is not None and count > limit:
                return (f'{count} obstacles exceed max_obstacles = {limit} (fixed at start; '
                        'restart with a larger max_obstacles)')
        return None

    def on_config_changed(self, key: str, config: Any) -> None:
        """Apply obstacle changes (shared) and runtime controller parameters."""
        if key == 'shared':
            self.controller.set_obstacles(obstacles_from_config(config))
            self.get_logger().info(f'obstacles now {len(self.controller.obstacles)}')
        else:
            self.controller.update_config(config)

    def on_shutdown(self) -> None:
        """Command zero velocity once before the node goes."""
        self._cmd_pub.publish(twist_msg(0.0, 0.0, self._stamped,
                                        self.get_clock().now().to_msg()))

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Solver figures of the last step (DESIGN section 4 keys) and the loop's state."""
        info = self._info
        limit = getattr(self.controller.config, 'max_fallback_steps', None)
        values = {
            'solve_time_ms': round(info.solve_time * 1e3, 4) if info else 0.0,
            'solve_time_ms_max': round(self._solve_max * 1e3, 4),
            'status': info.status if info else 'waiting',
            'iterations': info.iterations if info else 0,
            'max_slack': float(info.max_slack) if info else 0.0,
            'deadline_misses': self._deadline_misses,
            'fallback_steps': info.fallback_steps if info else 0,
            'odometry_rejected': self._odom_rejected,
            'active_detour': bool(info.active_detour) if info else False,
        }
        if self._waiting:
            return WARN, f'{self._waiting}: commanding zero velocity', values
        if info.status != 'ok':
            if limit is not None and info.fallback_steps > limit:
                return ERROR, (f'solver {info.status}: stopped after {info.fallback_steps} '
                               f'failed samples (max_fallback_steps {limit})'), values
            return WARN, (f'solver {info.status}: following the shifted previous plan '
                          f'({info.fallback_steps} of {limit})'), values
        return OK, 'tracking', values

"""
The shared body of ``nmpc_node`` and ``dfl_node``: a controller behind the topics.

A timer at the control period ``dt`` reads the latest ``odometry/filtered``
(``nav_msgs/Odometry``), calls the controller and publishes

- ``cmd_vel``: Twist, or TwistStamped when the shared ``cmd_vel_stamped`` is true (reliable,
  depth 10);
- ``reference/current``: the nominal reference pose and ``vr, wr`` at this step (Odometry);
- ``reference/path``: the whole nominal reference (Path, transient local), once at start;
- ``controller/predicted_path``: the controller's predicted poses (NMPC only);
- ``/diagnostics`` every second (via :class:`~.node_base.ConfiguredNode`), see below.

Trajectory clock.  It starts at the first valid odometry: ``t = 0`` is the node-clock time
at which that message arrived, so the reference starts where the robot is told to begin,
however late the rest of the system comes up.  It runs only while the loop drives: while the
node holds the robot still for a fault (no fresh odometry, avoidance infeasible, the solver
given up, the tracking-error stop) it stands still, and the reference resumes where the
robot stopped (:mod:`p3at_nmpc.loop.supervision`).  After a sensor dropout or an
estimator restart the robot therefore continues the mission at the reference speed, instead
of sprinting at ``limits.v_max`` after a reference that ran on; the mission ends later by the
time held.

Latency.  The estimate is the pose at its stamp, the sensor sample, which is up to one control
period and the transport older than the tick; with ``latency_compensation`` (default) it is
predicted to the tick under the commands this node sent since
(:mod:`p3at_nmpc.loop.commands`), otherwise the robot runs a few centimetres ahead of the
reference.  The clearance in the diagnostics is that of the predicted pose too.

No odometry yet, or none received for ``odom_timeout`` seconds (measured on the node clock,
so ``use_sim_time`` works), commands zero velocity and logs a warning at most every two
seconds.  A malformed or non-finite odometry message is ignored (and counted).  At shutdown
the node commands zero once, and waits (at most 0.5 s) until every reader has it.

Diagnostics (DESIGN section 4 keys first): ``solve_time_ms`` (last step),
``solve_time_ms_max`` (since start), ``status`` (last step's status word), ``iterations``,
``max_slack`` (the worst obstacle slack since the last publication, so that no step's slack
goes unseen between two), ``deadline_misses``, ``fallback_steps``; then
``odometry_rejected``, ``active_detour``, ``infeasible_steps`` (since start),
``tracking_error_m`` (last step: estimate against the nominal reference) and, with
obstacles, ``estimate_clearance_m`` (the least clearance of the estimate since the last
publication; negative: inside an obstacle).  The level is the worst that applies:

- ERROR: since the last publication, the estimate was inside an obstacle (clearance < 0); or
  it was inside an inflated obstacle whose slack of (19) exceeded what the back-off absorbs
  (``1 - 1/(1 + eps)^2``: the plan goes into the real obstacle from there); or avoidance was
  infeasible and the robot stopped (status ``infeasible``, see
  :mod:`p3at_nmpc.control.avoidance`).  Now: the solver failed for more than
  ``max_fallback_steps``; the tracking-error stop;
- WARN: no fresh odometry; an invalid pose; the solver failed and the shifted previous plan
  is followed; the tracking error above ``tracking_error_warn`` for ``tracking_error_time``;
  a slack beyond the back-off with the estimate outside that obstacle, the plan relaxed only
  beyond ``avoidance_lookahead`` (not a stop: for a few samples after an obstacle appears on
  the path the RTI's plan still runs through it, until its iterations push the plan round);
- OK: ``tracking``.

The status goes out every second, and at once, as an extra publication, when the level rises
to ERROR, so that an alarm reaches a monitor within one control period; the figures kept since
the last publication are reset by the periodic publication only.

Obstacles and the trajectory come from the shared (``/**``) parameters; obstacles may change
at run time (more than the NMPC's ``max_obstacles`` is refused), the trajectory may not.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from .conversions import MessageError, odometry_msg, path_msg, pose_from_odometry, twist_msg
from .node_base import ConfiguredNode, ERROR, OK, WARN
from ..config import ConfigError, SharedConfig
from ..control.avoidance import SLACK_TOLERANCE
from ..loop.commands import CommandHistory
from ..loop.supervision import SupervisedController
from ..obstacles import clearance, obstacles_from_config

__all__ = ['ControllerNode']

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: Samples of the published reference path (one period, or the whole open curve).
PATH_SAMPLES = 400

#: How long the shutdown waits for the readers to acknowledge the last zero command [s].
SHUTDOWN_ACK_TIMEOUT = 0.5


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
        self.loop = SupervisedController(self.controller, self.config('controller'))
        self._stamped = shared.cmd_vel_stamped
        self._pose: np.ndarray | None = None  # the latest estimate, at its stamp
        self._pose_stamp = 0.0  # [s] node clock; 0: unset
        self._at_tick: np.ndarray | None = None  # the pose the last step used
        self._history = CommandHistory(self.config('controller').odom_timeout)
        self._received: Time | None = None
        self._t0: Time | None = None
        self._odom_rejected = 0
        self._info = None
        self._solve_max = 0.0
        self._deadline_misses = 0
        self._infeasible_steps = 0
        self._published_level = OK
        self._waiting = 'no odometry yet'
        self._reset_worst()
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
        self._pose_stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9  # <= 0: none
        self._received = self.get_clock().now()
        if self._t0 is None:
            self._t0 = self._received
            self.loop.clock.start(0.0)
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
        now_s = now.nanoseconds * 1e-9
        self._at_tick = self._pose
        if self.config('controller').latency_compensation and self._pose_stamp > 0.0:
            self._at_tick = self._history.predict(self._pose, self._pose_stamp, now_s)
        u, info = self.loop.compute(self._at_tick, self._elapsed(now))
        self._info = info
        self._note(info)
        if self._published_level != ERROR and self.diagnostic_values()[0] == ERROR:
            self._publish_status()  # an error goes out at once, not up to a second later
        self._solve_max = max(self._solve_max, info.solve_time)
        if info.solve_time > self.config('shared').dt:
            self._deadline_misses += 1
        stamp = now.to_msg()
        if not np.all(np.isfinite(u)):  # the controllers never return one; never pass it on
            u = np.zeros(2)
        self._cmd_pub.publish(twist_msg(u[0], u[1], self._stamped, stamp))
        self._history.record(now_s, u)
        ref = info.reference
        if np.all(np.isfinite(ref)):
            self._ref_pub.publish(odometry_msg(stamp, ref[:3], v=ref[3], w=ref[4]))
        if (self._predicted_pub is not None and len(info.predicted) and
                np.all(np.isfinite(info.predicted))):
            self._predicted_pub.publish(path_msg(stamp, info.predicted))

    def _elapsed(self, now: Time) -> float:
        """Return the node-clock time since the first valid odometry [s]."""
        return (now - self._t0).nanoseconds * 1e-9

    def _note(self, info: Any) -> None:
        """Keep the worst figures of the steps since the last publication (see module text)."""
        self._worst_slack = max(self._worst_slack, float(info.max_slack))
        excess = getattr(self.controller, 'slack_beyond_backoff', None)
        if info.max_slack > SLACK_TOLERANCE and excess is not None:
            slack, backoff, index = excess()
            if slack - backoff > SLACK_TOLERANCE:
                o = self.controller.obstacles[index]
                here = math.hypot(self._at_tick[0] - o.x,
                                  self._at_tick[1] - o.y) < o.inflated_radius
                key = 'here' if here else 'ahead'
                worst = self._relaxed.get(key)
                if worst is None or slack - backoff > worst[0] - worst[1]:
                    self._relaxed[key] = (slack, backoff, index)
        if info.status == 'infeasible':
            self._infeasible_steps += 1
            blocked = getattr(self.controller, 'blocked', None)
            self._blocked = blocked.describe() if blocked is not None else 'no way round'
        obstacles = self.controller.obstacles
        if obstacles and info.status != 'invalid_input':
            gap = float(clearance(self._at_tick[:2], obstacles))
            if gap < self._least_clearance:
                self._least_clearance = gap

    def _reset_worst(self) -> None:
        """Start the figures kept between two publications afresh."""
        self._worst_slack = 0.0
        #: Slack beyond the back-off (slack, back-off, obstacle), with the estimate inside
        #: that obstacle's back-off ('here') or outside it (only the plan: 'ahead').
        self._relaxed: dict[str, tuple[float, float, int]] = {}
        self._least_clearance = np.inf
        self._blocked = ''

    def _stop(self, reason: str, now: Time) -> None:
        """Command zero velocity and say why (warning throttled to one per two seconds)."""
        self._waiting = reason
        if self._t0 is not None:
            self.loop.hold(self._elapsed(now))
        self._cmd_pub.publish(twist_msg(0.0, 0.0, self._stamped, now.to_msg()))
        self._history.record(now.nanoseconds * 1e-9, np.zeros(2))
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
            self.loop.update_config(config)
            self._history.horizon = config.odom_timeout

    def on_shutdown(self) -> None:
        """
        Command zero velocity once before the node goes, and see that it is delivered.

        Destroyed right after publishing, the writer could drop the sample before a reliable
        reader has it (the plant then drove on until its watchdog stopped it); so wait, at
        most SHUTDOWN_ACK_TIMEOUT, until every reader has acknowledged it.
        """
        self._cmd_pub.publish(twist_msg(0.0, 0.0, self._stamped,
                                        self.get_clock().now().to_msg()))
        if not self._cmd_pub.wait_for_all_acked(Duration(seconds=SHUTDOWN_ACK_TIMEOUT)):
            self.get_logger().warning('the last zero cmd_vel was not acknowledged within '
                                      f'{SHUTDOWN_ACK_TIMEOUT:g} s')

    def publish_diagnostics(self) -> None:
        """Publish the status (every second), then start the worst-since figures afresh."""
        self._publish_status()
        self._reset_worst()

    def _publish_status(self) -> None:
        """Publish the status now, keeping the figures (an early ERROR between two)."""
        super().publish_diagnostics()
        self._published_level = self.diagnostic_values()[0]

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return the figures and the level of the module text (calling it resets nothing)."""
        info = self._info
        limit = getattr(self.controller.config, 'max_fallback_steps', None)
        tracking = self.loop.tracking
        values = {
            'solve_time_ms': round(info.solve_time * 1e3, 4) if info else 0.0,
            'solve_time_ms_max': round(self._solve_max * 1e3, 4),
            'status': info.status if info else 'waiting',
            'iterations': info.iterations if info else 0,
            'max_slack': round(self._worst_slack, 6),
            'deadline_misses': self._deadline_misses,
            'fallback_steps': info.fallback_steps if info else 0,
            'odometry_rejected': self._odom_rejected,
            'active_detour': bool(info.active_detour) if info else False,
            'infeasible_steps': self._infeasible_steps,
            'tracking_error_m': round(tracking.error, 4),
        }
        if np.isfinite(self._least_clearance):
            values['estimate_clearance_m'] = round(self._least_clearance, 4)
        errors, warnings = [], []
        if self._least_clearance < 0.0:
            errors.append(f'estimate inside an obstacle (clearance {self._least_clearance:.3f} m)')
        if self._blocked:
            errors.append(f'avoidance infeasible: stopped ({self._blocked})')
        elif 'here' in self._relaxed:
            slack, backoff, index = self._relaxed['here']
            errors.append(f'inside inflated obstacle {index}, its avoidance relaxed beyond the '
                          f'back-off: slack {slack:.3f} > {backoff:.3f}')
        elif 'ahead' in self._relaxed:
            slack, backoff, index = self._relaxed['ahead']
            warnings.append(f'the plan runs into obstacle {index} (slack {slack:.3f} beyond the '
                            f'{backoff:.3f} the back-off absorbs), beyond avoidance_lookahead: '
                            're-planning')
        if tracking.stopped:
            errors.append(tracking.describe())
        elif tracking.warning:
            warnings.append(tracking.describe())
        if self._waiting:
            warnings.insert(0, f'{self._waiting}: commanding zero velocity')
        elif info.status == 'invalid_input':
            warnings.append('invalid pose or time refused: commanding zero velocity')
        elif info.status not in ('ok', 'infeasible'):
            if limit is None:
                warnings.append(f'controller {info.status}: commanding zero velocity')
            elif info.fallback_steps > limit:
                errors.append(f'solver {info.status}: stopped after {info.fallback_steps} '
                              f'failed samples (max_fallback_steps {limit})')
            else:
                warnings.append(f'solver {info.status}: following the shifted previous plan '
                                f'({info.fallback_steps} of {limit})')
        if errors:
            return ERROR, '; '.join(errors + warnings), values
        if warnings:
            return WARN, '; '.join(warnings), values
        return OK, 'tracking', values

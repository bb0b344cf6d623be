"""
The controller's loop: everything between a received estimate and a sent command.

``nmpc_node`` and ``dfl_node`` (:mod:`p3at_nmpc.ros.controller_node`) and the in-process
:class:`~p3at_nmpc.loop.simulation.Simulation` run the same :class:`ControlLoop` around the
same controller object; a node only converts messages and calls it:

- :meth:`ControlLoop.on_estimate` takes ``odometry/filtered`` (a pose at its stamp, the
  sensor sample it fused); :meth:`ControlLoop.reject_estimate` counts one that could not be
  read;
- :meth:`ControlLoop.tick`, every control period ``dt``, returns the :class:`Tick` to
  publish: the command (``cmd_vel``), the nominal reference (``reference/current``), the
  predicted path, and whether the status just rose to ERROR (publish it at once);
- :meth:`ControlLoop.status` is the diagnostic status (:meth:`ControlLoop.published` after
  each publication).

At a tick:

0. **Held?** While a hold is set (:meth:`ControlLoop.hold`: the e-stop is engaged, another
   node publishes on ``cmd_vel``) the command is zero and the trajectory clock stands still,
   so that the mission resumes where the robot stopped once the hold is lifted.
1. **Fresh odometry?** None yet, or none received for ``odom_timeout`` seconds: the command
   is zero and the trajectory clock stands still (:mod:`.supervision`).  So does a tick
   that comes after the loop missed its ticks for that long (a frozen process: the robot's
   watchdog has stopped it meanwhile), so that the reference does not run away from it.
2. **Latency compensation** (``latency_compensation``): the estimate is carried from its
   stamp to the tick under the commands sent since (:class:`.commands.CommandHistory`).
3. **The controller** computes ``(u, info)`` at the trajectory time; the tracking-error
   monitor may stop the robot (:mod:`.supervision`).
4. **The safety check** of (19) (:class:`~p3at_nmpc.control.safety.SafetyCheck`): a command
   whose arc over ``safety.lookahead`` would take the robot into an inflated obstacle is
   slowed (the controller is told what was sent).
5. The command is recorded for step 2 and for the figures.

Diagnostics (docs/design.md, section 4 keys first): ``solve_time_ms`` (last step),
``solve_time_ms_max`` (since start), ``solve_time_ms_mean`` (since start: what a step costs,
which the once-a-second ``solve_time_ms`` samples too sparsely to tell), ``status`` (last
step's status word), ``iterations``, ``max_slack`` (the worst obstacle slack since the last
publication, so that no step's slack goes unseen between two), ``deadline_misses`` (steps
whose compute took longer than ``dt``), ``fallback_steps``; then ``odometry_rejected``,
``active_detour``, ``infeasible_steps``, ``safety_interventions`` and ``tracking_stops``
(since start), ``tracking_error_m`` (last step: estimate against the nominal reference) and,
with obstacles, ``estimate_clearance_m`` (the least clearance of the estimate since the last
publication; negative: inside an obstacle); for a controller that switches laws (the
hybrid), ``mode`` and its switch counts and times (:mod:`.modes`). The level is the worst
that applies:

- ERROR: a hold that is an error (another publisher on ``cmd_vel``); since the last
  publication, the estimate was inside an obstacle (clearance < 0); or it was inside an
  inflated obstacle whose slack of (19) exceeded what the back-off absorbs
  (``1 - 1/(1 + eps)^2``: the plan goes into the real obstacle from there); or avoidance was
  infeasible and the robot stopped (status ``infeasible``, see
  :mod:`p3at_nmpc.control.avoidance`).  Now: the solver failed for more than
  ``max_fallback_steps``; the tracking-error stop;
- WARN: a hold (the e-stop); no fresh odometry; an invalid pose; the solver failed and the
  shifted previous plan is followed; the tracking error above ``tracking_error_warn`` for
  ``tracking_error_time``; the safety check changed a command since the last publication; a
  slack beyond the back-off with the estimate outside that obstacle, the plan relaxed only
  beyond ``avoidance_lookahead`` (not a stop: for a few samples after an obstacle appears on
  the path the RTI's plan still runs through it, until its iterations push the plan round);
- OK: ``tracking``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
import time
from typing import Any

import numpy as np

from .commands import CommandHistory
from .modes import ModeLog
from .path_follower import FOLLOWING, PathFollower, PathLimits
from .perception_loop import PerceptionLoop
from .status import Log, NullLog, Status, worst
from .supervision import TrackingMonitor, TrajectoryClock
from ..config import ConfigError, param
from ..control.avoidance import SLACK_TOLERANCE
from ..control.safety import Intervention, SafetyCheck
from ..interfaces import ControlInfo
from ..obstacles import clearance, obstacles_from_config, penetration
from ..paths.timed_path import ProfileLimits
from ..peers import PeersConfig
from ..perception.config import PerceptionConfig
from ..perception.laser import Scan
from ..perception.peer_predictions import PeerPredictions, PredictionConfig
from ..trajectory import Standstill

__all__ = ['ControlLoopConfig', 'ControlLoop', 'Tick', 'path_follower', 'perception_loop']


#: Estimates kept for placing scans (:meth:`ControlLoop._pose_at`): 3.2 s of them at 10 Hz.
ESTIMATES_KEPT = 32


@dataclass(frozen=True)
class ControlLoopConfig:
    """The loop round a controller (both controller nodes read these)."""

    odom_timeout: float = param(
        0.5, 'odometry/filtered older than this (node clock) or none yet: command zero '
        'velocity [s]', lo=0.0, lo_open=True, hi=60.0)
    tracking_error_warn: float = param(
        0.5, 'warn when the estimate stays farther than this from the nominal reference for '
        'tracking_error_time [m]; 0: off', lo=0.0, hi=1000.0)
    tracking_error_stop: float = param(
        1.0, 'stop (zero velocity, ERROR) when the estimate stays farther than this from the '
        'nominal reference for tracking_error_time, until it is back below '
        'tracking_error_warn [m]; 0: off', lo=0.0, hi=1000.0)
    tracking_error_time: float = param(
        3.0, 'how long the tracking error must stay above a bound to warn or stop [s]',
        lo=0.0, hi=3600.0)
    latency_compensation: bool = param(
        True, 'predict the estimate from its stamp (the sensor sample) to the control tick '
        'with (1) under the commands sent since; false: take it as the pose at the tick')
    safety_lookahead: float = param(
        0.3, 'safety check of every command: one whose arc would take the robot into an '
        'inflated obstacle r_o (1 + eps), or deeper into one, within this time is slowed '
        '(angular rate kept) [s]; 0: off', name='safety.lookahead', lo=0.0, hi=10.0)
    goal_tolerance: float = param(
        0.1, 'trajectory.kind path: the goal is reached (stop, status goal_reached) within '
        'this distance of the last pose [m]', lo=0.0, lo_open=True, hi=100.0)
    goal_yaw_tolerance: float = param(
        0.0, "path: also within this of the last pose's heading (the route then arrives "
        'with it) [rad]; 0: the heading does not matter', lo=0.0, hi=math.pi)
    path_use_stamps: bool = param(
        False, "path: keep the schedule of the poses' stamps instead of timing the route",
        name='path.use_stamps')
    path_w_fraction: float = param(
        0.8, "path: the route's speed makes its turn rate at most this fraction of "
        'limits.w_max', name='path.w_fraction', lo=0.0, lo_open=True, hi=1.0)
    path_max_poses: int = param(10_000, 'path: more poses than this are refused',
                                name='path.max_poses', lo=2, hi=1_000_000)
    path_max_length: float = param(1000.0, 'path: a longer route is refused [m]',
                                   name='path.max_length', lo=0.0, lo_open=True, hi=1e5)
    path_file: str = param(
        '', 'path: a first route from this file (YAML or CSV, see p3at path send) instead '
        'of waiting for plan; empty: wait', name='path.file', runtime=False)

    def __post_init__(self) -> None:
        """Check that the stop bound is not below the warning bound."""
        if self.tracking_error_warn and self.tracking_error_stop and \
                self.tracking_error_stop < self.tracking_error_warn:
            raise ConfigError(
                f"parameter 'tracking_error_stop' = {self.tracking_error_stop:g} is below "
                f"'tracking_error_warn' = {self.tracking_error_warn:g}: allowed 0 (off) or "
                'at least tracking_error_warn')


def path_follower(config: ControlLoopConfig, shared: Any) -> PathFollower | None:
    """Return the path follower of a ``trajectory.kind: path`` loop (None: another kind)."""
    if shared.trajectory_kind != 'path':
        return None
    profile = ProfileLimits(min(shared.trajectory_speed, shared.v_max), shared.a_max,
                            config.path_w_fraction * shared.w_max)
    return PathFollower(PathLimits(profile, config.goal_tolerance, config.goal_yaw_tolerance,
                                   config.path_use_stamps, config.path_max_poses,
                                   config.path_max_length))


def perception_loop(config: PerceptionConfig, shared: Any, peers: PeersConfig = PeersConfig(),
                    prediction: PredictionConfig = PredictionConfig(),
                    own: str = '') -> PerceptionLoop | None:
    """
    Return the perception of a controller (None: no ``obstacles.from_scan``, no ``world.peers``).

    Its known obstacles are the standing ones of ``obstacles.*``: one that moves is the
    world's (the plant's), and a controller cannot know where it is now; it finds it in the
    scan.  With ``peers`` it avoids the other robots too, ranked against ``own`` (this
    robot's namespace; :mod:`p3at_nmpc.perception.peer_predictions`).
    """
    predictions = (PeerPredictions(own, peers, prediction, shared.robot_radius,
                                   shared.obstacle_epsilon) if peers.peers else None)
    if not config.from_scan and predictions is None:
        return None
    known = [o for o in obstacles_from_config(shared) if not (o.moving and config.from_scan)]
    return PerceptionLoop(config, known, shared.laser_mount, shared.obstacle_epsilon,
                          predictions)


@dataclass
class Tick:
    """What one control step publishes."""

    u: np.ndarray  # the command [v, w] to send
    info: ControlInfo | None  # the controller's report; None: the loop held the robot
    alarm: bool = False  # the status rose to ERROR at this step: publish it now
    route_changed: bool = False  # a new route started: publish the reference path again

    @property
    def reference(self) -> np.ndarray | None:
        """Return the nominal reference [xr, yr, thr, vr, wr] of the step (None: none)."""
        if self.info is None or not np.all(np.isfinite(self.info.reference)):
            return None
        return self.info.reference

    @property
    def predicted(self) -> np.ndarray:
        """Return the controller's predicted poses (N + 1, 3) (empty: none, or not finite)."""
        if self.info is None or not np.all(np.isfinite(self.info.predicted)):
            return np.zeros((0, 3))
        return self.info.predicted


class ControlLoop:
    """A controller behind the loop of the module text; times are seconds on one clock."""

    def __init__(self, controller: Any, config: ControlLoopConfig, dt: float,
                 log: Log | None = None, follower: PathFollower | None = None,
                 perception: PerceptionLoop | None = None) -> None:
        """
        Run ``controller`` every ``dt`` [s] with the loop's ``config``.

        With a ``follower`` (:func:`path_follower`) the loop tracks the routes it is given
        (:meth:`on_path`), not the controller's own trajectory; with ``perception`` it
        avoids the obstacles found in the scans it is given (:meth:`on_scan`) beside the
        known ones, set afresh at every tick.
        """
        self.controller = controller
        self.follower = follower
        self.perception = perception
        self.config = config
        self.dt = float(dt)
        self.log = log or NullLog()
        self.clock = TrajectoryClock()
        self.tracking = TrackingMonitor(config)
        self.safety = SafetyCheck(config.safety_lookahead, controller.obstacles)
        self.history = CommandHistory(horizon=config.odom_timeout)
        self._pose: np.ndarray | None = None  # the latest estimate, at its stamp
        self._stamp = 0.0  # its stamp [s] (<= 0: none)
        #: The stamped estimates of about the last second, oldest first (:meth:`_pose_at`).
        self._estimates: deque[tuple[float, np.ndarray]] = deque(maxlen=ESTIMATES_KEPT)
        self._received: float | None = None
        self._last_tick: float | None = None
        self.at_tick: np.ndarray | None = None  # the pose the last step used
        self.info: ControlInfo | None = None
        self.estimates_rejected = 0
        self.solve_time_max = 0.0
        self.solve_time_total = 0.0
        self.steps = 0
        self.deadline_misses = 0
        self.infeasible_steps = 0
        self.safety_interventions = 0
        self.modes = ModeLog(self.dt)
        self._waiting = 'no odometry yet'
        self._holds: dict[str, tuple[str, bool]] = {}  # cause: (reason, is an error)
        self._published_level = 0
        self._reset_window()

    # --- inputs ------------------------------------------------------------------------

    @property
    def obstacles(self) -> tuple:
        """Return the obstacles the controller and the safety check avoid."""
        return self.controller.obstacles

    def set_obstacles(self, obstacles: Any) -> None:
        """Give the controller and the safety check new (known) obstacles."""
        if self.perception is not None:
            self.perception.set_known(obstacles)
            obstacles = self.perception.obstacles(self._last_tick or 0.0, self.at_tick,
                                                  self._obstacle_limit())
        self.controller.set_obstacles(obstacles)
        self.safety.set_obstacles(self.controller.obstacles)

    def _obstacle_limit(self) -> int | None:
        return getattr(self.controller, 'max_obstacles', None)

    def configure_perception(self, config: PerceptionConfig) -> None:
        """Take a runtime change of the perception parameters."""
        if self.perception is not None:
            self.perception.configure(config)

    def configure_peers(self, config: PeersConfig | PredictionConfig) -> None:
        """Take a runtime change of ``world.peer_timeout`` or ``world.plan_timeout``."""
        peers = self.perception.peers if self.perception is not None else None
        if peers is None:
            return
        if isinstance(config, PeersConfig):
            peers.peers = config
        else:
            peers.config = config

    def on_scan(self, scan: Scan) -> None:
        """
        Take a laser scan (taken at ``scan.t``): perception places it with the estimate.

        The latest estimate is carried to the scan's stamp under the commands sent since
        (or taken as it is for a scan older than it); before any estimate a scan is unused.
        """
        if self.perception is None or self._pose is None:
            return
        reason = self.perception.on_scan(scan, self._pose_at(scan.t))
        if reason is not None:
            self.log.warning(f'refused a scan ({self.perception.scans_refused} so far): '
                             f'{reason}', every=5.0)

    def on_peer_plan(self, name: str, times: np.ndarray, poses: np.ndarray) -> None:
        """Take the plan of peer ``name`` (poses (K, 3) at ``times``; ``world.peers``)."""
        if self.perception is not None:
            self.perception.on_peer_plan(name, times, poses)

    def on_peer_estimate(self, name: str, t: float, pose: np.ndarray, v: float) -> None:
        """Take the estimate of peer ``name`` at ``t`` and its speed ``v`` (``world.peers``)."""
        if self.perception is not None:
            self.perception.on_peer_estimate(name, t, pose, v)

    def _pose_at(self, t: float) -> np.ndarray:
        """
        Return the robot's pose at ``t`` from the estimates received so far.

        The last estimate stamped at or before ``t`` is carried to ``t`` under the commands
        sent since: a scan that arrives after a newer estimate (the laser's and the
        estimator's messages take their own ways) is placed where the robot was when it was
        taken, not where it is now -- 5 cm and more of a perceived obstacle's place at the
        paper's speeds.  A scan older than every kept estimate takes the oldest; unstamped
        estimates are taken as they are.
        """
        if self._stamp <= 0.0:
            return self._pose
        stamp, pose = self._estimates[0]
        for kept_stamp, kept in reversed(self._estimates):
            if kept_stamp <= t:
                stamp, pose = kept_stamp, kept
                break
        return self.history.predict(pose, stamp, t) if t > stamp else pose

    def on_path(self, poses: np.ndarray, frame: str, stamps: np.ndarray | None = None,
                stamp: float | None = None) -> str | None:
        """
        Take a planner's path (poses (n, 3) in ``frame``); return why it is refused.

        It starts at the next tick (see :mod:`.path_follower`); a refused path is warned
        about once and the running route stays.
        """
        if self.follower is None:
            return self.refuse_path('trajectory.kind is not path')
        refused = self.follower.refused
        reason = self.follower.offer(poses, frame, stamps, stamp)
        if reason is not None and self.follower.refused > refused:
            self._warn_refused(reason)
        return reason

    def refuse_path(self, reason: str) -> str:
        """Refuse a path that could not be read (counted and warned about like the others)."""
        if self.follower is not None:
            self.follower.received += 1
            self.follower.refuse(reason)
        self._warn_refused(reason)
        return reason

    def _warn_refused(self, reason: str) -> None:
        refused = self.follower.refused if self.follower is not None else 0
        self.log.warning(f'refused a path ({refused} so far): {reason}; the running route '
                         'stays')
        self._path_refusal = reason

    def configure(self, config: ControlLoopConfig) -> None:
        """Take a runtime change of the loop's parameters."""
        self.config = config
        self.tracking.config = config
        self.safety.lookahead = config.safety_lookahead
        self.history.horizon = config.odom_timeout

    def on_estimate(self, pose: np.ndarray, stamp: float, now: float) -> None:
        """Take an estimate (pose at ``stamp``; ``stamp <= 0``: unknown) received at ``now``."""
        pose = np.asarray(pose, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            self.reject_estimate(f'pose {pose.tolist()} is not three finite numbers')
            return
        self._pose = pose
        self._stamp = float(stamp) if math.isfinite(stamp) else 0.0
        if self._estimates and self._stamp < self._estimates[-1][0]:
            self._estimates.clear()  # a stamp back in time: another clock, a restart
        if self._stamp > 0.0:
            self._estimates.append((self._stamp, pose))
        self._received = float(now)
        if not self.clock.started:
            self.clock.start(now)
            self.log.info('first valid odometry: the trajectory clock starts now')

    def reject_estimate(self, reason: str) -> None:
        """Count an estimate message that could not be read (the estimate is kept)."""
        self.estimates_rejected += 1
        self.log.warning(f'ignored odometry/filtered ({self.estimates_rejected} so far): '
                         f'{reason}', every=2.0)

    def hold(self, cause: str, reason: str | None, error: bool = False) -> None:
        """
        Set (``reason``) or lift (None) the hold named ``cause``: step 0 of the module text.

        An ``error`` hold makes the status ERROR, another one WARN.
        """
        if reason is None:
            if self._holds.pop(cause, None) is not None:
                self.log.info(f'{cause} lifted: resuming')
            return
        if cause not in self._holds:
            self.log.warning(f'{reason}: holding the robot and the trajectory clock')
        self._holds[cause] = (reason, error)

    # --- the step ------------------------------------------------------------------------

    def tick(self, now: float) -> Tick:
        """Run one control step at ``now`` [s] (see the module text)."""
        now = float(now)
        if self._last_tick is not None and now < self._last_tick:
            self.history.clear()  # a clock that ran back (a simulated clock restarted)
        elif self._last_tick is not None and now - self._last_tick > self.config.odom_timeout:
            self.clock.hold(self._last_tick + self.dt)  # the robot stood meanwhile
        self._last_tick = now
        timeout = self.config.odom_timeout
        if self._holds:
            self.clock.hold(now)
            self.history.record(now, np.zeros(2))
            return Tick(np.zeros(2), None, self._published_level != 2 and self._level() == 2)
        if self._received is None:
            return self._stop('no odometry yet on odometry/filtered', now)
        age = now - self._received
        if age > timeout:
            return self._stop(f'odometry/filtered is {age:.2f} s old (odom_timeout '
                              f'{timeout:g} s)', now)
        self._waiting = ''
        pose = self._pose
        if self.config.latency_compensation and self._stamp > 0.0:
            pose = self.history.predict(pose, self._stamp, now)
        self.at_tick = pose
        if self.perception is not None:
            self.controller.set_obstacles(self.perception.obstacles(now, pose,
                                                                    self._obstacle_limit()))
            self.safety.set_obstacles(self.controller.obstacles)
        route_changed = False
        if self.follower is not None:
            route_changed = self._start_path(pose, now)
            if self.follower.state != FOLLOWING:
                self.clock.hold(now)
                self.history.record(now, np.zeros(2))
                return Tick(np.zeros(2), None, route_changed=route_changed)
        t = self.clock.run(now)
        start = time.perf_counter()
        u, info = self.controller.compute(pose, t)
        compute = time.perf_counter() - start
        info.solve_time = info.solve_time or compute
        u = np.asarray(u, dtype=float)
        if info.status != 'invalid_input':
            error = math.hypot(pose[0] - info.reference[0], pose[1] - info.reference[1])
            if math.isfinite(error):
                self.tracking.update(error, now)
        if self.tracking.stopped:
            u = np.zeros(2)
            if self.tracking.resume_due():
                self._resume(pose, now)
        if self.tracking.stopped or (info.status != 'ok' and not np.any(u)):
            self.clock.hold(now)
        if self.follower is not None and self.follower.check_goal(pose, t):
            u = np.zeros(2)
            self.log.info(f'goal reached: {self.follower.distance_to_goal(pose):.3f} m from '
                          'the last pose; holding until the next path')
        if not np.all(np.isfinite(u)):  # the controllers never return one; never pass it on
            u = np.zeros(2)
        u, intervention = self.safety.check(pose, u)
        if intervention is not None:
            self._note_intervention(intervention, u)
        self.info = info
        self._note(info)
        self.modes.note(info.mode, now)
        self.history.record(now, u)
        alarm = self._published_level != 2 and self._level() == 2
        return Tick(u, info, alarm, route_changed)

    def _start_path(self, pose: np.ndarray, now: float) -> bool:
        """Start a pending path (module text of :mod:`.path_follower`); True: a new route."""
        follower = self.follower
        if not follower.pending:
            return False
        reference = None
        if follower.state == FOLLOWING:
            r = self.controller.trajectory(self.clock.time(now))
            reference = np.array([r.x, r.y, r.theta, r.v], dtype=float)
        last = self.history.at(now) if len(self.history) else np.zeros(2)
        reason = follower.start(reference, pose, float(last[0]), self.obstacles)
        if reason is not None:
            self._warn_refused(reason)
            return False
        if follower.state != FOLLOWING:
            self.controller.set_trajectory(Standstill(pose))
            self.log.info('an empty path: route cancelled, commanding zero velocity')
            return True
        trajectory = follower.trajectory
        self.controller.set_trajectory(trajectory)
        self.clock.jump(now, 0.0)
        self.log.info(f'following a new route: {trajectory.length:.2f} m in '
                      f'{trajectory.duration:.1f} s to ({follower.route.goal[0]:.2f}, '
                      f'{follower.route.goal[1]:.2f})')
        if follower.crossed:
            self.log.warning(f'the route runs through obstacle(s) {follower.crossed}: (19) '
                             'keeps the robot out of them')
        return True

    def _resume(self, pose: np.ndarray, now: float) -> None:
        """Resume after a tracking stop: from the reference point nearest the robot."""
        t = self.controller.trajectory.nearest_time(pose[:2], self.clock.time(now))
        self.clock.jump(now, t)
        reset = getattr(self.controller, 'reset', None)
        if reset is not None:
            reset()
        self.tracking.resume()
        self.log.warning(f'resuming after tracking stop {self.tracking.stops}: the reference '
                         f'restarts from its nearest point, trajectory time {t:.2f} s')

    def stop(self, now: float) -> np.ndarray:
        """Return the zero command sent when the node goes (it is recorded too)."""
        self.history.record(float(now), np.zeros(2))
        return np.zeros(2)

    def _stop(self, reason: str, now: float) -> Tick:
        """Hold the robot still: zero command, the clock stands, and say why."""
        self._waiting = reason
        self.clock.hold(now)
        self.history.record(now, np.zeros(2))
        self.log.warning(f'{reason}: commanding zero velocity', every=2.0)
        return Tick(np.zeros(2), None)

    def _note_intervention(self, intervention: Intervention, u: np.ndarray) -> None:
        self.safety_interventions += 1
        self._intervention = intervention
        applied = getattr(self.controller, 'applied', None)
        if applied is not None:
            applied(u)

    def _note(self, info: ControlInfo) -> None:
        """Keep the worst figures of the steps since the last publication."""
        self.solve_time_max = max(self.solve_time_max, info.solve_time)
        self.solve_time_total += info.solve_time
        self.steps += 1
        if info.solve_time > self.dt:
            self.deadline_misses += 1
        self._worst_slack = max(self._worst_slack, float(info.max_slack))
        excess = getattr(self.controller, 'slack_beyond_backoff', None)
        if info.max_slack > SLACK_TOLERANCE and excess is not None:
            slack, backoff, index = excess()
            if slack - backoff > SLACK_TOLERANCE:
                inside = penetration(self.at_tick[:2], self.obstacles[index:index + 1])[0] > 0
                key = 'here' if inside else 'ahead'
                kept = self._relaxed.get(key)
                if kept is None or slack - backoff > kept[0] - kept[1]:
                    self._relaxed[key] = (slack, backoff, index)
        if info.status == 'infeasible':
            self.infeasible_steps += 1
            blocked = getattr(self.controller, 'blocked', None)
            self._blocked = blocked.describe() if blocked is not None else 'no way round'
        if self.obstacles and info.status != 'invalid_input':
            gap = float(clearance(self.at_tick[:2], self.obstacles))
            self._least_clearance = min(self._least_clearance, gap)

    def _reset_window(self) -> None:
        """Start the figures kept between two publications afresh."""
        self._worst_slack = 0.0
        #: Slack beyond the back-off (slack, back-off, obstacle), with the estimate inside
        #: that obstacle's back-off ('here') or outside it (only the plan: 'ahead').
        self._relaxed: dict[str, tuple[float, float, int]] = {}
        self._least_clearance = math.inf
        self._blocked = ''
        self._intervention: Intervention | None = None
        self._path_refusal = ''

    # --- what the node publishes besides the command ------------------------------------

    def reference_path(self, samples: int = 400) -> np.ndarray:
        """Return the whole nominal reference (one period, the open curve, the route)."""
        if self.follower is not None and self.follower.trajectory is None:
            return np.zeros((0, 3))
        return self.controller.trajectory.path(samples)

    def published(self, status: Status, periodic: bool = True) -> None:
        """Note that ``status`` went out; a periodic publication starts the window afresh."""
        self._published_level = status.level
        if periodic:
            self._reset_window()

    def _assess(self) -> tuple[list[str], list[str]]:
        """Return the errors and warnings of the module text, most important first."""
        info = self.info
        errors: list[str] = []
        warnings: list[str] = []
        for reason, error in self._holds.values():
            (errors if error else warnings).append(f'held: {reason}')
        if self._least_clearance < 0.0:
            errors.append('estimate inside an obstacle (clearance '
                          f'{self._least_clearance:.3f} m)')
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
        if self.tracking.stopped:
            errors.append(self.tracking.describe())
        elif self.tracking.warning:
            warnings.append(self.tracking.describe())
        if self._intervention is not None:
            warnings.append(self._intervention.describe())
        if self._path_refusal:
            warnings.append(f'refused a path: {self._path_refusal}')
        if self.follower is not None and self.follower.state == FOLLOWING and \
                self.follower.crossed:
            warnings.append(f'the route runs through obstacle(s) {self.follower.crossed}: '
                            '(19) keeps the robot out')
        limit = getattr(self.controller, 'max_fallback_steps', None)
        if self._waiting:
            warnings.insert(0, f'{self._waiting}: commanding zero velocity')
        elif info is not None and info.status == 'invalid_input':
            warnings.append('invalid pose or time refused: commanding zero velocity')
        elif info is not None and info.status not in ('ok', 'infeasible'):
            if limit is None:
                warnings.append(f'controller {info.status}: commanding zero velocity')
            elif info.fallback_steps > limit:
                errors.append(f'solver {info.status}: stopped after {info.fallback_steps} '
                              f'failed samples (max_fallback_steps {limit})')
            else:
                warnings.append(f'solver {info.status}: following the shifted previous plan '
                                f'({info.fallback_steps} of {limit})')
        return errors, warnings

    def _level(self) -> int:
        errors, warnings = self._assess()
        return 2 if errors else (1 if warnings else 0)

    def status(self) -> Status:
        """Return the diagnostic status of the module text (computing it resets nothing)."""
        info = self.info
        values: dict[str, Any] = {
            'solve_time_ms': round(info.solve_time * 1e3, 4) if info else 0.0,
            'solve_time_ms_max': round(self.solve_time_max * 1e3, 4),
            'solve_time_ms_mean': round(self.solve_time_total / max(self.steps, 1) * 1e3, 4),
            'status': info.status if info else 'waiting',
            'iterations': info.iterations if info else 0,
            'max_slack': round(self._worst_slack, 6),
            'deadline_misses': self.deadline_misses,
            'fallback_steps': info.fallback_steps if info else 0,
            'odometry_rejected': self.estimates_rejected,
            'active_detour': bool(info.active_detour) if info else False,
            'infeasible_steps': self.infeasible_steps,
            'safety_interventions': self.safety_interventions,
            'tracking_stops': self.tracking.stops,
            'tracking_error_m': round(self.tracking.error, 4),
        }
        if math.isfinite(self._least_clearance):
            values['estimate_clearance_m'] = round(self._least_clearance, 4)
        values.update(self.modes.values())
        if self.perception is not None:
            values.update(self.perception.values())
        ok = 'tracking'
        follower = self.follower
        if follower is not None:
            values['paths_received'] = follower.received
            values['paths_refused'] = follower.refused
            if self.at_tick is not None and follower.route is not None:
                values['distance_to_goal_m'] = round(follower.distance_to_goal(self.at_tick), 4)
            if follower.state != FOLLOWING:
                values['status'] = ok = follower.state
        level, message = worst(*self._assess(), ok=ok)
        return Status(level, message, values)

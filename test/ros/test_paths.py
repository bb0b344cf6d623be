"""
Following a planner's paths over real DDS (``trajectory.kind: path``, issue 10).

Every test runs ``plant_node``, ``ekf_node`` and a controller (``nmpc_node`` or ``dfl_node``)
as separate processes (:class:`support.path_loop.PathLoop`) and publishes ``nav_msgs/Path``
messages on ``plan`` from the test's probe once the nodes are up: an S-shaped route past an
obstacle, a re-plan halfway, a path with a NaN (refused, the running route kept), an empty
path (the route cancelled), and paths from a volatile and from a transient-local writer (the
latter published before the controller exists).  Asserted from what the probe hears (the
ground truth, ``cmd_vel``, ``reference/path``, ``/diagnostics``): the goal is reached within
``goal_tolerance`` and the robot stops there, never touching the obstacle, with the commanded
speed changing no faster than ``limits.a_max`` allows (plus the noise bounds stated below).
``pytest -s`` prints the figures, before the assertions.  (rclpy warns that the probe's
volatile ``plan`` writer does not reach the controller's transient-local reader: by design,
the controller's volatile reader takes it.)
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Path as PathMsg
import numpy as np
from p3at_nmpc.ros.qos import LATCHED
from p3at_nmpc.trajectory import ArcSpline
import pytest
from support.fault_loop import stop_time
from support.path_loop import (A_MAX, distance_to_polyline, DT, GOAL_TOLERANCE, headings,
                               max_rate, obstacle_clearance, obstacle_overrides, path_loop,
                               PathLoop, polyline_length, start_pose)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

__all__ = ['path_loop']  # the fixture, used by name

OK, WARN = DiagnosticStatus.OK, DiagnosticStatus.WARN
LEVELS = {OK: 'OK', WARN: 'WARN', DiagnosticStatus.ERROR: 'ERROR'}
SPEED = 0.5  # trajectory.speed of support.path_loop.PATH_KIND [m/s]

#: The S-shaped route (6.8 m of legs; 6.9 m of spline) and an obstacle inside its first bend
#: (the spline's apex is (1.5, 0.8)), 0.305 m from the route: the route passes 0.005 m clear
#: of it, but through its inflated disc (r_o (1 + eps) = 0.33 m, which (19) keeps the NMPC out
#: of) and through the DFL's detour circle (r_o + d1 = 0.5 m): both controllers must react.
S_ROUTE = np.array([(0.0, 0.0), (1.5, 0.8), (3.0, 0.0), (4.5, -0.8), (6.0, 0.0)])
S_OBSTACLES = [(1.5, 0.495, 0.3)]
#: The re-plan test's first route (straight, 6 m) and the second one's legs, in the robot's
#: frame from where it is halfway: a left turn to another goal 3.3 m on.
STRAIGHT = np.array([(0.0, 0.0), (2.0, 0.0), (4.0, 0.0), (6.0, 0.0)])
REPLAN_LEGS = [(1.0, 0.2), (2.0, 1.0), (2.4, 2.0)]

#: The commanded speed's rate of change over any window of at least ACCEL_WINDOW seconds may
#: exceed a_max by ACCEL_NOISE: the controller's corrections of a few mm/s per tick, the
#: zero command at the goal (from the few cm/s the reference has left there) and the jitter
#: of cmd_vel's arrival times (tens of ms on this loaded machine) [m/s^2, s].
ACCEL_NOISE = 0.3
ACCEL_WINDOW = 0.3
#: The follower judges the goal by the estimate; the true pose differs from it by the
#: localisation error (a few mm) [m].
TRUE_GOAL_MARGIN = 0.02
#: Stopped: |v| below this for STOP_HOLD seconds [m/s, s].
STOPPED = 0.01
STOP_HOLD = 2.0
#: RMS distance of the true positions from the timed route (the reference/path): the NMPC
#: runs within a few cm of it, the DFL's detour round the obstacle takes it 0.2 m off [m].
RMS_BOUND = 0.15
#: A command's step at a re-plan may exceed a_max * dt by the corrections the controller
#: makes from one tick to the next while it follows a route (printed beside it) [m/s].
STEP_NOISE = 0.03
#: A cancelled route: the robot stands within this long of the empty path [s] (a control
#: tick, the transport and the plant's integration step take a tenth of it).
CANCEL_BOUND = 1.0


def _time_bound(points: np.ndarray) -> float:
    """Return how long a route may take from its publication to the goal [s]."""
    return polyline_length(points) / SPEED * 1.5 + 5.0


def _start(points: np.ndarray) -> np.ndarray:
    """Return the pose at a route's start, heading along the spline the controller fits."""
    tangent = ArcSpline(points).at(np.array(0.0))[1]
    return np.array([*points[0], math.atan2(tangent[1], tangent[0])])


def _ahead(sim: PathLoop, legs: list[tuple[float, float]]) -> np.ndarray:
    """Return a route from the robot's true position along ``legs`` in its own frame [m]."""
    _, poses, _ = sim.truth()
    x, y, th = poses[-1]
    c, s = math.cos(th), math.sin(th)
    return np.array([(x, y)] + [(x + c * a - s * b, y + s * a + c * b) for a, b in legs])


def _wait_ready(sim: PathLoop) -> None:
    """Record until the controller, with odometry, waits for a path (OK, cmd_vel zero)."""
    status = sim.wait_status(lambda s, v: s.level == OK and v.get('status') == 'waiting_for_path',
                             0.0, 30.0)
    assert status is not None, (sim.statuses('controller'), sim.logs())
    sim.spin(0.5)


def _moving(sim: PathLoop, since: float) -> np.ndarray:
    """Return the stamps of the true samples after ``since`` at which the robot moves."""
    t, _, twist = sim.truth()
    return t[(t > since) & (np.abs(twist[:, 0]) > 0.0)]


def _accel(sim: PathLoop, since: float, until: float) -> tuple[float, float]:
    """Return the largest rate of change of cmd_vel's v in [since, until] and when [m/s^2, s]."""
    t_cmd, cmds = sim.commands()
    keep = (t_cmd >= since) & (t_cmd <= until)
    return max_rate(t_cmd[keep], cmds[keep, 0], ACCEL_WINDOW)


def _steps(sim: PathLoop, since: float, until: float) -> tuple[float, float]:
    """Return the largest |v step| between consecutive cmd_vel in [since, until] and when."""
    t_cmd, cmds = sim.commands()
    keep = np.flatnonzero((t_cmd >= since) & (t_cmd <= until))
    steps = np.abs(np.diff(cmds[keep, 0]))
    k = int(np.argmax(steps))
    return float(steps[k]), float(t_cmd[keep[k + 1]])


@dataclass
class Reached:
    """How a route sent at ``sent`` ended (times are wall-clock seconds)."""

    sent: float
    bound: float  # the time it may take [s]
    status: DiagnosticStatus | None  # the first goal_reached status of this route
    moving: float  # the robot's first motion
    stopped: float  # when it stopped (from the ground truth)
    true_error: float  # the true and the estimated distances from the goal at the end [m]
    estimate_error: float
    v_after: float  # the largest true |v| in the STOP_HOLD seconds after the stop [m/s]

    @property
    def took(self) -> float:
        """Return the time from the path to the stop [s]."""
        return self.stopped - self.sent

    def describe(self) -> str:
        """Return the figures in one line."""
        return (f'goal {self.took:.2f} s after the path (bound {self.bound:.1f} s), final error '
                f'{self.true_error:.3f} m true / {self.estimate_error:.3f} m estimated '
                f'(goal_tolerance {GOAL_TOLERANCE:g}); then max |v| {self.v_after:.4f} m/s '
                f'for {STOP_HOLD:g} s')

    def check(self, sim: PathLoop) -> None:
        """Assert the goal reached in time, within the tolerance, and the robot stopped."""
        assert self.status is not None, (sim.statuses('controller', self.sent)[-1:], sim.logs())
        assert self.status.level == OK, self.status
        assert self.took <= self.bound
        assert self.estimate_error <= GOAL_TOLERANCE
        assert self.true_error <= GOAL_TOLERANCE + TRUE_GOAL_MARGIN
        assert self.v_after < STOPPED
        assert sim.values().get('status') == 'goal_reached', sim.values()


def _reach(sim: PathLoop, points: np.ndarray, sent: float) -> Reached:
    """Record until the route ``points`` sent at ``sent`` ends and STOP_HOLD after that."""
    bound = _time_bound(points)
    assert sim.probe.spin_until(lambda: len(_moving(sim, sent)), bound), 'it never moved'
    moving = float(_moving(sim, sent)[0])
    # A status after the robot moved is one of this route, not the goal of the last.
    status = sim.wait_status(lambda s, v: v.get('status') == 'goal_reached', moving,
                             sent + bound + 2.0 - time.time())
    t, poses, twist = sim.truth()
    stopped = stop_time(t, poses, twist, moving)
    assert sim.probe.spin_until(lambda: sim.truth()[0][-1] > stopped + 0.05 + STOP_HOLD,
                                STOP_HOLD + 10.0)
    t, poses, twist = sim.truth()
    hold = (t > stopped + 0.05) & (t <= stopped + 0.05 + STOP_HOLD)
    assert hold.sum() >= STOP_HOLD / DT * 0.8, f'{hold.sum()} samples in {STOP_HOLD:g} s'
    _, estimate, _ = sim.poses('odometry/filtered')
    goal = points[-1, :2]
    return Reached(sent, bound, status, moving, stopped,
                   float(np.hypot(*(poses[-1, :2] - goal))),
                   float(np.hypot(*(estimate[-1, :2] - goal))),
                   float(np.abs(twist[hold, 0]).max()))


@pytest.mark.parametrize('controller', ['nmpc_node', 'dfl_node'])
def test_s_route_past_an_obstacle_to_the_goal(path_loop, controller):
    sim = path_loop(controller, shared={**obstacle_overrides(S_OBSTACLES),
                                        **start_pose(_start(S_ROUTE))})
    _wait_ready(sim)
    _, cmds = sim.commands()
    _, _, twist = sim.truth()
    assert len(cmds) >= 5 and np.all(cmds == 0.0), cmds
    assert np.all(twist == 0.0)

    sent = sim.send(headings(S_ROUTE))
    reached = _reach(sim, S_ROUTE, sent)
    t, poses, _ = sim.truth()
    on_route = (t >= reached.moving) & (t <= reached.stopped)
    route = sim.route(sent - 1.0)  # the timed route the controller published
    distances = distance_to_polyline(poses[on_route], route)
    rms = float(np.sqrt(np.mean(distances ** 2)))
    gap = obstacle_clearance(poses[t >= sent], S_OBSTACLES)
    route_gap = obstacle_clearance(route, S_OBSTACLES)
    accel, when = _accel(sim, sent, reached.stopped + 1.0)
    values, plant = sim.values(), sim.plant_values()
    print(f'\n{controller}: {reached.describe()}; path RMS {rms:.3f} m (bound {RMS_BOUND:g}), '
          f'max {distances.max():.3f} m over {on_route.sum()} samples; least clearance '
          f'{gap:.3f} m (the route: {route_gap:.3f} m); max |dv/dt| {accel:.3f} m/s^2 at '
          f'+{when - sent:.1f} s (bound a_max {A_MAX:g} + {ACCEL_NOISE:g} over windows of '
          f'{ACCEL_WINDOW:g} s); collisions {plant.get("collisions")}')
    reached.check(sim)
    assert plant.get('collisions') == '0' and gap > 0.0
    assert gap > route_gap  # it kept farther from the obstacle than the route goes
    assert accel <= A_MAX + ACCEL_NOISE
    assert rms <= RMS_BOUND
    assert values.get('paths_received') == '1' and values.get('paths_refused') == '0'
    sim.assert_healthy()


def test_replanned_halfway_the_new_goal_is_reached_without_a_step(path_loop):
    controller = 'nmpc_node'  # (DFL re-plans alike: test/closed_loop/test_path_loop.py)
    sim = path_loop(controller, shared=start_pose([0.0, 0.0, 0.0]))
    _wait_ready(sim)
    first = sim.send(headings(STRAIGHT))
    assert sim.probe.spin_until(lambda: sim.truth()[1][-1, 0] >= 3.0, _time_bound(STRAIGHT)), \
        (sim.truth()[1][-1], sim.logs())
    second = _ahead(sim, REPLAN_LEGS)
    replanned = sim.send(headings(second))
    reached = _reach(sim, second, replanned)
    switch = sim.route_started(replanned - 0.5)  # the tick that started the new route
    step, when = _steps(sim, switch - 1.0, switch + 1.0)
    steady, _ = _steps(sim, first + 3.0, switch - 1.0)
    bound = A_MAX * DT + STEP_NOISE
    accel, _ = _accel(sim, first, reached.stopped + 1.0)
    values = sim.values()
    _, estimates, _ = sim.poses('odometry/filtered')
    old_goal = float(np.hypot(*(estimates[:, :2] - STRAIGHT[-1]).T).min())
    print(f'\n{controller}: re-planned at ({second[0, 0]:.2f}, {second[0, 1]:.2f}), the new '
          f'route started {switch - replanned:.3f} s after it was sent; largest v step within '
          f'1 s of the switch {step:.4f} m/s at {when - switch:+.2f} s (bound a_max dt + '
          f'{STEP_NOISE:g} = {bound:.3f}; largest while following before: {steady:.4f}); new '
          f'{reached.describe()}; max |dv/dt| {accel:.3f} m/s^2; the old goal never nearer '
          f'than {old_goal:.2f} m')
    reached.check(sim)
    assert abs(switch - replanned) < 1.0
    assert step <= bound
    assert accel <= A_MAX + ACCEL_NOISE
    assert values.get('paths_received') == '2' and values.get('paths_refused') == '0'
    assert old_goal > 1.0
    sim.assert_healthy()


def test_a_nan_path_is_refused_the_route_kept_an_empty_path_cancels(path_loop):
    route = np.array([(0.0, 0.0), (1.5, 0.0), (3.0, 0.0)])
    sim = path_loop('nmpc_node', shared=start_pose([0.0, 0.0, 0.0]))
    _wait_ready(sim)
    sent = sim.send(headings(route))
    assert sim.probe.spin_until(lambda: sim.truth()[1][-1, 0] >= 1.0, _time_bound(route))
    nan = headings(_ahead(sim, [(1.0, 1.0), (2.0, 2.0)]))
    nan[1, 0] = math.nan
    refused_at = sim.send(nan)
    warned = sim.wait_status(lambda s, v: v.get('paths_refused') == '1', refused_at, 3.0)
    reached = _reach(sim, route, sent)
    values = sim.values()
    print(f'\nNaN path: next status {LEVELS.get(warned.level) if warned else None} '
          f'"{warned.message if warned else ""}"; the old route: {reached.describe()}; '
          f'paths_received {values.get("paths_received")}, paths_refused '
          f'{values.get("paths_refused")}')
    assert warned is not None and warned.level == WARN and 'refused a path' in warned.message
    reached.check(sim)
    assert values.get('paths_received') == '2' and values.get('paths_refused') == '1'

    onward = _ahead(sim, [(1.5, 0.3), (3.0, 0.3)])
    driving = sim.send(headings(onward))
    assert sim.probe.spin_until(lambda: sim.truth()[2][-1, 0] >= 0.3, 10.0)
    cancelled = sim.send(np.zeros((0, 3)))
    status = sim.wait_status(lambda s, v: v.get('status') == 'cancelled', cancelled, 3.0)
    assert sim.probe.spin_until(lambda: sim.truth()[0][-1] > cancelled + CANCEL_BOUND + 1.0,
                                10.0)
    t, poses, twist = sim.truth()
    speed = float(twist[np.flatnonzero(t <= cancelled)[-1], 0])
    stood = stop_time(t, poses, twist, cancelled - DT) - cancelled
    later = t > cancelled + CANCEL_BOUND
    values = sim.values()
    print(f'empty path at {speed:.2f} m/s, {cancelled - driving:.1f} s into the next route: '
          f'the robot stood {stood:.3f} s after it (bound {CANCEL_BOUND:g} s); status '
          f'{values.get("status")} ({LEVELS.get(status.level) if status else None})')
    assert status is not None and status.level == OK
    assert stood <= CANCEL_BOUND
    assert later.sum() >= 5 and np.all(np.abs(twist[later, 0]) < STOPPED)
    assert values.get('paths_received') == '4' and values.get('paths_refused') == '1'
    sim.assert_healthy()


def test_volatile_and_transient_local_paths_both_arrive(path_loop):
    sim = path_loop('dfl_node', shared=start_pose([0.0, 0.0, 0.0]), start_controller=False)
    latched = sim.probe.node.create_publisher(PathMsg, 'plan', LATCHED)
    decoy = headings(np.array([(0.0, 0.0), (0.0, -1.0), (0.0, -2.0)]))
    sim.send(decoy)  # volatile, before the controller: nobody keeps it
    first = np.array([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)])
    latched_at = sim.send(headings(first), latched)
    sim.spin(1.0)
    started = time.time()
    sim.start_controller()
    assert sim.probe.spin_until(lambda: latched.get_subscription_count() >= 2, 10.0)
    up = float(sim.arrivals('cmd_vel')[sim.arrivals('cmd_vel') > started][0])  # first tick
    reached = _reach(sim, first, up)
    values = sim.values()
    print(f'\ntransient-local path sent {up - latched_at:.1f} s before the controller'
          f' ticked first: {reached.describe()} (from that tick); paths_received '
          f'{values.get("paths_received")} (the volatile decoy sent before it: lost)')
    reached.check(sim)
    assert values.get('paths_received') == '1'

    second = _ahead(sim, [(1.0, 0.5), (2.0, 0.5)])
    sent = sim.send(headings(second))
    reached = _reach(sim, second, sent)
    values = sim.values()
    _, estimates, _ = sim.poses('odometry/filtered')
    print(f'volatile path: {reached.describe()}; paths_received '
          f'{values.get("paths_received")}, paths_refused {values.get("paths_refused")}; '
          f'least y {estimates[:, 1].min():.3f} m (the decoy goes to -2)')
    reached.check(sim)
    assert values.get('paths_received') == '2' and values.get('paths_refused') == '0'
    assert estimates[:, 1].min() > -0.3  # the decoy was never driven
    sim.assert_healthy()

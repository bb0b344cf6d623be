"""The controller's loop (loop/control_loop.py), driven step by step as a node drives it."""

import dataclasses
import math

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.control.hybrid import HybridConfig, HybridController
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.loop.control_loop import ControlLoop, ControlLoopConfig, path_follower
from p3at_nmpc.loop.perception_loop import PerceptionLoop
from p3at_nmpc.loop.simulation import Feedforward
from p3at_nmpc.loop.status import ERROR, MemoryLog, OK, WARN
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.perception.config import PerceptionConfig
from p3at_nmpc.perception.laser import Scan
from p3at_nmpc.trajectory import make_trajectory
import pytest
from support.ray_caster import ANGLE_MAX, cast, SCAN

AWAY = {'obstacles_x': (10.0,), 'obstacles_y': (10.0,), 'obstacles_radius': (0.3,)}
SHARED = SharedConfig(**AWAY)
DT = SHARED.dt
START = 1000.0  # the node clock's reading at the first step [s]
POSE = np.array(SHARED.initial_pose)


class Driver:
    """Runs a loop as its node would: estimates in, a tick every dt."""

    def __init__(self, controller, shared=SHARED, **config) -> None:
        self.log = MemoryLog()
        loop_config = ControlLoopConfig(**config)
        self.loop = ControlLoop(controller, loop_config, DT, self.log,
                                path_follower(loop_config, shared))
        self.now = START
        self.pose = POSE.copy()

    def step(self, estimate: bool = True):
        """Deliver an estimate of this instant (if asked), then tick; advance dt."""
        if estimate:
            self.loop.on_estimate(self.pose, self.now, self.now)
        tick = self.loop.tick(self.now)
        self.now += DT
        return tick


@pytest.fixture
def nmpc():
    return Driver(NmpcController.from_shared(NmpcConfig(max_fallback_steps=2), SHARED))


def test_without_estimates_it_commands_zero_and_says_why(nmpc):
    tick = nmpc.step(estimate=False)
    assert np.all(tick.u == 0.0) and tick.info is None and tick.reference is None
    status = nmpc.loop.status()
    assert status.level == WARN and 'no odometry yet' in status.message
    assert status.values['status'] == 'waiting'


def test_stale_odometry_stops_the_robot_and_the_reference_waits(nmpc):
    for _ in range(20):
        assert nmpc.step().info.status == 'ok'
    last = None
    for _ in range(15):  # 1.5 s without odometry: it drives on odom_timeout, then stops
        tick = nmpc.step(estimate=False)
        last = tick.reference if tick.reference is not None else last
    assert np.all(tick.u == 0.0)
    status = nmpc.loop.status()
    assert status.level == WARN and 'old' in status.message
    assert nmpc.loop.clock.holding
    resumed = nmpc.step().reference
    assert np.hypot(*(resumed[:2] - last[:2])) < 0.5 * 0.15  # it moved one period on
    assert nmpc.loop.clock.held > 1.0
    assert nmpc.loop.status().level == OK


def test_an_injected_failure_follows_the_shifted_plan_then_stops(nmpc):
    for _ in range(10):
        nmpc.step()
    assert nmpc.loop.status().message == 'tracking'
    nmpc.loop.controller.inject_failure(3)
    for k in (1, 2):
        tick = nmpc.step()
        status = nmpc.loop.status()
        assert status.level == WARN and 'shifted previous plan' in status.message
        assert status.values['status'] == 'nonfinite' and status.values['fallback_steps'] == k
        assert tick.u[0] > 0.0 and not tick.alarm
    tick = nmpc.step()  # the third failure: beyond max_fallback_steps = 2
    assert np.all(tick.u == 0.0) and tick.alarm  # an error: publish it now
    status = nmpc.loop.status()
    assert status.level == ERROR and 'stopped' in status.message
    nmpc.loop.published(status, periodic=False)
    assert nmpc.step().info.status == 'ok'  # it recovers
    assert nmpc.loop.status().level == OK


def test_an_obstacle_on_the_estimate_is_an_error_until_the_next_publication(nmpc):
    for _ in range(5):
        nmpc.step()
    nmpc.loop.set_obstacles([Obstacle(*nmpc.pose[:2], 0.8, 0.1)])
    nmpc.step()
    status = nmpc.loop.status()
    assert status.level == ERROR and 'inside an obstacle' in status.message
    assert status.values['estimate_clearance_m'] == pytest.approx(-0.8, abs=1e-3)
    assert status.values['max_slack'] > 0.5
    nmpc.loop.set_obstacles([Obstacle(10.0, 10.0, 0.3, 0.1)])
    nmpc.step()  # one good step does not hide the bad one before the publication ...
    assert nmpc.loop.status().level == ERROR
    nmpc.loop.published(nmpc.loop.status())  # ... which starts the figures afresh
    nmpc.step()
    status = nmpc.loop.status()
    assert status.level == OK and status.values['max_slack'] == 0.0
    assert status.values['estimate_clearance_m'] > 10.0


def test_boxed_in_it_stops_reports_an_error_and_the_clock_stands(nmpc):
    for _ in range(5):
        nmpc.step()
    x, y, theta = nmpc.pose
    angles = theta + np.arange(4) * np.pi / 2
    nmpc.loop.set_obstacles([Obstacle(x + np.cos(a), y + np.sin(a), 0.8, 0.1) for a in angles])
    ticks = [nmpc.step() for _ in range(3)]
    assert all(np.all(t.u == 0.0) for t in ticks)
    status = nmpc.loop.status()
    assert status.level == ERROR and 'avoidance infeasible: stopped' in status.message
    assert status.values['status'] == 'infeasible' and status.values['infeasible_steps'] == 3
    assert nmpc.loop.clock.holding


def test_the_estimate_is_predicted_to_the_control_tick():
    driver = Driver(NmpcController.from_shared(NmpcConfig(), SHARED))
    for _ in range(6):
        driver.step()
    v = float(driver.loop.history.at(driver.now)[0])
    assert v > 0.2  # the robot is meant to move: the test exercises the prediction
    driver.loop.on_estimate(driver.pose, driver.now - 0.08, driver.now)  # stamped 80 ms ago
    driver.loop.tick(driver.now)
    ahead = (driver.loop.at_tick - driver.pose)[:2] @ [np.cos(POSE[2]), np.sin(POSE[2])]
    assert 0.9 * v * 0.08 < ahead < 1.1 * v * 0.08 + 0.005, (ahead, v)
    driver.loop.configure(ControlLoopConfig(latency_compensation=False))
    driver.loop.on_estimate(driver.pose, driver.now - 0.08, driver.now)
    driver.loop.tick(driver.now + DT)
    np.testing.assert_array_equal(driver.loop.at_tick, driver.pose)


def test_a_scan_older_than_the_newest_estimate_is_placed_where_the_robot_was():
    # The robot turned a quarter turn between two estimates; a scan taken at the first one
    # and arriving after the second must not be turned with it: the disc stays ahead.
    perception = PerceptionLoop(PerceptionConfig(from_scan=True))
    loop = ControlLoop(DflController.from_shared(DflConfig(), SHARED), ControlLoopConfig(),
                       DT, MemoryLog(), perception=perception)
    before, after = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, math.pi / 2])
    rng = np.random.default_rng(3)
    for k in range(8):
        t = START + k * DT
        loop.on_estimate(before, t, t)
        loop.on_estimate(after, t + 0.05, t + 0.05)
        loop.on_scan(Scan(t, cast(before, [(3.0, 0.0, 0.3)], rng=rng), angle_max=ANGLE_MAX,
                          **SCAN))
    (found,) = perception.obstacles(START + 7 * DT)
    assert math.hypot(found.x - 3.0, found.y) < 0.05, found


def test_a_loop_frozen_for_seconds_does_not_let_the_reference_run_away():
    # The process was stopped (SIGSTOP) for 2 s: no tick, so no command; the robot's
    # watchdog stopped it.  The estimate is fresh again at the next tick, and the reference
    # must resume where the loop stopped, not 2 s further on.
    driver = Driver(DflController.from_shared(DflConfig(), SHARED))
    for _ in range(20):
        before = driver.step().reference
    driver.now += 2.0
    after = driver.step().reference
    assert np.hypot(*(after[:2] - before[:2])) < 2 * 0.5 * DT


def test_a_lasting_tracking_error_warns_stops_and_then_resumes_from_the_nearest_point():
    # The pose stays where it is while the reference runs away from it (small bounds and
    # time keep the test short).
    driver = Driver(NmpcController.from_shared(NmpcConfig(), SHARED), tracking_error_warn=0.4,
                    tracking_error_stop=0.8, tracking_error_time=0.5)
    levels = []
    for _ in range(60):
        tick = driver.step()
        levels.append((driver.loop.status().level, np.any(tick.u != 0.0)))
    assert (WARN, True) in levels  # above the warning bound, still driving
    stop = levels.index((ERROR, False))
    assert driver.loop.tracking.stops >= 1
    # It held the robot for tracking_error_time, then resumed near the pose and drove on.
    resumed = next(k for k in range(stop, 60) if levels[k][1])
    assert (resumed - stop) * DT == pytest.approx(0.5, abs=0.15)
    assert any('resuming after tracking stop' in text for _, text in driver.log.lines)
    assert driver.loop.status().values['tracking_stops'] == driver.loop.tracking.stops


def test_a_command_into_an_obstacle_is_slowed_and_reported():
    shared = SharedConfig(initial_pose=(2.0, 0.0, np.pi / 2))  # the obstacle is at (-2, 0)
    controller = Feedforward(make_trajectory(shared))  # blind: drives through it
    controller.set_obstacles([Obstacle(-2.0, 0.0, 0.3, 0.1)])
    driver = Driver(controller)
    traj = make_trajectory(shared)
    interventions = 0
    for k in range(140):  # the reference reaches the obstacle at 12.6 s
        r = traj(driver.loop.clock.time(driver.now))
        driver.pose = np.array([r.x, r.y, r.theta], dtype=float)
        tick = driver.step()
        interventions += int(tick.u[0] < 0.5 - 1e-9)
    assert interventions > 0 and driver.loop.safety_interventions == interventions
    status = driver.loop.status()
    assert status.values['safety_interventions'] == interventions
    assert any('safety check slowed the command' in m for m in
               [driver.loop.status().message] + [t for _, t in driver.log.lines]) or \
        status.level == WARN


def test_a_runtime_change_of_the_loop_reaches_every_part(nmpc):
    config = dataclasses.replace(nmpc.loop.config, odom_timeout=2.0, safety_lookahead=0.6)
    nmpc.loop.configure(config)
    assert nmpc.loop.safety.lookahead == 0.6 and nmpc.loop.history.horizon == 2.0
    assert nmpc.loop.tracking.config is config


def test_a_hold_stops_the_robot_and_the_clock_until_it_is_lifted(nmpc):
    for _ in range(4):  # (the driver's robot does not move: keep the tracking error small)
        nmpc.step()
    before = nmpc.step().reference
    nmpc.loop.hold('e_stop', 'e_stop engaged')
    for _ in range(30):  # 3 s held, the estimates still coming
        tick = nmpc.step()
        assert np.all(tick.u == 0.0) and tick.info is None
    status = nmpc.loop.status()
    assert status.level == WARN and 'held: e_stop engaged' in status.message
    nmpc.loop.hold('contested', 'cmd_vel has 2 publishers', error=True)
    tick = nmpc.step()
    assert tick.alarm and nmpc.loop.status().level == ERROR
    nmpc.loop.hold('contested', None)
    nmpc.loop.hold('e_stop', None)
    after = nmpc.step().reference
    # The reference went on from where it was held: one or two periods, not 3 s, further.
    assert np.hypot(*(after[:2] - before[:2])) < 3 * 0.5 * DT
    assert nmpc.loop.status().level == OK


# --- trajectory.kind: path ----------------------------------------------------------------

PATH_SHARED = dataclasses.replace(SHARED, trajectory_kind='path', initial_pose=(0.0, 0.0, 0.0),
                                  initial_estimate=(0.0, 0.0, 0.0))
ROUTE = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.0], [2.0, 0.0, 0.0]])


@pytest.fixture
def on_path():
    driver = Driver(Feedforward(make_trajectory(PATH_SHARED)), PATH_SHARED)
    driver.pose = np.zeros(3)
    return driver


def drive(driver, steps):
    """Step with the robot on its reference (a perfect tracker); return the ticks."""
    ticks = []
    for _ in range(steps):
        tick = driver.step()
        if tick.reference is not None:
            driver.pose = tick.reference[:3].copy()
        ticks.append(tick)
    return ticks


def test_a_path_loop_waits_for_a_path_commanding_zero(on_path):
    assert path_follower(ControlLoopConfig(), SHARED) is None  # only for kind path
    ticks = drive(on_path, 5)
    assert all(np.all(t.u == 0.0) and t.reference is None for t in ticks)
    status = on_path.loop.status()
    assert status.level == OK and status.message == 'waiting_for_path'
    assert status.values['status'] == 'waiting_for_path' and status.values['paths_received'] == 0
    assert on_path.loop.reference_path().shape == (0, 3)


def test_it_drives_a_path_to_its_goal_and_holds_there(on_path):
    drive(on_path, 3)
    assert on_path.loop.on_path(ROUTE, 'odom') is None
    first = on_path.step()
    assert first.route_changed and first.info is not None
    assert len(on_path.loop.reference_path()) > 10
    ticks = drive(on_path, 150)
    status = on_path.loop.status()
    assert status.level == OK and status.values['status'] == 'goal_reached'
    assert status.values['distance_to_goal_m'] <= 0.1
    assert np.all(ticks[-1].u == 0.0)
    assert any(text.startswith('goal reached') for _, text in on_path.log.lines)
    v = np.array([t.u[0] for t in ticks])
    assert v.max() == pytest.approx(PATH_SHARED.trajectory_speed, abs=0.01)
    assert np.abs(np.diff(v)).max() <= PATH_SHARED.a_max * DT * 1.01


def test_a_bad_path_is_refused_once_and_the_route_stays(on_path):
    on_path.loop.on_path(ROUTE, 'odom')
    drive(on_path, 5)
    route = on_path.loop.controller.trajectory
    bad = ROUTE.copy()
    bad[1, 1] = np.nan
    assert 'not finite' in on_path.loop.on_path(bad, 'odom')
    assert on_path.loop.refuse_path('a pose cannot be read') == 'a pose cannot be read'
    drive(on_path, 2)
    assert on_path.loop.controller.trajectory is route
    status = on_path.loop.status()
    assert status.level == WARN and 'refused a path: a pose cannot be read' in status.message
    assert (status.values['paths_received'], status.values['paths_refused']) == (3, 2)
    warnings = [text for level, text in on_path.log.lines if 'refused a path' in text]
    assert len(warnings) == 2
    on_path.loop.published(status)
    assert on_path.loop.status().level == OK


def test_an_empty_path_cancels_the_route(on_path):
    on_path.loop.on_path(ROUTE, 'odom')
    ticks = drive(on_path, 20)
    assert ticks[-1].u[0] > 0.1
    on_path.loop.on_path(np.zeros((0, 3)), 'odom')
    tick = on_path.step()
    assert np.all(tick.u == 0.0) and tick.route_changed
    status = on_path.loop.status()
    assert status.level == OK and status.values['status'] == 'cancelled'
    assert 'distance_to_goal_m' not in status.values


def test_a_route_through_a_known_obstacle_is_driven_with_a_warning():
    shared = dataclasses.replace(PATH_SHARED, obstacles_x=(1.0,), obstacles_y=(0.5,),
                                 obstacles_radius=(0.2,))
    driver = Driver(NmpcController.from_shared(NmpcConfig(), shared), shared)
    driver.pose = np.zeros(3)
    driver.loop.on_path(ROUTE, 'odom')
    driver.step()
    status = driver.loop.status()
    assert status.level == WARN and 'runs through obstacle(s) [0]' in status.message


def test_the_mean_step_time_and_a_hybrid_s_modes_reach_the_status():
    shared = SharedConfig(obstacles_x=(-2.0,), obstacles_y=(0.0,), obstacles_radius=(0.3,))
    hybrid = Driver(HybridController.from_shared(HybridConfig(), shared,
                                                 NmpcConfig(max_obstacles=1), DflConfig()),
                    shared)
    steps = [hybrid.step() for _ in range(5)]
    values = hybrid.loop.status().values
    mean = np.mean([tick.info.solve_time for tick in steps]) * 1e3
    assert values['solve_time_ms_mean'] == pytest.approx(mean, abs=1e-4)
    assert values['solve_time_ms_max'] >= values['solve_time_ms_mean'] > 0.0
    assert values['mode'] == 'dfl' and values['mode_since_s'] == START
    assert values['mode_switches'] == 0 and values['time_dfl_s'] == pytest.approx(5 * DT)
    dfl = Driver(DflController.from_shared(DflConfig(), SHARED))
    dfl.step()
    assert 'mode' not in dfl.loop.status().values

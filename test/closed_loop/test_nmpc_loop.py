"""The NMPC in the loop of the nodes: tracking, obstacles on the path, faults, control rates."""

import numpy as np
from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.app.system import node_values, simulation
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.avoidance import backoff_slack
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.loop.control_loop import ControlLoopConfig
from p3at_nmpc.loop.simulation import Simulation
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.plant import PlantConfig
from p3at_nmpc.trajectory import make_trajectory
import pytest

VM = NmpcConfig(codegen=False)
NO_OBSTACLES = {'obstacles_x': (), 'obstacles_y': (), 'obstacles_radius': ()}
#: The shipped obstacle moved out of the way: the avoidance tests place their own.
AWAY = {'obstacles_x': (10.0,), 'obstacles_y': (10.0,), 'obstacles_radius': (0.3,)}
BACKOFF = backoff_slack(0.1)  # the slack that a 10 % back-off absorbs: 0.174


def run(shared: SharedConfig, config: NmpcConfig = VM, duration: float = 40.0,
        loop: ControlLoopConfig = ControlLoopConfig()):
    controller = NmpcController.from_shared(config, shared)
    return Simulation(shared, controller, duration=duration, loop_config=loop).run()


def assert_bounds_hold(result, shared: SharedConfig):
    assert result.u[:, 0].min() >= shared.v_min and result.u[:, 0].max() <= shared.v_max
    assert np.abs(result.u[:, 1]).max() <= shared.w_max


@pytest.mark.parametrize('kind, bound', [('circle', 0.03), ('figure_eight', 0.03)])
def test_closed_loop_tracks_the_reference(kind, bound):
    # Table I actuator noise, 0.3 m / 0.2 rad initial offset: RMS over t >= 10 s below
    # 3 cm (measured over seeds 1-3: circle 1.2-1.4 cm, figure-eight 2.1-2.2 cm).
    shared = SharedConfig(trajectory_kind=kind, **NO_OBSTACLES,
                          **({} if kind == 'circle' else {'initial_pose': (0.3, 0.0, 0.985)}))
    result = run(shared)
    error = result.tracking_error()
    assert np.sqrt(np.mean(error[result.after(10.0)] ** 2)) < bound
    assert error[0] > 0.25  # it did converge from the offset
    assert set(result.status) == {'ok'}
    assert_bounds_hold(result, shared)


def passes_obstacle(result, shared: SharedConfig, settled: float,
                    zero_slack: bool = True, braking: float = 0.0) -> None:
    """
    Check that the robot went round the obstacle at (-2, 0), never inside it, moving.

    The reference meets the obstacle at t = 12.6 s (and again one lap, 25.1 s, later);
    between the two passes the error must settle below ``settled`` [m].
    """
    assert result.collisions == 0
    assert result.clearance.min() > 0.0  # every integration sub-step, not only the nodes
    if zero_slack:
        assert np.all(result.max_slack < 1e-6)
    assert 'infeasible' not in result.status  # the check never trips
    passing = result.after(10.0) & (result.t < 16.0)
    slow = passing & (result.u[:, 0] < 0.2)
    assert slow.sum() * shared.dt <= braking  # no stop in front of it (or one this short)
    between = result.after(20.0) & (result.t < 30.0)
    assert result.tracking_error()[between].max() < settled  # back on the circle beyond it
    assert_bounds_hold(result, shared)


def test_default_horizon_passes_an_obstacle_on_the_path():
    # The default scenario: circle of radius 2 m at 0.5 m/s, obstacle r 0.3 at (-2, 0).
    shared = SharedConfig()
    result = run(shared, NmpcConfig())  # default horizon 5 s at 0.25, compiled
    passes_obstacle(result, shared, settled=0.06)
    assert result.clearance.min() > 0.02  # (19) keeps r_o (1 + eps) = 0.33 at the nodes


def test_default_horizon_passes_without_commitment_too():
    shared = SharedConfig()
    passes_obstacle(run(shared, NmpcConfig(codegen=False, commit_margin=0.0)), shared,
                    settled=0.06)


def test_paper_short_horizon_passes_with_commitment():
    # The paper's simulation: T_H = 1 s at 0.1 s (N = 10).
    shared = SharedConfig()
    short = NmpcConfig(codegen=False, horizon_steps=10, horizon_dt=0.1)
    # A 1 s horizon also tracks worse in free space (docs/background.md).  With the loop's
    # latency it brakes in front of the obstacle for about 2 s and turns before the committed
    # warm start takes it round (measured 2.1 s below 0.2 m/s), and some real-time
    # iterations take a slack while the plan turns (beyond the avoidance lookahead).
    # Lagging over 1 m while it brakes, it would trip the tracking stop: off, to see the pass.
    free = ControlLoopConfig(tracking_error_stop=0.0)
    passes_obstacle(run(shared, short, loop=free), shared, settled=0.35, zero_slack=False,
                    braking=3.0)


def test_paper_short_horizon_stalls_without_commitment():
    # What the commitment is for: without it the RTI brakes in front of the obstacle.
    shared = SharedConfig()
    short = NmpcConfig(codegen=False, horizon_steps=10, horizon_dt=0.1, commit_margin=0.0)
    result = run(shared, short)
    stopped = result.after(10.0) & (result.t < 30.0) & (result.u[:, 0] < 0.02)
    assert stopped.sum() * shared.dt > 5.0  # stands still for seconds
    assert result.collisions == 0


def test_obstacles_change_at_run_time_without_rebuilding():
    shared = SharedConfig(**NO_OBSTACLES)
    controller = NmpcController.from_shared(VM, shared)
    function = controller._rti.function
    sim = Simulation(shared, controller, duration=30.0)
    obstacle = Obstacle(-2.0, 0.0, 0.3, 0.1)

    def on_step(k, s):
        if k == 50:
            s.set_obstacles((obstacle,))

    result = sim.run(on_step)
    assert controller._rti.function is function
    assert result.collisions == 0 and result.clearance.min() > 0.0
    with pytest.raises(ValueError, match='max_obstacles'):
        controller.set_obstacles([obstacle] * 5)


def index(result, k: int, dt: float) -> int:
    """Return the row of ``result`` that holds the simulation's sample ``k`` (at ``k dt``)."""
    return k - int(round(result.start / dt))


def place(obstacles, k: int):
    """Return an ``on_step`` that gives plant and controller ``obstacles(state)`` at step k."""
    def on_step(step, s):
        if step == k:
            s.set_obstacles(tuple(obstacles(s.plant.state)))
    return on_step


def ring(state, radius: float = 0.8, distance: float = 1.0):
    """Four overlapping obstacles round the robot, 0.12 m beyond their back-off."""
    x, y, theta = state
    return [Obstacle(x + distance * np.cos(a), y + distance * np.sin(a), radius, 0.1)
            for a in theta + np.arange(4) * np.pi / 2]


@pytest.mark.parametrize('seed', [1, 2])
def test_boxed_in_the_robot_stops_outside_every_obstacle(seed):
    # Four overlapping obstacles appear round the robot at t = 3 s: avoidance is infeasible
    # for the RTI (without the check its plan runs through the ring with a slack of about
    # 0.55 and the robot drives 0.19 m deep into an obstacle).
    shared = SharedConfig(seed=seed, **AWAY)
    controller = NmpcController.from_shared(NmpcConfig(), shared)
    k = 30
    result = Simulation(shared, controller, duration=8.0).run(place(ring, k))
    i = index(result, k, shared.dt)
    assert result.collisions == 0
    # Every integration sub-step of the plant stays outside, the back-off still between.
    assert result.clearance[i:].min() > 0.1 * 0.8
    assert set(result.status[i:]) == {'infeasible'}  # from the first step on
    assert np.all(result.u[i:] == 0.0)
    assert np.hypot(*(result.x_true[-1, :2] - result.x_true[i + 1, :2])) < 1e-9
    assert np.all(result.max_slack[i:] > BACKOFF)  # it is the slack that says so
    blocked = controller.blocked
    assert blocked is not None and blocked.slack > blocked.backoff == pytest.approx(BACKOFF)
    assert 'slack' in blocked.describe() and blocked.ahead <= 0.5 + 1e-9  # the lookahead
    # The obstacles go: the plan needs no slack and the robot drives on.
    controller.set_obstacles(())
    u, info = controller.compute(result.x_true[-1], result.t[-1] + shared.dt)
    assert info.status == 'ok' and u[0] > 0.1 and controller.blocked is None


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_an_obstacle_on_the_robot_lets_it_drive_out(seed):
    # The robot is inside already: the slack is its way out, so the check must not stop it.
    shared = SharedConfig(seed=seed, **AWAY)
    controller = NmpcController.from_shared(NmpcConfig(), shared)
    k = 30
    result = Simulation(shared, controller, duration=6.0).run(
        place(lambda state: [Obstacle(state[0], state[1], 0.8, 0.1)], k))
    i = index(result, k, shared.dt)
    assert 'infeasible' not in result.status
    assert result.max_slack[i] > BACKOFF  # the slack absorbed a violation beyond the back-off
    out = np.flatnonzero(result.clearance[i:] > 0.08)  # outside the inflated obstacle
    assert len(out) and result.t[i + out[0]] - result.t[i] < 1.5
    assert result.clearance[i + out[0]:].min() > 0.0  # and it stays out


def test_an_obstacle_appearing_ahead_does_not_stop_the_robot():
    # An obstacle appears on the path 2 s ahead: the warm start runs through it, so the first
    # solutions take a slack beyond the back-off until the RTI has pushed the plan round.
    # The relaxed part of the plan is seconds ahead: the robot drives on and passes.
    shared = SharedConfig(**AWAY)
    k = 30
    r = make_trajectory(shared)(k * shared.dt + 2.0)
    obstacle = [Obstacle(float(r.x), float(r.y), 0.5, 0.1)]
    controller = NmpcController.from_shared(NmpcConfig(), shared)
    result = Simulation(shared, controller, duration=15.0).run(place(lambda state: obstacle, k))
    i = index(result, k, shared.dt)
    assert result.max_slack[i] > BACKOFF  # the check is exercised
    assert 'infeasible' not in result.status
    assert result.collisions == 0 and result.clearance.min() > 0.0
    travelled = np.hypot(*np.diff(result.x_true[i:i + 60, :2], axis=0).T).sum()
    assert travelled > 2.5  # 6 s at the reference's 0.5 m/s: no stop in front of it
    assert result.tracking_error()[-20:].max() < 0.1  # and back on the reference beyond it


def test_the_reference_waits_while_the_robot_is_boxed_in():
    # Boxed in for 3 s, then the obstacles go.  The loop's trajectory clock stands still
    # while the controller stops the robot, so it resumes at the reference speed where it
    # stopped (a reference that ran on would be 1.4 m ahead, and it would sprint).
    shared = SharedConfig(**AWAY)

    def on_step(k, s):
        place(ring, 30)(k, s)
        if k == 60:
            s.set_obstacles(())

    sim = Simulation(shared, NmpcController.from_shared(NmpcConfig(), shared), duration=12.0)
    held = sim.run(on_step)
    clock = held.t + held.start  # the simulation's time: sample k at k dt
    boxed = (clock > 3.1) & (clock < 6.0)
    assert set(np.array(held.status)[boxed]) == {'infeasible'}
    travelled = np.hypot(*(held.reference[boxed][-1, :2] - held.reference[boxed][0, :2]))
    assert travelled < 0.06  # it waits
    assert sim.loop.clock.held > 2.5
    after = clock > 6.3
    assert held.u[after, 0].max() < 0.7 and held.tracking_error()[after].max() < 0.1
    assert abs(held.u[after][10:30, 0].mean() - 0.5) < 0.03


@pytest.mark.parametrize('fault, scale, stops', [('slipping', (0.7, 0.7), False),
                                                 ('failing', (0.2, 1.0), True)])
def test_an_actuator_fault_beyond_compensation_stops_the_loop(fault, scale, stops):
    # The drive gives 0.2 x the commanded v (top speed 0.4 m/s, below vr): the NMPC falls
    # 1.3-1.5 m behind, cutting inside the circle.  The loop stops once the error has stayed
    # above tracking_error_stop (1 m) for tracking_error_time (3 s), holds the robot for that
    # time again, then resumes from the reference point nearest the robot -- and, the fault
    # persisting, stops again.  Slipping wheels (0.7 x) leave a steady 0.2 m lag: tracking,
    # no warning.
    shared = SharedConfig(**AWAY)
    config = ControlLoopConfig()
    sim = Simulation(shared, NmpcController.from_shared(NmpcConfig(), shared), duration=25.0)
    loop = sim.loop
    k = 30

    def on_step(step, s):
        if step == k:
            s.plant.config = PlantConfig(actuator_scale=scale)

    result = sim.run(on_step)
    error = result.tracking_error()
    assert result.collisions == 0
    if not stops:
        assert error[result.after(8.0)].max() < 0.35
        assert loop.tracking.stops == 0 and not loop.tracking.warning
        return
    i = index(result, k, shared.dt)
    zero = np.all(result.u == 0.0, axis=1)
    stop = i + int(np.argmax(zero[i:]))
    after = result.t[stop] - result.t[i]
    assert 4.0 < after < 8.0  # measured 6.4 s
    over = error[i:stop] > config.tracking_error_stop
    assert over[-int(round(config.tracking_error_time / shared.dt)):].all()
    held = int(np.argmin(zero[stop:]))  # how long it stood
    assert held * shared.dt == pytest.approx(config.tracking_error_time, abs=0.25)
    np.testing.assert_array_equal(result.reference[stop + 2:stop + held],
                                  result.reference[stop + 1:stop + held - 1])  # it waited
    resumed = stop + held
    assert error[resumed + 1] < 0.5 * error[resumed - 1]  # from the nearest point
    assert loop.tracking.stops >= 2  # the fault persists: it stopped again


@pytest.mark.slow
@pytest.mark.parametrize('dt, solver', [(0.02, 'rti'), (0.05, 'rti'), (0.02, 'ipopt')])
def test_the_nmpc_passes_the_obstacle_at_any_control_rate(dt, solver):
    # O5 (docs/reliability.md): with (19) at the nodes only, at 50 Hz the plan waited out its
    # first 0.25 s interval at the obstacle's edge and jumped through it in the second, and
    # every new plan waited again: the robot stood 17.3 s (ipopt too).  With (19) at the
    # midpoints it passes at every rate, never in the back-off by more than a chord's sag.
    values = node_values([default_params_file()], 'ekf', 'nmpc', [f'dt={dt}', f'solver={solver}'])
    result = simulation('ekf', 'nmpc', values, 30.0).run()
    speed = np.hypot(*np.diff(result.x_true[:, :2], axis=0).T) / dt
    clearance = np.hypot(result.x_true[:, 0] + 2.0, result.x_true[:, 1]) - 0.3
    assert (speed < 0.05).sum() * dt < 0.5, 'stood still'
    assert result.collisions == 0 and clearance.min() > 0.02, clearance.min()
    assert {'ok'} == set(result.status)

"""Tests of the NMPC (23): the RTI against ipopt, the warm start, closed loops, failures."""

import numpy as np
from p3at_nmpc.app.nodes import default_params_file
from p3at_nmpc.app.sim_command import simulate
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.avoidance import AvoidanceCheck, backoff_slack
from p3at_nmpc.control.converged import ConvergedSolver
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.control.ocp import obstacle_slots, OcpSpec, TrackingOcp
from p3at_nmpc.control.rti import build_rti
from p3at_nmpc.control.warmstart import PlanShift, SideCommitment
from p3at_nmpc.interfaces import Controller
from p3at_nmpc.loop.simulation import Simulation
from p3at_nmpc.loop.supervision import SupervisedController
from p3at_nmpc.numerics.fastcall import BufferedFunction
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.plant import PlantConfig
from p3at_nmpc.trajectory import Circle, make_trajectory
import pytest

#: The paper's real-robot OCP (section IV.C) with two obstacle slots.
PAPER = OcpSpec(20, 0.25, 2, (10.0, 10.0, 0.01), (10.0, 10.0), 2e5, 2, 0.0, 2.0, 2.0)
VM = NmpcConfig(codegen=False)
NO_OBSTACLES = {'obstacles_x': (), 'obstacles_y': (), 'obstacles_radius': ()}


def scenario(spec: OcpSpec, obstacle_x: float, t: float = 10.0):
    """Parameters and a reference-based guess near the obstacle on the 2 m circle."""
    n = spec.horizon_steps
    r = Circle((0.0, 0.0), 2.0, 0.5)(t + spec.horizon_dt * np.arange(n + 1))
    x0 = np.array([r.x[0] + 0.05, r.y[0], r.theta[0] - 0.3])
    slots = obstacle_slots([Obstacle(obstacle_x, 0.0, 0.3, 0.1)], spec.max_obstacles)
    p = np.concatenate([x0, np.stack([r.x, r.y, r.theta, r.v, r.w], 1).ravel(),
                        slots.ravel()])
    X = np.stack([r.x, r.y, np.unwrap(r.theta)], 1)
    X[0] = x0
    U = np.stack([r.v, r.w], 1)[:-1]
    return p, np.concatenate([X.ravel(), U.ravel(), np.zeros(spec.max_obstacles)])


def iterate_rti(ocp: TrackingOcp, p: np.ndarray, w: np.ndarray, tol: float = 1e-10):
    """Full-step Gauss-Newton SQP: the RTI applied until its step vanishes."""
    rti = BufferedFunction(build_rti(ocp))
    for _ in range(500):
        rti.args[0][:] = np.concatenate([p, w])
        rti.run()
        step = np.abs(rti.res[0] - w).max()
        w = rti.res[0].copy()
        if step < tol:
            return w
    raise AssertionError(f'the RTI did not converge (last step {step:.3g})')


@pytest.mark.parametrize('v_max', [2.0, 0.45])
def test_rti_iterated_to_convergence_equals_ipopt(v_max):
    # The obstacle lies 0.15 m inside the circle, in the way; with v_max = 0.45 < vr the
    # speed bound is active too.
    spec = OcpSpec(**{**PAPER.__dict__, 'v_max': v_max})
    ocp = TrackingOcp(spec)
    p, guess = scenario(spec, -1.85)
    w_rti = iterate_rti(ocp, p, guess)
    w_ipopt, status, _ = ConvergedSolver(ocp, 'ipopt', tol=1e-12).solve(p, guess)
    assert status == 'ok'
    np.testing.assert_allclose(w_rti, w_ipopt, atol=1e-5, rtol=0)
    X = w_rti[:3 * 21].reshape(21, 3)
    U = w_rti[3 * 21:3 * 21 + 40].reshape(20, 2)
    S = w_rti[3 * 21 + 40:]
    F = ocp.F
    gaps = [np.abs(np.asarray(F(X[k], U[k])).ravel() - X[k + 1]).max() for k in range(20)]
    assert max(gaps) < 1e-9
    np.testing.assert_allclose(X[0], p[:3], atol=1e-12)
    assert U[:, 0].min() >= -1e-9 and U[:, 0].max() <= v_max + 1e-9
    assert np.abs(U[:, 1]).max() <= 2.0 + 1e-9
    assert S.min() >= -1e-12 and S.max() < 1e-9  # avoidance is feasible: no slack
    mid = np.array([np.asarray(ocp.F_mid(X[k], U[k])).ravel() for k in range(20)])
    margin = np.hypot(X[1:, 0] + 1.85, X[1:, 1]) - 0.33
    mid_margin = np.hypot(mid[:, 0] + 1.85, mid[:, 1]) - 0.33
    assert min(margin.min(), mid_margin.min()) > -1e-9  # (19) holds at nodes and midpoints
    assert min(margin.min(), mid_margin.min()) < 1e-7  # and is active: the test exercises it
    if v_max < 0.5:
        assert U[:, 0].max() > v_max - 1e-7  # the bound is active


def test_inactive_obstacle_slots_change_nothing():
    steps = {}
    for slots in (1, 3):
        ocp = TrackingOcp(OcpSpec(**{**PAPER.__dict__, 'max_obstacles': slots}))
        p, w = scenario(ocp.spec, -1.85)
        rti = BufferedFunction(build_rti(ocp))
        rti.args[0][:] = np.concatenate([p, w])
        rti.run()
        steps[slots] = rti.res[0].copy()
    n_xu = 3 * 21 + 40
    np.testing.assert_allclose(steps[1][:n_xu], steps[3][:n_xu], atol=1e-10)
    assert np.all(steps[3][n_xu + 1:] == 0.0)  # the unused slacks stay zero


def test_shift_interpolates_the_plan_in_time():
    h = 0.25
    shift = PlanShift(4, h)
    t = h * np.arange(5)
    X = np.column_stack([1.0 + 0.5 * t, -0.2 * t, 0.1 * t])  # uniform motion
    U = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    for tau in (0.1, 0.25, 0.6):
        Xs, Us = X.copy(), U.copy()
        shift(Xs, Us, tau)
        np.testing.assert_allclose(Xs, np.column_stack(
            [1.0 + 0.5 * (t + tau), -0.2 * (t + tau), 0.1 * (t + tau)]), atol=1e-12)
        # Each new interval averages the old zero-order hold over [tau + k h, tau + (k+1) h].
        start = tau + h * np.arange(4)
        fine = np.linspace(0.0, 1.0, 2001)[:-1] + 0.5 / 2000
        held = U[np.minimum(((start[:, None] + h * fine) / h).astype(int), 3), 0]
        np.testing.assert_allclose(Us[:, 0], held.mean(axis=1), atol=2e-3)


def test_commitment_moves_only_nodes_heading_into_the_obstacle():
    commit = SideCommitment(margin=0.2)
    commit.set_obstacles(np.array([[0.0, 0.0, 0.33, 1.0], [5.0, 5.0, 1.0, 0.0]]))
    X = np.array([[-2.0, 0.0, 0.0],     # node 0 is never moved
                  [-0.45, 0.01, 0.0],   # heading at the centre, 0.45 m off: committed
                  [0.0, 0.4, 0.0],      # beside it, heading past it: left alone
                  [2.0, 0.0, 0.0]])     # far: left alone
    before = X.copy()
    assert commit.apply(X) == 1
    np.testing.assert_array_equal(X[[0, 2, 3]], before[[0, 2, 3]])
    # On the circle of radius 0.33 + 0.2, at the same distance along the heading, on the
    # side of the centre its heading passes (the centre lies right: pass left, y > 0).
    assert np.hypot(*X[1, :2]) == pytest.approx(0.53)
    assert X[1, 0] == pytest.approx(-0.45)
    assert X[1, 1] > 0.0
    tangent = np.array([np.cos(X[1, 2]), np.sin(X[1, 2])])
    assert tangent @ X[1, :2] == pytest.approx(0.0, abs=1e-12)  # turned along the circle
    assert tangent[0] > 0.0  # still forward


def test_controller_satisfies_the_interface():
    controller = NmpcController.from_shared(VM, SharedConfig())
    assert isinstance(controller, Controller)
    u, info = controller.compute(np.array([2.3, 0.0, 1.77]), 0.0)
    assert u.shape == (2,) and np.all(np.isfinite(u))
    assert info.status == 'ok' and info.iterations == 1
    assert info.predicted.shape == (21, 3)
    np.testing.assert_allclose(info.reference, [2.0, 0.0, np.pi / 2, 0.5, 0.25], atol=1e-12)
    np.testing.assert_allclose(info.predicted[0], [2.3, 0.0, 1.77])


def test_compiled_rti_gives_the_vm_result():
    shared = SharedConfig()
    vm = NmpcController.from_shared(VM, shared)
    cg = NmpcController.from_shared(NmpcConfig(), shared)
    assert cg.backend == 'codegen' and vm.backend == 'vm'
    for k in range(5):
        u_vm, _ = vm.compute(np.array([2.3, 0.0, 1.77]), 0.1 * k)
        u_cg, _ = cg.compute(np.array([2.3, 0.0, 1.77]), 0.1 * k)
        np.testing.assert_allclose(u_cg, u_vm, atol=1e-12)


def run(shared: SharedConfig, config: NmpcConfig = VM, duration: float = 40.0):
    controller = NmpcController.from_shared(config, shared)
    return Simulation(shared, controller, duration=duration).run()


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


def passes_obstacle(result, shared: SharedConfig, settled: float) -> None:
    """
    Check that the robot went round the obstacle at (-2, 0), never inside it, moving.

    The reference meets the obstacle at t = 12.6 s (and again one lap, 25.1 s, later);
    between the two passes the error must settle below ``settled`` [m].
    """
    assert result.collisions == 0
    assert result.clearance.min() > 0.0  # every integration sub-step, not only the nodes
    assert np.all(result.max_slack < 1e-6)
    assert 'infeasible' not in result.status  # zero slack: the check never trips
    passing = result.after(10.0) & (result.t < 16.0)
    assert result.u[passing, 0].min() > 0.2  # no stop in front of it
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
    # A 1 s horizon also tracks worse in free space (notes/paper-reference.md).
    passes_obstacle(run(shared, short), shared, settled=0.35)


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
            s.controller.set_obstacles([obstacle])
            s.plant.set_obstacles((obstacle,))

    result = sim.run(on_step)
    assert controller._rti.function is function
    assert result.collisions == 0 and result.clearance.min() > 0.0
    with pytest.raises(ValueError, match='max_obstacles'):
        controller.set_obstacles([obstacle] * 5)


def test_injected_failure_follows_the_shifted_plan_then_stops():
    shared = SharedConfig(dt=0.1)
    controller = NmpcController.from_shared(NmpcConfig(codegen=False, max_fallback_steps=2),
                                            shared)
    x = np.array(shared.initial_pose)
    for k in range(10):
        u, info = controller.compute(x, 0.1 * k)
    plan_u = info.predicted, controller._U.copy()
    controller.inject_failure(3)
    outputs = [controller.compute(x, 1.0 + 0.1 * k) for k in range(4)]
    (u1, i1), (u2, i2), (u3, i3), (u4, i4) = outputs
    # The plan at t = 0.9 s, 0.25 s intervals: at 1.0 s the hold of [0.9, 1.15] blends U_0
    # and U_1 (0.6 / 0.4), at 1.1 s (0.2 / 0.8).
    U = plan_u[1]
    np.testing.assert_allclose(u1, 0.6 * U[0] + 0.4 * U[1], atol=1e-12)
    np.testing.assert_allclose(u2, 0.2 * U[0] + 0.8 * U[1], atol=1e-12)
    assert (i1.status, i1.fallback_steps) == ('nonfinite', 1)
    assert (i2.status, i2.fallback_steps) == ('nonfinite', 2)
    assert (i3.status, i3.fallback_steps) == ('nonfinite', 3)
    np.testing.assert_array_equal(u3, [0.0, 0.0])
    assert (i4.status, i4.fallback_steps) == ('ok', 0)
    assert np.all(np.isfinite(u4)) and u4[0] > 0.0
    for _, info in outputs:
        assert np.all(np.isfinite(info.predicted))


def test_bad_pose_gives_zero_velocity_not_nan():
    controller = NmpcController.from_shared(VM, SharedConfig())
    for pose, t in (([np.nan, 0.0, 0.0], 0.0), ([0.0, np.inf, 0.0], 0.0),
                    ([0.0, 0.0], 0.0), ([2.0, 0.0, 1.57], np.nan), ([0.0, -1.8e308, 0.0], 0.0),
                    ([2e6, 0.0, 0.0], 0.0), ([2.0, 0.0, 1.57], 1e12)):
        u, info = controller.compute(np.array(pose), t)
        np.testing.assert_array_equal(u, [0.0, 0.0])
        assert info.status == 'invalid_input'
    u, info = controller.compute(np.array([2.0, 0.0, 1.57]), 0.0)
    assert info.status == 'ok' and np.all(np.isfinite(u))


@pytest.mark.parametrize('solver', ['ipopt', 'fatrop'])
def test_converged_solvers_agree_with_the_iterated_rti(solver):
    shared = SharedConfig()
    converged = NmpcController.from_shared(NmpcConfig(solver=solver), shared)
    rti = NmpcController.from_shared(VM, shared)
    x = np.array([2.3, 0.0, 1.77])
    u_c, info = converged.compute(x, 0.0)
    assert info.status == 'ok' and info.iterations > 1
    for _ in range(30):  # the same sample, iterated: the RTI converges to the same solution
        u_r, _ = rti.compute(x, 0.0)
    np.testing.assert_allclose(u_r, u_c, atol=1e-5)


#: The shipped obstacle moved out of the way: the avoidance tests place their own.
AWAY = {'obstacles_x': (10.0,), 'obstacles_y': (10.0,), 'obstacles_radius': (0.3,)}
BACKOFF = backoff_slack(0.1)  # the slack that a 10 % back-off absorbs: 0.174


def place(obstacles, k: int):
    """Return an ``on_step`` that gives plant and controller ``obstacles(state)`` at step k."""
    def on_step(step, s):
        if step == k:
            placed = tuple(obstacles(s.plant.state))
            s.controller.set_obstacles(placed)
            s.plant.set_obstacles(placed)
    return on_step


def ring(state, radius: float = 0.8, distance: float = 1.0):
    """Four overlapping obstacles round the robot, 0.12 m beyond their back-off."""
    x, y, theta = state
    return [Obstacle(x + distance * np.cos(a), y + distance * np.sin(a), radius, 0.1)
            for a in theta + np.arange(4) * np.pi / 2]


def test_backoff_slack_is_where_the_plan_reaches_the_real_obstacle():
    assert BACKOFF == pytest.approx(0.1736, abs=1e-4)
    # (19) with S = S_bar keeps the nodes exactly on the real radius.
    o = Obstacle(0.0, 0.0, 0.8, 0.1)
    assert o.inflated_radius * np.sqrt(1.0 - BACKOFF) == pytest.approx(o.radius)


@pytest.mark.parametrize('seed', [1, 2])
def test_boxed_in_the_robot_stops_outside_every_obstacle(seed):
    # Four overlapping obstacles appear round the robot at t = 3 s: avoidance is infeasible
    # for the RTI (without the check its plan runs through the ring with a slack of about
    # 0.55 and the robot drives 0.19 m deep into an obstacle).
    shared = SharedConfig(seed=seed, **AWAY)
    controller = NmpcController.from_shared(NmpcConfig(), shared)
    k = 30
    result = Simulation(shared, controller, duration=8.0).run(place(ring, k))
    after = result.t >= result.t[k]
    assert result.collisions == 0
    # Every integration sub-step of the plant stays outside, the back-off still between.
    assert result.clearance[after].min() > 0.1 * 0.8
    assert set(result.status[k:]) == {'infeasible'}  # from the first sample on
    assert np.all(result.u[k:] == 0.0)
    assert np.hypot(*(result.x_true[-1, :2] - result.x_true[k, :2])) < 1e-9
    assert np.all(result.max_slack[k:] > BACKOFF)  # it is the slack that says so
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
    assert 'infeasible' not in result.status
    assert result.max_slack[k] > BACKOFF  # the slack absorbed a violation beyond the back-off
    out = np.flatnonzero(result.clearance[k:] > 0.08)  # outside the inflated obstacle
    assert len(out) and result.t[k + out[0]] - result.t[k] < 1.5
    assert result.clearance[k + out[0]:].min() > 0.0  # and it stays out


def test_an_obstacle_appearing_ahead_does_not_stop_the_robot():
    # An obstacle appears on the path 2 s ahead: the warm start runs through it, so the first
    # solutions take a slack beyond the back-off until the RTI has pushed the plan round.
    # The relaxed part of the plan is seconds ahead: the robot drives on and passes.
    shared = SharedConfig(**AWAY)
    k = 30
    r = make_trajectory(shared)(k * shared.dt + 2.0)
    obstacle = [Obstacle(float(r.x), float(r.y), 0.5, 0.1)]
    runs = {}
    for lookahead in (0.5, 5.0):
        controller = NmpcController.from_shared(
            NmpcConfig(avoidance_lookahead=lookahead), shared)
        runs[lookahead] = Simulation(shared, controller, duration=15.0).run(
            place(lambda state: obstacle, k))
    result = runs[0.5]
    assert result.max_slack[k] > BACKOFF  # the check is exercised
    assert 'infeasible' not in result.status
    assert result.collisions == 0 and result.clearance.min() > 0.0
    travelled = np.hypot(*np.diff(result.x_true[k:k + 60, :2], axis=0).T).sum()
    assert travelled > 2.5  # 6 s at the reference's 0.5 m/s: no stop in front of it
    assert result.tracking_error()[-20:].max() < 0.1  # and back on the reference beyond it
    # Checking the whole horizon instead would stop it, for nothing.
    assert 'infeasible' in runs[5.0].status


def test_the_check_stops_a_plan_going_deeper_not_one_driving_out():
    check = AvoidanceCheck(horizon_dt=0.25, lookahead=0.5)
    check.set_obstacles([Obstacle(0.0, 0.0, 0.8, 0.1)])  # inflated radius 0.88
    slack = np.array([0.5])

    def plan(x0, v):
        t = 0.25 * np.arange(21)
        X = np.column_stack([x0[0] + v * t * np.cos(x0[2]), x0[1] + v * t * np.sin(x0[2]),
                             np.full(21, x0[2])])
        return X, np.tile([v, 0.0], (20, 1))

    outside = np.array([-1.0, 0.0, 0.0])  # 0.12 m from the inflated radius, heading in
    assert check.blocked(outside, *plan(outside, 1.0), slack) is not None
    assert check.blocked(outside, *plan(outside, 1.0), np.array([0.17])) is None  # absorbed
    away = np.array([-1.0, 0.0, np.pi])
    assert check.blocked(away, *plan(away, 1.0), slack) is None
    far = np.array([-3.0, 0.0, 0.0])  # 2.12 m out at 1 m/s: it enters after 2 s, not 0.5 s
    assert check.blocked(far, *plan(far, 1.0), slack) is None
    inside = np.array([-0.3, 0.0, np.pi])  # 0.58 m deep, driving out
    assert check.blocked(inside, *plan(inside, 1.0), slack) is None
    deeper = np.array([-0.3, 0.0, 0.0])  # driving towards the centre
    blocked = check.blocked(deeper, *plan(deeper, 1.0), slack)
    assert blocked is not None and blocked.index == 0 and blocked.ahead == pytest.approx(1 / 32)


def test_the_reference_waits_while_the_robot_is_boxed_in():
    # Boxed in for 3 s, then the obstacles go.  The trajectory clock of the supervised loop
    # (the nodes' loop) stands still while the controller stops the robot, so it resumes at
    # the reference speed; the bare controller's reference ran 1.4 m on and it sprints.
    shared = SharedConfig(**AWAY)
    config = NmpcConfig()
    results = {}
    for supervised in (False, True):
        controller = NmpcController.from_shared(config, shared)
        loop = SupervisedController(controller, config) if supervised else controller

        def on_step(k, s):
            place(ring, 30)(k, s)
            if k == 60:
                s.controller.set_obstacles(())
                s.plant.set_obstacles(())

        results[supervised] = Simulation(shared, loop, duration=12.0).run(on_step)
    held, bare = results[True], results[False]
    assert set(held.status[30:60]) == set(bare.status[30:60]) == {'infeasible'}
    np.testing.assert_array_equal(held.reference[31:60], held.reference[30:59])  # it waits
    assert np.hypot(*(bare.reference[59, :2] - bare.reference[30, :2])) > 1.0
    # It closes the 3 cm the stop left in one sample (at most 0.65 m/s), then runs at vr.
    assert held.u[60:, 0].max() < 0.7 and held.tracking_error()[60:].max() < 0.1
    assert abs(held.u[61:80, 0].mean() - 0.5) < 0.03
    assert bare.u[60:, 0].max() > 1.5  # the sprint the clock avoids


@pytest.mark.parametrize('fault, scale, stops', [('slipping', (0.7, 0.7), False),
                                                 ('failing', (0.2, 1.0), True)])
def test_an_actuator_fault_beyond_compensation_stops_the_loop(fault, scale, stops):
    # The drive gives 0.2 x the commanded v (top speed 0.4 m/s, below vr): the NMPC falls
    # 1.3-1.5 m behind, cutting inside the circle.  The loop stops once the error has stayed
    # above tracking_error_stop (1 m) for tracking_error_time (3 s), and the clock stands
    # still.  Slipping wheels (0.7 x) leave a steady 0.2 m lag: tracking, no warning.
    shared = SharedConfig(**AWAY)
    config = NmpcConfig()
    loop = SupervisedController(NmpcController.from_shared(config, shared), config)
    k = 30

    def on_step(step, s):
        if step == k:
            s.plant.config = PlantConfig(actuator_scale=scale)

    result = Simulation(shared, loop, duration=15.0).run(on_step)
    error = result.tracking_error()
    assert result.collisions == 0
    if not stops:
        assert error[result.after(8.0)].max() < 0.35
        assert not loop.tracking.stopped and not loop.tracking.warning
        return
    zero = np.all(result.u == 0.0, axis=1)
    stop = k + int(np.argmax(zero[k:]))
    assert zero[stop:].all()  # it stays stopped
    after = result.t[stop] - result.t[k]
    assert 4.0 < after < 8.0  # measured 6.4 s
    over = error[k:stop] > config.tracking_error_stop
    assert over[-int(round(config.tracking_error_time / shared.dt)):].all()
    assert loop.tracking.stopped and 'stopped' in loop.tracking.describe()
    np.testing.assert_array_equal(result.reference[stop + 1:], result.reference[stop:-1])
    # Switching the stop off lets it drive on.
    loop.update_config(NmpcConfig(tracking_error_stop=0.0))
    u, _ = loop.compute(result.x_true[-1], result.t[-1] + shared.dt)
    assert u[0] > 0.5 and not loop.tracking.stopped


@pytest.mark.slow
@pytest.mark.parametrize('dt, solver', [(0.02, 'rti'), (0.05, 'rti'), (0.02, 'ipopt')])
def test_the_nmpc_passes_the_obstacle_at_any_control_rate(dt, solver):
    # O5 (docs/reliability.md): with (19) at the nodes only, at 50 Hz the plan waited out its
    # first 0.25 s interval at the obstacle's edge and jumped through it in the second, and
    # every new plan waited again: the robot stood 17.3 s (ipopt too).  With (19) at the
    # midpoints it passes at every rate, never in the back-off by more than a chord's sag.
    result = simulate('ekf', 'nmpc', default_params_file(), [f'dt={dt}', f'solver={solver}'],
                      30.0).run()
    speed = np.hypot(*np.diff(result.x_true[:, :2], axis=0).T) / dt
    clearance = np.hypot(result.x_true[:, 0] + 2.0, result.x_true[:, 1]) - 0.3
    assert (speed < 0.05).sum() * dt < 0.5, 'stood still'
    assert result.collisions == 0 and clearance.min() > 0.02, clearance.min()
    assert {'ok'} == set(result.status)

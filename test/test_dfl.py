"""Tests of the DFL law (24) and its obstacle detour (Fig. 2)."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.interfaces import Controller
from p3at_nmpc.loop.simulation import Simulation, TrueState
from p3at_nmpc.loop.supervision import SupervisedController
from p3at_nmpc.obstacles import Obstacle, plan_detour
from p3at_nmpc.trajectory import Circle
import pytest

NO_OBSTACLES = {'obstacles_x': (), 'obstacles_y': (), 'obstacles_radius': ()}
CIRCLE = Circle((0.0, 0.0), 2.0, 0.5)
OBSTACLE = Obstacle(-2.0, 0.0, 0.3, 0.1)  # on the circle, met at t = 4 pi s


def positions(times):
    r = CIRCLE(times)
    return np.stack([r.x, r.y], axis=-1)


def run(shared: SharedConfig, duration: float = 40.0, config: DflConfig = DflConfig()):
    return Simulation(shared, DflController.from_shared(config, shared),
                      duration=duration).run()


def test_controller_satisfies_the_interface_and_starts_at_vr():
    controller = DflController.from_shared(DflConfig(), SharedConfig())
    assert isinstance(controller, Controller)
    u, info = controller.compute(np.array([2.3, 0.0, 1.77]), 0.0)
    assert u[0] == pytest.approx(0.5)  # xi(0) = vr(0)
    assert info.status == 'ok' and not info.active_detour
    np.testing.assert_allclose(info.reference, [2.0, 0.0, np.pi / 2, 0.5, 0.25], atol=1e-12)


@pytest.mark.parametrize('kind', ['circle', 'figure_eight'])
def test_converges_from_an_initial_offset(kind):
    # 0.3 m and 0.2 rad off, Table I actuator noise: RMS over t >= 10 s below 3 cm
    # (measured 1.6-2.4 cm over seeds 1-3).
    pose = (2.3, 0.0, 1.7708) if kind == 'circle' else (0.3, 0.0, 0.985)
    shared = SharedConfig(trajectory_kind=kind, initial_pose=pose, **NO_OBSTACLES)
    result = run(shared)
    error = result.tracking_error()
    assert error[0] > 0.25
    assert np.sqrt(np.mean(error[result.after(10.0)] ** 2)) < 0.03
    assert result.u[:, 0].min() >= 0.0 and result.u[:, 0].max() <= 2.0
    assert np.abs(result.u[:, 1]).max() <= 2.0


@pytest.mark.parametrize('dt, seed, tolerance', [(0.1, 1, 0.05), (0.1, 2, 0.05),
                                                 (0.1, 3, 0.05), (0.25, 1, 0.1)])
def test_detour_keeps_clearance_d1_minus_tolerance(dt, seed, tolerance):
    # Obstacle r 0.3 at (-2, 0) on the circle; d1 = 0.2.  The lightly damped law (damping
    # ratio 0.29) undershoots the detour circle: by at most 0.05 m at dt 0.1 (measured
    # 0.013 m over seeds 1-8) and 0.1 m at dt 0.25 (measured 0.058 m).
    shared = SharedConfig(dt=dt, seed=seed)
    result = run(shared)
    assert result.collisions == 0
    assert result.clearance.min() >= DflConfig().detour_d1 - tolerance
    assert result.tracking_error()[(result.t > 20.0) & (result.t < 30.0)].max() < 0.1


def test_without_the_detour_the_robot_hits_the_obstacle():
    # The detour is what keeps it off: the same run with d1 = 0 and a thin annulus cuts in.
    shared = SharedConfig()
    result = run(shared, config=DflConfig(detour_d1=0.0, detour_d2=0.01))
    assert result.clearance.min() < 0.05


def test_detour_runs_from_p1_to_p2_outside_the_circle_r_o_plus_d1():
    d1, d2 = 0.2, 0.5
    t_in = 4 * np.pi - 0.5
    detour = plan_detour(positions, OBSTACLE, t_in, d1, d2)
    r_outer = 0.3 + d1 + d2
    # p1 and p2 are where the nominal crosses the outer circle, symmetric about t = 4 pi.
    assert np.hypot(*(positions(np.array([detour.t1]))[0] - OBSTACLE.center)) == \
        pytest.approx(r_outer, abs=1e-9)
    assert detour.t1 + detour.t2 == pytest.approx(8 * np.pi, abs=1e-6)
    for t_end in (detour.t1, detour.t2):
        p, v, _ = detour.point(t_end)
        r = CIRCLE(t_end)
        np.testing.assert_allclose(p, [r.x, r.y], atol=1e-8)  # leaves and rejoins ...
        np.testing.assert_allclose(v, [r.dx, r.dy], atol=1e-4)  # ... without a kick
    times = np.linspace(detour.t1, detour.t2, 2001)
    points = np.array([detour.point(t)[0] for t in times])
    rho = np.hypot(*(points - OBSTACLE.center).T)
    assert rho.min() >= 0.3 + d1 - 1e-12
    assert rho.min() < 0.3 + d1 + 1e-9  # it does follow the circle r_o + d1
    # Through the centre heading -y: passes on the right of travel, the -x side.
    assert points[:, 0].min() < -2.0 - 0.49


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 1.0))
def test_detour_derivatives_are_consistent(s):
    detour = plan_detour(positions, OBSTACLE, 4 * np.pi, 0.2, 0.5)
    t = detour.t1 + s * (detour.t2 - detour.t1)
    h = 1e-5
    t = min(max(t, detour.t1 + h), detour.t2 - h)
    (p_minus, v_minus, a_minus), (_, v, a), (p_plus, v_plus, a_plus) = (
        detour.point(t - h), detour.point(t), detour.point(t + h))
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, atol=1e-5)
    # The acceleration is piecewise smooth (it jumps where a ramp meets the circle): the
    # difference quotient of the velocity lies between its values on either side.
    quotient = (v_plus - v_minus) / (2 * h)
    sides = np.stack([a_minus, a, a_plus])
    assert np.all(quotient >= sides.min(axis=0) - 1e-3)
    assert np.all(quotient <= sides.max(axis=0) + 1e-3)


def test_no_detour_for_an_obstacle_the_reference_misses():
    far = Obstacle(-2.8, 0.0, 0.3, 0.1)  # 0.8 m outside the circle: clear by d1 = 0.2
    assert plan_detour(positions, far, 2 * np.pi, 0.2, 0.5) is None
    controller = DflController(DflConfig(), CIRCLE, [far])
    for k in range(400):
        _, info = controller.compute(np.array(positions(np.array([0.1 * k]))[0].tolist() +
                                              [0.0]), 0.1 * k)
        assert not info.active_detour


def test_detour_is_active_only_inside_the_outer_circle():
    controller = DflController(DflConfig(), CIRCLE, [OBSTACLE])
    flags = []
    for k in range(250):
        t = 0.1 * k
        r = CIRCLE(t)
        _, info = controller.compute(np.array([r.x, r.y, r.theta]), t)
        flags.append(info.active_detour)
        np.testing.assert_allclose(info.reference[:2], [r.x, r.y])  # always the nominal
    inside = np.hypot(*(positions(0.1 * np.arange(250)) - OBSTACLE.center).T) < 1.0
    np.testing.assert_array_equal(np.array(flags)[1:-1], inside[1:-1])


@settings(max_examples=60, deadline=None)
@given(st.floats(-20, 20), st.floats(-20, 20), st.floats(-10, 10), st.floats(0, 200),
       st.floats(0.01, 5.0))
def test_outputs_stay_finite_and_bounded(x, y, theta, t, gap):
    controller = DflController(DflConfig(), CIRCLE, [OBSTACLE], limits=(0.0, 1.5, 1.0))
    for k in range(3):
        u, _ = controller.compute(np.array([x, y, theta]), t + k * gap)
        assert np.all(np.isfinite(u))
        assert DflConfig().xi_min <= u[0] <= 1.5
        assert abs(u[1]) <= 1.0


def test_bad_pose_gives_zero_velocity():
    controller = DflController(DflConfig(), CIRCLE)
    for pose, t in (([np.nan, 0.0, 0.0], 0.0), ([0.0, 0.0, np.inf], 1.0),
                    ([1.0, 2.0], 0.0), ([2.0, 0.0, 1.57], np.nan), ([3.5, -1.8e308, 0.0], 0.0),
                    ([0.0, 2e6, 0.0], 0.0)):
        u, info = controller.compute(np.array(pose), t)
        np.testing.assert_array_equal(u, [0.0, 0.0])
        assert info.status == 'invalid_input'


class Dropout(TrueState):
    """The true state, except NaN (no estimate) from ``start`` for ``length`` seconds."""

    def __init__(self, plant, start: float = 5.0, length: float = 2.0) -> None:
        super().__init__(plant)
        self.window = (start, start + length)

    def estimate(self):
        x, P = super().estimate()
        if self.window[0] <= self.plant.t < self.window[1]:
            x = np.full(3, np.nan)
        return x, P


def test_the_reference_waits_while_there_is_no_estimate():
    # No estimate for 2 s: the DFL answers zero velocity (invalid_input).  The supervised
    # loop's trajectory clock stands still meanwhile, so the robot resumes at the reference
    # speed; the bare controller's reference ran 1 m on and it sprints after it.
    shared = SharedConfig(**NO_OBSTACLES)
    config = DflConfig()
    results = {}
    for supervised in (False, True):
        controller = DflController.from_shared(config, shared)
        loop = SupervisedController(controller, config) if supervised else controller
        results[supervised] = Simulation(shared, loop, Dropout, duration=15.0).run()
    held, bare = results[True], results[False]
    gap = np.isnan(held.x_hat[:, 0])
    assert gap.sum() == 20 and set(np.array(held.status)[gap]) == {'invalid_input'}
    assert np.all(held.u[gap] == 0.0) and np.all(bare.u[gap] == 0.0)
    after = held.t > held.t[gap][-1]
    assert held.tracking_error()[after].max() < 0.1  # it continues where it stopped
    assert held.u[after, 0].max() < 0.6
    assert bare.tracking_error()[after].max() > 0.9 and bare.u[after, 0].max() > 1.0

"""The NMPC controller (nmpc.py): its interface, its back-ends, failures and bad input."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.interfaces import Controller
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.trajectory import Waypoints
import pytest

VM = NmpcConfig(codegen=False)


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


def _plan_past(obstacle):
    """Return the plan (and its last info) of 5 samples on a straight line past ``obstacle``."""
    shared = SharedConfig(obstacles_x=(), obstacles_y=(), obstacles_radius=())
    controller = NmpcController.from_shared(NmpcConfig(), shared)
    controller.set_trajectory(Waypoints([0.0, 2.0, 4.0, 6.0], [0.0] * 4, 0.5, closed=False))
    controller.set_obstacles([obstacle])
    for k in range(5):
        _, info = controller.compute(np.array([0.05 * k, 0.0, 0.0]), 0.1 * k)
    return info.predicted, info, controller.ocp.spec.horizon_dt


def test_a_moving_obstacle_is_avoided_where_it_will_be_not_where_it_is():
    # At (2, -3) now, 0.75 m/s in +y: at (2, 0), on the reference, when the robot gets there.
    crossing = Obstacle(2.0, -3.0, 0.3, 0.1, vx=0.0, vy=0.75)
    plan, info, h = _plan_past(crossing)
    times = h * np.arange(len(plan))
    centres = np.column_stack([np.full(len(plan), 2.0), -3.0 + 0.75 * times])
    gaps = np.hypot(*(plan[:, :2] - centres).T) - crossing.inflated_radius
    standing, _, _ = _plan_past(Obstacle(2.0, -3.0, 0.3, 0.1))
    detour = np.hypot(*(plan[:, :2] - standing[:, :2]).T).max()
    print(f'\nleast gap of the plan to the moving obstacle {gaps.min():.3f} m; the plan '
          f'differs from the one past it standing by up to {detour:.3f} m')
    assert gaps.min() > -0.01 and info.max_slack < 1e-3
    assert detour > 0.1  # it reacted to where the obstacle will be
    assert np.abs(standing[:, 1]).max() < 0.02  # standing where it is, it is no matter


def test_a_warm_start_is_where_the_next_iteration_starts():
    shared = SharedConfig(obstacles_x=(), obstacles_y=(), obstacles_radius=())
    controller = NmpcController.from_shared(NmpcConfig(), shared)
    pose = np.array(shared.initial_pose)
    u, info = controller.compute(pose, 0.0)
    for _ in range(30):  # iterated from its own predicted poses, at one sample
        controller.warm_start(info.predicted, np.tile(u, (20, 1)), 0.0)
        u, info = controller.compute(pose, 0.0)
    plan, first = info.predicted, u  # near the solution of this sample's OCP
    controller.reset()
    cold, _ = controller.compute(pose, 0.0)
    controller.reset()
    controller.warm_start(plan, np.tile(first, (20, 1)), 0.0)
    warm, _ = controller.compute(pose, 0.0)
    assert np.abs(warm - first).max() < np.abs(cold - first).max()
    with pytest.raises(ValueError, match=r'X \(21, 3\) and U \(20, 2\)'):
        controller.warm_start(plan[:5], np.zeros((20, 2)), 0.0)
    with pytest.raises(ValueError, match='finite'):
        controller.warm_start(np.full((21, 3), np.nan), np.zeros((20, 2)), 0.0)

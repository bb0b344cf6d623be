"""The DFL law (24) alone: its interface, its bounds, bad input, the compensator state."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.interfaces import Controller
from p3at_nmpc.model import rk4_np
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.trajectory import Circle
import pytest

CIRCLE = Circle((0.0, 0.0), 2.0, 0.5)
OBSTACLE = Obstacle(-2.0, 0.0, 0.3, 0.1)  # on the circle, met at t = 4 pi s


def test_controller_satisfies_the_interface_and_starts_at_vr():
    controller = DflController.from_shared(DflConfig(), SharedConfig())
    assert isinstance(controller, Controller)
    u, info = controller.compute(np.array([2.3, 0.0, 1.77]), 0.0)
    assert u[0] == pytest.approx(0.5)  # xi(0) = vr(0)
    assert info.status == 'ok' and not info.active_detour
    np.testing.assert_allclose(info.reference, [2.0, 0.0, np.pi / 2, 0.5, 0.25], atol=1e-12)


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


def test_the_compensator_follows_the_command_really_sent():
    controller = DflController(DflConfig(), CIRCLE)
    controller.compute(np.array([2.0, 0.0, np.pi / 2]), 0.0)
    controller.applied(np.array([0.0, 1.0]))
    u, _ = controller.compute(np.array([2.0, 0.0, np.pi / 2]), 0.0)
    assert u[0] == pytest.approx(DflConfig().xi_min)  # xi was set to the 0 sent (guarded)


def test_predict_follows_the_unicycle_and_leaves_the_controller_as_it_was():
    controller = DflController(DflConfig(), CIRCLE)
    pose = np.array([2.3, 0.0, 1.77])
    controller.compute(pose, 0.0)
    poses, controls = controller.predict(pose, 0.1, 0.25, 20)
    assert poses.shape == (21, 3) and controls.shape == (20, 2)
    np.testing.assert_array_equal(poses[0], pose)
    np.testing.assert_allclose(poses[1], rk4_np(pose, controls[0], 0.25, 2))
    ref = CIRCLE(0.1 + 0.25 * 20)
    assert np.hypot(poses[-1, 0] - ref.x, poses[-1, 1] - ref.y) < 0.15  # from 0.3 m off
    twin = DflController(DflConfig(), CIRCLE)
    twin.compute(pose, 0.0)
    np.testing.assert_array_equal(controller.compute(pose, 0.1)[0], twin.compute(pose, 0.1)[0])


def test_take_over_continues_the_speed_sent_and_rejoins_the_reference_on_time():
    controller = DflController(DflConfig(), CIRCLE)
    controller.compute(np.array([2.0, 0.0, np.pi / 2]), 0.0)
    behind = CIRCLE(9.6)  # the robot 0.2 m of arc behind the reference at t = 10
    pose = np.array([behind.x, behind.y, behind.theta])
    controller.take_over(np.array([0.42, 0.1]), pose, 10.0, 2.0)
    u, _ = controller.compute(pose, 10.0)
    assert u[0] == pytest.approx(0.42)  # xi = the speed sent: no step
    target = controller.rejoin.point(10.0)
    np.testing.assert_allclose(target[0], pose[:2], atol=1e-12)  # it starts on the robot
    end = CIRCLE(12.0)
    np.testing.assert_allclose(controller.rejoin.point(12.0)[0], [end.x, end.y], atol=1e-12)
    controller.take_over(np.array([0.42, 0.1]), pose, 10.0, 0.0)
    assert controller.rejoin is None  # 0: the nominal at once

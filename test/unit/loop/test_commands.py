"""The controllers' latency compensation (p3at_nmpc.loop.commands)."""

import numpy as np
from p3at_nmpc.loop.commands import CommandHistory
from p3at_nmpc.model import rk4_np
import pytest

POSE = np.array([2.0, 0.0, 1.5707963267948966])


def test_a_pose_is_carried_under_the_command_in_effect():
    history = CommandHistory(0.5)
    history.record(10.0, [0.5, 0.25])
    predicted = history.predict(POSE, 10.02, 10.09)
    np.testing.assert_allclose(predicted, rk4_np(POSE, np.array([0.5, 0.25]), 0.07),
                               atol=1e-12)
    assert np.hypot(*(predicted - POSE)[:2]) == pytest.approx(0.035, abs=1e-4)


def test_each_command_is_held_until_the_next():
    history = CommandHistory(0.5)
    for t, u in ((10.0, [0.5, 0.0]), (10.1, [0.0, 1.0]), (10.2, [0.3, -0.5])):
        history.record(t, u)
    expected = rk4_np(POSE, np.array([0.5, 0.0]), 0.05)  # 10.05 .. 10.1
    expected = rk4_np(expected, np.array([0.0, 1.0]), 0.1)  # 10.1 .. 10.2
    expected = rk4_np(expected, np.array([0.3, -0.5]), 0.03)  # 10.2 .. 10.23
    np.testing.assert_allclose(history.predict(POSE, 10.05, 10.23), expected, atol=1e-12)


def test_before_its_first_command_the_robot_stands():
    history = CommandHistory(0.5)
    history.record(10.1, [0.5, 0.0])
    predicted = history.predict(POSE, 10.0, 10.15)  # standing until 10.1, then 0.05 s
    np.testing.assert_allclose(predicted, rk4_np(POSE, np.array([0.5, 0.0]), 0.05),
                               atol=1e-12)


@pytest.mark.parametrize('t_pose, t_now', [(10.2, 10.1), (9.0, 10.1), (10.1, 10.1)])
def test_a_stamp_ahead_or_beyond_the_horizon_is_taken_as_it_is(t_pose, t_now):
    history = CommandHistory(0.5)
    history.record(9.5, [0.5, 0.2])
    history.record(10.0, [0.5, 0.2])
    np.testing.assert_array_equal(history.predict(POSE, t_pose, t_now), POSE)


def test_old_commands_are_forgotten_and_a_clock_that_runs_back_starts_afresh():
    history = CommandHistory(0.5)
    for k in range(100):
        history.record(10.0 + 0.1 * k, [0.5, 0.0])
    assert len(history._times) <= 7  # 0.5 s of 0.1 s periods, and the one in effect then
    history.record(5.0, [0.0, 1.0])  # a simulated clock restarted
    assert list(history._times) == [5.0]
    np.testing.assert_allclose(history.predict(POSE, 5.0, 5.1),
                               rk4_np(POSE, np.array([0.0, 1.0]), 0.1), atol=1e-12)

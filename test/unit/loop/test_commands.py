"""The loops' command history (loop/commands.py): hold, watchdog, prediction and averages."""

import numpy as np
from p3at_nmpc.loop.commands import CommandHistory
from p3at_nmpc.model import rk4_np
import pytest

POSE = np.array([2.0, 0.0, 1.5707963267948966])


def test_a_pose_is_carried_under_the_command_in_effect():
    history = CommandHistory(horizon=0.5)
    history.record(10.0, [0.5, 0.25])
    predicted = history.predict(POSE, 10.02, 10.09)
    np.testing.assert_allclose(predicted, rk4_np(POSE, np.array([0.5, 0.25]), 0.07),
                               atol=1e-12)
    assert np.hypot(*(predicted - POSE)[:2]) == pytest.approx(0.035, abs=1e-4)


def test_each_command_is_held_until_the_next():
    history = CommandHistory(horizon=0.5)
    for t, u in ((10.0, [0.5, 0.0]), (10.1, [0.0, 1.0]), (10.2, [0.3, -0.5])):
        history.record(t, u)
    expected = rk4_np(POSE, np.array([0.5, 0.0]), 0.05)  # 10.05 .. 10.1
    expected = rk4_np(expected, np.array([0.0, 1.0]), 0.1)  # 10.1 .. 10.2
    expected = rk4_np(expected, np.array([0.3, -0.5]), 0.03)  # 10.2 .. 10.23
    np.testing.assert_allclose(history.predict(POSE, 10.05, 10.23), expected, atol=1e-12)


def test_before_its_first_command_the_robot_stands():
    history = CommandHistory(horizon=0.5)
    history.record(10.1, [0.5, 0.0])
    predicted = history.predict(POSE, 10.0, 10.15)  # standing until 10.1, then 0.05 s
    np.testing.assert_allclose(predicted, rk4_np(POSE, np.array([0.5, 0.0]), 0.05),
                               atol=1e-12)


@pytest.mark.parametrize('t_pose, t_now', [(10.2, 10.1), (9.0, 10.1), (10.1, 10.1)])
def test_a_stamp_ahead_or_beyond_the_horizon_is_taken_as_it_is(t_pose, t_now):
    history = CommandHistory(horizon=0.5)
    history.record(9.5, [0.5, 0.2])
    history.record(10.0, [0.5, 0.2])
    np.testing.assert_array_equal(history.predict(POSE, t_pose, t_now), POSE)


def test_old_commands_are_forgotten_but_the_one_in_effect():
    history = CommandHistory(horizon=0.5)
    for k in range(100):
        history.record(10.0 + 0.1 * k, [0.5, 0.0])
    assert len(history) <= 7  # 0.5 s of 0.1 s periods, and the one in effect then
    history.forget_before(19.85)
    assert len(history) == 2
    np.testing.assert_array_equal(history.at(19.85), [0.5, 0.0])


def test_the_mean_holds_each_command_and_times_out_as_the_watchdog_does():
    history = CommandHistory(timeout=0.5)
    history.record(1.0, [1.0, 0.0])
    history.record(1.1, [0.0, 2.0])
    # [1.0, 1.1): 1 m/s; [1.1, 1.6): 2 rad/s; then the watchdog: zero until 2.0.
    np.testing.assert_allclose(history.mean(1.0, 2.0), [0.1, 1.0], atol=1e-12)
    np.testing.assert_allclose(history.mean(0.5, 1.0), [0.0, 0.0])  # before the first
    np.testing.assert_array_equal(history.at(1.05), [1.0, 0.0])
    np.testing.assert_array_equal(history.at(1.7), [0.0, 0.0])  # timed out
    np.testing.assert_array_equal(history.mean(1.2, 1.2), [0.0, 2.0])  # an instant: at()


def test_commands_recorded_out_of_order_are_placed_by_their_time():
    history = CommandHistory(timeout=1.0)
    history.record(2.0, [0.3, 0.0])
    history.record(1.0, [0.1, 0.0])  # a stamped command that arrived late
    np.testing.assert_allclose(history.mean(1.0, 3.0), [0.2, 0.0], atol=1e-12)
    history.clear()
    assert len(history) == 0 and np.all(history.at(2.5) == 0.0)

"""The input guard of both controllers: finite, in-range poses and times only."""

import math

import numpy as np
from p3at_nmpc.control.guards import MAX_POSITION, MAX_TIME, valid_input
import pytest

GOOD = np.array([2.0, -1.0, 0.3])


def test_a_finite_pose_in_the_workspace_at_a_finite_time_passes():
    assert valid_input(GOOD, 0.0)
    assert valid_input(GOOD, -5.0)  # before the mission: a time, not an error
    assert valid_input(np.array([MAX_POSITION, -MAX_POSITION, 0.0]), MAX_TIME)
    assert valid_input(np.array([0.0, 0.0, 1e12]), 1.0)  # many turns: still a heading


@pytest.mark.parametrize('index', [0, 1, 2])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_a_non_finite_element_is_refused(index, bad):
    pose = GOOD.copy()
    pose[index] = bad
    assert not valid_input(pose, 0.0)


@pytest.mark.parametrize('pose', [[MAX_POSITION * 1.0001, 0.0, 0.0],
                                  [0.0, -MAX_POSITION * 1.0001, 0.0],
                                  [1e300, 1e300, 0.0]])
def test_a_position_beyond_any_workspace_is_refused(pose):
    assert not valid_input(np.array(pose), 0.0)


@pytest.mark.parametrize('t', [math.nan, math.inf, -math.inf, MAX_TIME * 1.0001, -2e9])
def test_a_time_beyond_any_mission_is_refused(t):
    assert not valid_input(GOOD, t)


@pytest.mark.parametrize('shape', [(2,), (4,), (3, 1), (1, 3)])
def test_a_pose_of_another_shape_is_refused(shape):
    assert not valid_input(np.zeros(shape), 0.0)


def test_the_limits_keep_squares_finite():
    # the laws square positions and times: inside the guard no square overflows
    assert math.isfinite((2 * MAX_POSITION) ** 2) and math.isfinite(MAX_TIME ** 2)
    assert MAX_TIME > 30 * 365 * 86400 * 0.9  # about thirty years of mission

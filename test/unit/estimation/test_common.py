"""
What both estimators share around their mathematics.

The stacked measurement (9) and what it skips, the checked command and prior, the
counters, and the schema of their message handling.
"""

import math

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.common import (checked_command, checked_prior, EstimatorStats,
                                         has_elements, initial_state, pack_measurement,
                                         stamp_tolerance)
from p3at_nmpc.interfaces import Measurement
import pytest

SHARED = SharedConfig()
L = 4


def _pack(z, values=None, mask=None):
    values = np.full(1 + 2 * L, -7.0) if values is None else values
    mask = np.zeros(1 + 2 * L) if mask is None else mask
    added, skipped = pack_measurement(z, L, values, mask)
    return values, mask, added, skipped


def test_elements_land_in_the_rows_of_9():
    z = Measurement(t=0.0, heading=0.3, landmark_ids=[2, 0], ranges=[5.0, 4.0],
                    bearings=[0.2, -0.1])
    values, mask, added, skipped = _pack(z)
    assert (added, skipped) == (5, 0)
    np.testing.assert_array_equal(mask, [1, 1, 1, 0, 0, 1, 1, 0, 0])
    np.testing.assert_array_equal(values, [0.3, 4.0, -0.1, -7, -7, 5.0, 0.2, -7, -7])


def test_unusable_landmarks_are_skipped_whole_and_non_finite_elements_one_by_one():
    z = Measurement(t=0.0, heading=math.nan,
                    landmark_ids=[0, 4, -1, 0, 1, 2, 3],
                    ranges=[3.0, 1.0, 1.0, 9.0, 0.0, math.inf, 2.0],
                    bearings=[0.1, 0.1, 0.1, 0.1, 0.1, 0.2, math.nan])
    values, mask, added, skipped = _pack(z)
    # ids 4 and -1 unknown, the second 0 repeated, range 0 impossible: 2 each; then the
    # infinite range of 2 and the NaN bearing of 3: one each.  A NaN heading: not measured.
    assert skipped == 2 + 2 + 2 + 2 + 1 + 1
    np.testing.assert_array_equal(mask, [0, 1, 1, 0, 0, 0, 1, 1, 0])
    assert (values[1], values[6], values[7]) == (3.0, 0.2, 2.0)
    assert added == 4


def test_samples_of_one_stamp_merge_and_count_only_what_is_new():
    values, mask, _, _ = _pack(Measurement(t=0.0, heading=0.3))
    values, mask, added, _ = _pack(Measurement(t=0.0, landmark_ids=[1], ranges=[2.0],
                                               bearings=[0.5]), values, mask)
    assert added == 2 and values[0] == 0.3 and mask.sum() == 3
    values, mask, added, _ = _pack(Measurement(t=0.0, heading=0.4), values, mask)
    assert added == 0 and values[0] == 0.4  # a repeated element replaces, adds nothing


def test_has_elements_looks_for_any_finite_element():
    assert not has_elements(Measurement(t=0.0))
    assert not has_elements(Measurement(t=0.0, landmark_ids=[0], ranges=[math.inf],
                                        bearings=[math.nan]))
    assert has_elements(Measurement(t=0.0, landmark_ids=[9], ranges=[math.nan],
                                    bearings=[0.1]))  # finite, though unusable later
    assert has_elements(Measurement(t=0.0, heading=0.0))


def test_a_command_is_clipped_to_the_bounds_15():
    shared = SharedConfig(v_min=-0.5, v_max=1.0, w_max=0.8)
    np.testing.assert_array_equal(checked_command([3.0, -2.0], 0.1, shared), [1.0, -0.8])
    np.testing.assert_array_equal(checked_command((-1.0, 0.5), 0.0, shared), [-0.5, 0.5])
    np.testing.assert_array_equal(checked_command(np.array([0.2, 0.1]), 5.0, shared),
                                  [0.2, 0.1])


@pytest.mark.parametrize('u, dt, words', [
    ([math.nan, 0.0], 0.1, 'finite'),
    ([0.0, math.inf], 0.1, 'finite'),
    ([1.0], 0.1, 'two numbers'),
    ([1.0, 2.0, 3.0], 0.1, 'two numbers'),
    (['a', 'b'], 0.1, 'two numbers'),
    (None, 0.1, 'two numbers'),
    ([0.0, 0.0], -0.1, 'prediction interval'),
    ([0.0, 0.0], math.nan, 'prediction interval'),
    ([0.0, 0.0], math.inf, 'prediction interval'),
])
def test_an_unusable_command_or_interval_is_a_value_error(u, dt, words):
    with pytest.raises(ValueError, match=words):
        checked_command(u, dt, SHARED)


def test_the_prior_is_table_1_s():
    x0, cov0 = initial_state(SharedConfig(initial_estimate=(1.0, 2.0, 0.5),
                                          initial_covariance=(0.1, 0.2, 0.3)))
    np.testing.assert_array_equal(x0, [1.0, 2.0, 0.5])
    np.testing.assert_array_equal(cov0, np.diag([0.1, 0.2, 0.3]))


def test_a_prior_is_wrapped_and_symmetrised():
    cov = np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    x, sym = checked_prior([1, 2, 2 * math.pi + 0.5], cov)
    assert x.dtype == float and x[2] == pytest.approx(0.5)
    np.testing.assert_array_equal(sym, sym.T)
    assert sym[0, 1] == pytest.approx(0.1)
    assert checked_prior(np.zeros((3, 1)), np.eye(3))[0].shape == (3,)


@pytest.mark.parametrize('x, cov, words', [
    ([0.0, 0.0], np.eye(3), 'a pose'),
    ([0.0, 0.0, 0.0], np.eye(2), 'a pose'),
    ([0.0, math.nan, 0.0], np.eye(3), 'finite'),
    ([0.0, 0.0, 0.0], np.diag([1.0, math.inf, 1.0]), 'finite'),
    ([0.0, 0.0, 0.0], np.diag([1.0, 0.0, 1.0]), 'positive definite'),
    ([0.0, 0.0, 0.0], np.diag([1.0, -1.0, 1.0]), 'positive definite'),
])
def test_an_unusable_prior_is_a_value_error(x, cov, words):
    with pytest.raises(ValueError, match=words):
        checked_prior(x, cov)


def test_two_stamps_a_thousandth_of_a_sample_apart_are_one_sample():
    assert stamp_tolerance(SharedConfig(dt=0.1)) == pytest.approx(1e-4)
    assert stamp_tolerance(SharedConfig(dt=0.25)) == pytest.approx(2.5e-4)


def test_counters_start_at_zero():
    stats = EstimatorStats()
    assert all(value == 0 for value in vars(stats).values()) and len(vars(stats)) == 6

"""
The rule by which the estimators check themselves, applied to hand-made estimates.

An estimate (``x``, ``sigma``) meets a sample (layout (9)): the rule tests the prior once
against the first sample that fixes a pose, strips the groups the gate refuses, starts
again from the sample's fix when the estimate fails the pose gate, and reopens the
covariance after :data:`LOCKOUT_SAMPLES` samples refused whole.
"""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.common import EstimatorStats
from p3at_nmpc.estimation.consistency import (Consistency, ConsistencyConfig, Localisable,
                                              LOCKOUT_SAMPLES)
from p3at_nmpc.estimation.models import UNICYCLE
from p3at_nmpc.model import landmark_measurement_np

SHARED = SharedConfig()
LANDMARKS = np.column_stack([SHARED.landmarks_x, SHARED.landmarks_y])
TRUTH = np.array([1.2, -0.7, 2.5])
SURE = np.diag([1e-4, 1e-4, 1e-6])


def _rule(config: ConsistencyConfig = ConsistencyConfig()) -> Consistency:
    rule = Consistency(UNICYCLE, 4)
    rule.configure(SHARED, config)
    return rule


def _sample(x: np.ndarray = TRUTH) -> tuple[np.ndarray, np.ndarray]:
    values = np.concatenate([[x[2]], landmark_measurement_np(x, LANDMARKS).ravel()])
    return values, np.ones(9)


def test_a_prior_consistent_with_the_first_fix_is_kept_and_counts_as_tested():
    rule, stats = _rule(), EstimatorStats()
    assert not rule.checked
    values, mask = _sample()
    assert rule.first(TRUTH + [0.05, -0.05, 0.02], np.diag([0.1, 0.1, 0.1]), values, mask,
                      stats) is None
    assert rule.checked and stats.reinitialisations == 0


def test_a_prior_far_from_the_first_fix_is_replaced_by_the_fix():
    rule, stats = _rule(), EstimatorStats()
    values, mask = _sample()
    screening = rule.first(TRUTH + [0.9, 0.0, 0.0], np.diag([0.01, 0.01, 0.01]), values,
                           mask, stats)
    assert screening is not None and not screening.fuse and screening.used
    x, cov = screening.reset
    np.testing.assert_allclose(x, TRUTH, atol=1e-9)
    assert np.sqrt(cov[0, 0]) < 0.01  # the sensors' covariance, not the prior's
    assert stats.reinitialisations == 1 and rule.checked
    assert 'first sample' in rule.last_event and '0.9 m' in rule.last_event


def test_a_sample_that_fixes_no_pose_leaves_the_prior_untested():
    rule, stats = _rule(), EstimatorStats()
    values, _ = _sample()
    heading_only = np.zeros(9)
    heading_only[0] = 1.0
    assert rule.first(TRUTH + [5.0, 5.0, 0.0], SURE, values, heading_only, stats) is None
    assert not rule.checked and stats.reinitialisations == 0


def test_a_refused_landmark_is_cut_counted_and_the_rest_fused():
    rule, stats = _rule(), EstimatorStats()
    values, mask = _sample()
    values[3] = 1e9  # landmark 1's range: absurd, and finite
    d2 = rule.distances(TRUTH, SURE, values, mask)
    screening = rule.refused(TRUTH, SURE, values, mask, d2, stats)
    assert screening.fuse and screening.reset is None
    np.testing.assert_array_equal(mask, [1, 1, 1, 0, 0, 1, 1, 1, 1])  # cut in place
    assert (stats.elements_gated, stats.measurements_gated, stats.reinitialisations) == (
        1, 1, 0)


def test_a_lost_estimate_starts_again_from_the_sample_s_fix():
    rule, stats = _rule(), EstimatorStats()
    lost = TRUTH + [1.0, -0.4, 0.5]  # a kidnapped robot: sure, and wrong
    values, mask = _sample()
    d2 = rule.distances(lost, SURE, values, mask)
    assert rule.beyond(d2).all()
    screening = rule.refused(lost, SURE, values, mask, d2, stats)
    assert not screening.fuse and screening.used
    np.testing.assert_allclose(screening.reset[0], TRUTH, atol=1e-9)
    assert stats.reinitialisations == 1 and stats.elements_gated == 5
    assert 'a sample the gate refused' in rule.last_event


def _heading_only(rule, x, stats, can_reset=True):
    values, _ = _sample()
    mask = np.zeros(9)
    mask[0] = 1.0
    d2 = rule.distances(x, SURE, values, mask)
    return rule.refused(x, SURE, values, mask, d2, stats, can_reset)


def test_refused_samples_that_fix_nothing_reopen_the_covariance_after_a_run():
    rule, stats = _rule(), EstimatorStats()
    rule.checked = True
    wrong = TRUTH + [0.0, 0.0, 1.0]
    for k in range(LOCKOUT_SAMPLES - 1):
        screening = _heading_only(rule, wrong, stats)
        assert not screening.fuse and screening.reset is None, k
    assert rule.streak == LOCKOUT_SAMPLES - 1
    screening = _heading_only(rule, wrong, stats)
    x, cov = screening.reset
    np.testing.assert_array_equal(x, wrong)  # the mean is kept ...
    np.testing.assert_allclose(cov, SURE + np.diag(SHARED.initial_covariance))  # ... opened
    assert not screening.used and stats.reinitialisations == 1
    assert not rule.checked and rule.streak == 0  # the next fix tests it again
    assert 'covariance reopened' in rule.last_event


def test_a_sample_older_than_the_estimate_never_resets_it():
    rule, stats = _rule(), EstimatorStats()
    wrong = TRUTH + [0.0, 0.0, 1.0]
    for _ in range(2 * LOCKOUT_SAMPLES):
        screening = _heading_only(rule, wrong, stats, can_reset=False)
        assert not screening.fuse and screening.reset is None
    values, mask = _sample()
    lost = TRUTH + [1.0, 0.0, 0.0]
    screening = rule.refused(lost, SURE, values, mask, rule.distances(lost, SURE, values, mask),
                             stats, can_reset=False)
    assert screening.reset is None and stats.reinitialisations == 0


def test_a_fused_row_ends_a_run_of_refusals():
    rule, stats = _rule(), EstimatorStats()
    wrong = TRUTH + [0.0, 0.0, 1.0]
    for _ in range(3):
        _heading_only(rule, wrong, stats)
    values, mask = _sample()
    values[3] = 1e9
    rule.refused(TRUTH, SURE, values, mask, rule.distances(TRUTH, SURE, values, mask), stats)
    assert rule.streak == 0


def test_without_a_gate_nothing_is_beyond_it():
    rule = _rule(ConsistencyConfig(innovation_gate=0.0))
    assert rule.gate2 == -1.0 and not rule.beyond(np.array([1e9, np.nan])).any()
    assert _rule().gate2 == 100.0  # the default gate, 10, squared


def test_localised_means_tested_by_a_fix_or_nothing_to_fix_with():
    class Estimator(Localisable):
        def __init__(self, landmarks):
            self.consistency = _rule()
            self.n_landmarks = landmarks

    with_landmarks, without = Estimator(4), Estimator(0)
    assert not with_landmarks.localised and without.localised
    with_landmarks.consistency.checked = True
    assert with_landmarks.localised
    with_landmarks.consistency.expect_prior()
    assert not with_landmarks.localised


def test_an_outlier_heading_beside_good_landmarks_is_cut_not_believed():
    rule, stats = _rule(), EstimatorStats()
    rule.checked = True
    values, mask = _sample()
    values[0] += 0.5
    d2 = rule.distances(TRUTH, SURE, values, mask)
    screening = rule.refused(TRUTH, SURE, values, mask, d2, stats)
    assert screening.fuse and screening.reset is None
    np.testing.assert_array_equal(mask, [0, 1, 1, 1, 1, 1, 1, 1, 1])

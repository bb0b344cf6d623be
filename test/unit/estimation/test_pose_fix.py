"""
The pose one sample fixes by itself: the maximum-likelihood pose and its Cramer-Rao bound.

Exact samples must give the true pose; noisy ones an unbiased fix with the covariance it
claims; an outlier landmark must be left out; and a sample that cannot fix a pose (too few
rows, no way to invert them) must fix none.
"""

import math

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.common import pack_measurement
from p3at_nmpc.estimation.models import linear_model, UNICYCLE
from p3at_nmpc.estimation.pose_fix import PoseFixer
from p3at_nmpc.model import landmark_measurement_np, measurement_jacobian_np, wrap_angle
from p3at_nmpc.plant import Plant, PlantConfig
import pytest
from scipy.special import chdtrc

SHARED = SharedConfig()
LANDMARKS = np.column_stack([SHARED.landmarks_x, SHARED.landmarks_y])
TRUTH = np.array([1.2, -0.7, 2.5])
#: The residual's gate at the probability of the default reinit gate, as the estimators use.
ALPHA = float(chdtrc(3, 16.27))


def _fixer(shared: SharedConfig = SHARED, model=UNICYCLE) -> PoseFixer:
    fixer = PoseFixer(model, len(shared.landmarks_x))
    fixer.configure(shared, ALPHA)
    return fixer


def _exact(x: np.ndarray = TRUTH) -> np.ndarray:
    return np.concatenate([[x[2]], landmark_measurement_np(x, LANDMARKS).ravel()])


def _mask(heading: bool, landmarks) -> np.ndarray:
    mask = np.zeros(9)
    mask[0] = float(heading)
    for i in landmarks:
        mask[1 + 2 * i:3 + 2 * i] = 1.0
    return mask


@pytest.mark.parametrize('heading, landmarks', [(True, [0, 1, 2, 3]), (True, [2]),
                                                (False, [0, 3]), (False, [1, 2, 3])])
def test_an_exact_sample_fixes_the_true_pose(heading, landmarks):
    fix = _fixer().measured_pose(_exact(), _mask(heading, landmarks))
    assert fix is not None
    np.testing.assert_allclose(fix.x, TRUTH, atol=1e-9)
    assert fix.rows == int(heading) + 2 * len(landmarks)
    assert fix.chi2 == pytest.approx(0.0, abs=1e-10)


def test_the_covariance_is_the_inverse_information_of_the_rows_used():
    mask = _mask(True, [0, 2])
    fix = _fixer().measured_pose(_exact(), mask)
    rows = np.flatnonzero(mask)
    H = measurement_jacobian_np(fix.x, LANDMARKS)[rows]
    pair = [SHARED.sigma_range ** 2, SHARED.sigma_bearing ** 2]
    r = np.array([SHARED.sigma_heading ** 2] + pair * 4)[rows]
    np.testing.assert_allclose(fix.cov, np.linalg.inv(H.T @ np.diag(1 / r) @ H), rtol=1e-9)
    np.testing.assert_array_equal(fix.cov, fix.cov.T)


@pytest.mark.parametrize('heading, landmarks', [(True, []), (False, [1]), (False, [])])
def test_a_sample_of_fewer_rows_than_a_pose_has_fixes_none(heading, landmarks):
    assert _fixer().measured_pose(_exact(), _mask(heading, landmarks)) is None


def test_a_half_measured_landmark_is_no_candidate():
    mask = _mask(False, [1, 2])
    mask[4] = 0.0  # landmark 1's bearing lost: two rows of landmarks 1 and 2 are left
    assert _fixer().measured_pose(_exact(), mask) is None


def test_without_locate_no_sample_fixes_a_pose():
    model = linear_model(np.zeros((3, 3)), np.zeros((3, 2)))
    model = type(model)(**{**model.__dict__, 'locate': None})
    assert _fixer(model=model).measured_pose(_exact(), np.ones(9)) is None


def test_an_outlier_landmark_is_left_out():
    values = _exact()
    values[5] += 1.0  # landmark 2's range a metre off: 100 sigma
    fix = _fixer().measured_pose(values, np.ones(9))
    assert fix is not None and fix.rows == 7
    np.testing.assert_allclose(fix.x, TRUTH, atol=1e-9)


def test_an_outlier_heading_is_left_out_when_the_landmarks_fix_the_pose():
    values = _exact()
    values[0] += 0.5  # 500 sigma
    fix = _fixer().measured_pose(values, np.ones(9))
    assert fix is not None and fix.rows == 8
    np.testing.assert_allclose(fix.x, TRUTH, atol=1e-8)


def test_the_heading_of_the_fix_is_wrapped():
    truth = np.array([0.5, 0.5, math.pi - 1e-4])
    values = _exact(truth)
    values[0] = -math.pi + 1e-4  # the heading written on the other side of the cut
    fix = _fixer().measured_pose(values, np.ones(9))
    assert -math.pi <= fix.x[2] <= math.pi
    assert abs(wrap_angle(fix.x[2] - truth[2])) < 3e-4


def test_the_pose_of_one_sample_is_the_maximum_likelihood_fix_with_its_cramer_rao_bound():
    """Over many samples of one pose the fix is unbiased with the covariance it claims."""
    shared = SharedConfig(seed=7)
    fixer = _fixer(shared)
    plant = Plant(shared, PlantConfig(rate=10.0))
    fixes = []
    for k in range(400):
        z = plant.measure(0.0)
        values, mask = np.zeros(9), np.zeros(9)
        pack_measurement(z, 4, values, mask)
        fixes.append(fixer.measured_pose(values, mask))
    e = np.array([f.x for f in fixes]) - plant.state
    e[:, 2] = wrap_angle(e[:, 2])
    cov = np.mean([f.cov for f in fixes], axis=0)
    nees = np.einsum('ki,ij,kj->k', e, np.linalg.inv(cov), e)
    assert np.all(np.abs(e.mean(axis=0)) < 4 * np.sqrt(np.diag(cov) / len(fixes)))
    assert 2.6 < nees.mean() < 3.4
    assert math.sqrt(cov[0, 0] + cov[1, 1]) < 0.01
    # the normalised residual of 9 rows fitted with 3 unknowns: chi-square, 6 dof
    assert 5.0 < np.mean([f.chi2 for f in fixes]) < 7.0

"""
The estimators' model of the robot, checked against the numpy model and finite differences.

The symbolic builders must give (2) and (9) with their Jacobians, the noise of (10) and (14)
from one vector, and the inverses of one sample's rows that fix a pose.
"""

import math

import casadi as ca
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.models import (control_variances, dynamics_function,
                                         landmark_positions, linear_model,
                                         measurement_function, measurement_variances, N_NOISE,
                                         noise_parameters, UNICYCLE)
from p3at_nmpc.model import (landmark_measurement_np, measurement_jacobian_np, MotionNoise,
                             rk4_np, SensorNoise)
import pytest

SHARED = SharedConfig()
LANDMARKS = np.array([[4.0, 4.0], [-4.0, 4.0], [-4.0, -4.0], [4.0, -4.0]])
X = np.array([0.7, -0.4, 2.9])


def _jacobian(fun, x, eps=1e-6):
    return np.column_stack([(fun(x + eps * e) - fun(x - eps * e)) / (2 * eps)
                            for e in np.eye(len(x))])


def _numbers(*values):
    return [np.array(ca.DM(v)) for v in values]


def test_the_dynamics_are_rk4_of_the_unicycle_with_their_jacobians():
    u, dt = np.array([0.8, -1.1]), 0.1
    f, G, V = _numbers(*dynamics_function(UNICYCLE)(X, u, dt))
    np.testing.assert_allclose(f.ravel(), rk4_np(X, u, dt), atol=1e-14)
    np.testing.assert_allclose(G, _jacobian(lambda x: rk4_np(x, u, dt), X), atol=1e-8)
    np.testing.assert_allclose(V, _jacobian(lambda v: rk4_np(X, v, dt), u), atol=1e-8)


def test_the_stacked_measurement_is_9_with_its_jacobian():
    h, H, valid = _numbers(*measurement_function(UNICYCLE, 4)(X, LANDMARKS.ravel()))
    expected = np.concatenate([[X[2]], landmark_measurement_np(X, LANDMARKS).ravel()])
    np.testing.assert_allclose(h.ravel(), expected, atol=1e-14)
    np.testing.assert_allclose(H, measurement_jacobian_np(X, LANDMARKS), atol=1e-12)
    np.testing.assert_array_equal(valid.ravel(), np.ones(9))
    assert UNICYCLE.wrapped_rows(2) == (True, False, True, False, True)


def test_a_landmark_under_the_robot_gives_no_rows_to_linearise():
    at = np.array([LANDMARKS[1, 0], LANDMARKS[1, 1] + 1e-7, 0.0])
    _, H, valid = _numbers(*measurement_function(UNICYCLE, 4)(at, LANDMARKS.ravel()))
    np.testing.assert_array_equal(valid.ravel(), [1, 1, 1, 0, 0, 1, 1, 1, 1])


def test_the_noise_vector_gives_q_of_10_and_p_of_14_floored():
    shared = SharedConfig(sigma_heading=0.002, sigma_range=0.03, sigma_bearing=0.004,
                          alpha=(0.1, 0.2, 0.3, 0.4))
    noise = noise_parameters(shared, 1e-6)
    assert noise.shape == (N_NOISE,)
    np.testing.assert_allclose(np.array(ca.DM(measurement_variances(noise, 3))).ravel(),
                               SensorNoise(0.002, 0.03, 0.004).variances(3))
    for u in ([0.5, 0.2], [-1.0, 2.0]):
        got = np.array(ca.DM(control_variances(noise, ca.DM(u)))).ravel()
        np.testing.assert_allclose(got, MotionNoise(shared.alpha).variances(np.array(u)))
    standing = np.array(ca.DM(control_variances(noise, ca.DM([0.0, 0.0])))).ravel()
    np.testing.assert_array_equal(standing, [1e-6, 1e-6])  # a stopped robot: the floor


def test_landmarks_travel_as_one_interleaved_vector():
    np.testing.assert_array_equal(landmark_positions(SHARED), LANDMARKS.ravel())


def test_locate_inverts_one_landmark_s_rows_at_the_true_heading():
    rows = landmark_measurement_np(X, LANDMARKS)
    for landmark, (rng, bearing) in zip(LANDMARKS, rows):
        np.testing.assert_allclose(UNICYCLE.locate(X[2], landmark, (rng, bearing)), X[:2],
                                   atol=1e-12)


@pytest.mark.parametrize('count', [2, 3, 4])
def test_orient_finds_the_heading_from_two_or_more_landmarks(count):
    rows = landmark_measurement_np(X, LANDMARKS[:count])
    heading = UNICYCLE.orient(LANDMARKS[:count], rows)
    assert math.remainder(heading - X[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_the_linear_model_is_linear_and_measured_as_9_is_laid_out():
    a = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, -0.1], [0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]])
    model = linear_model(a, b)
    u, dt = np.array([0.3, -0.2]), 0.5
    f, G, V = _numbers(*dynamics_function(model)(X, u, dt))
    np.testing.assert_allclose(f.ravel(), X + dt * (a @ X + b @ u))
    np.testing.assert_allclose(G, np.eye(3) + dt * a)
    np.testing.assert_allclose(V, dt * b)
    h, H, _ = _numbers(*measurement_function(model, 1)(X, [-4.0, 1.0]))
    np.testing.assert_allclose(h.ravel(), [X[2], X[0] + 4.0, X[1] - 1.0])
    np.testing.assert_allclose(H, [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    assert model.wrapped_rows(1) == (False, False, False) and model.orient is None
    np.testing.assert_allclose(model.locate(0.0, [-4.0, 1.0], (X[0] + 4.0, X[1] - 1.0)),
                               X[:2])

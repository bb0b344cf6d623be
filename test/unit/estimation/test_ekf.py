"""The EKF (paper section IV.A): a Kalman filter on a linear problem, consistent on the robot."""

from __future__ import annotations

from hypothesis import given, settings, strategies as st
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.ekf import Ekf, EkfConfig
from p3at_nmpc.estimation.models import linear_model
from p3at_nmpc.interfaces import Estimator, Measurement
from p3at_nmpc.model import landmark_measurement_np, measurement_jacobian_np, MotionNoise, rk4_np
import pytest


SHARED = SharedConfig()


def _landmarks(shared: SharedConfig) -> np.ndarray:
    return np.column_stack([shared.landmarks_x, shared.landmarks_y])


LANDMARKS = _landmarks(SHARED)
#: The linear problem: x+ = (I + dt A) x + dt B u, measured [theta, x - xl, y - yl, ...] from
#: landmarks west of the robot (the "range" row must stay positive).
LINEAR = SharedConfig(landmarks_x=(-4.0, -5.0, -6.0, -7.0), landmarks_y=(4.0, 4.0, -4.0, -4.0))
A_LIN = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, -0.1], [0.0, 0.0, 0.0]])
B_LIN = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]])


def _measurement(t: float, x: np.ndarray, rng: np.random.Generator, ids=(0, 1, 2, 3),
                 linear: bool = False) -> Measurement:
    ids = np.asarray(ids, dtype=int)
    if linear:
        rb = x[:2] - _landmarks(LINEAR)[ids]
    else:
        rb = landmark_measurement_np(x, LANDMARKS[ids])
    noise = rng.standard_normal((len(ids), 2)) * [SHARED.sigma_range, SHARED.sigma_bearing]
    return Measurement(t=t, heading=x[2] + SHARED.sigma_heading * rng.standard_normal(),
                       landmark_ids=ids, ranges=rb[:, 0] + noise[:, 0],
                       bearings=rb[:, 1] + noise[:, 1])


def _rows(ids) -> np.ndarray:
    return np.concatenate([[0], *[[1 + 2 * i, 2 + 2 * i] for i in ids]]).astype(int)


def _variances(ids) -> np.ndarray:
    return SHARED.sigma_heading ** 2 * (np.arange(1 + 2 * len(ids)) == 0) + np.concatenate(
        [[0.0], [SHARED.sigma_range ** 2, SHARED.sigma_bearing ** 2] * len(ids)])


def test_the_ekf_is_an_estimator():
    assert isinstance(Ekf(SHARED), Estimator)


def test_on_a_linear_problem_the_ekf_equals_a_textbook_kalman_filter():
    ekf = Ekf(LINEAR, model=linear_model(A_LIN, B_LIN))
    x, P = np.array(SHARED.initial_estimate), np.diag(SHARED.initial_covariance)
    rng = np.random.default_rng(3)
    truth = np.array(SHARED.initial_pose)
    dt = SHARED.dt
    F, B = np.eye(3) + dt * A_LIN, dt * B_LIN
    noise = MotionNoise(SHARED.alpha)
    for k in range(40):
        ids = [i for i in range(4) if rng.random() < 0.7]
        z = _measurement(k * dt, truth, rng, ids, linear=True)
        ekf.correct(z)
        H = np.zeros((1 + 2 * len(ids), 3))
        H[0, 2] = 1.0
        H[1::2, 0] = H[2::2, 1] = 1.0
        y = np.concatenate([[z.heading], np.column_stack([z.ranges, z.bearings]).ravel()])
        h = np.concatenate([[x[2]], (x[:2] - _landmarks(LINEAR)[ids]).ravel()])
        S = H @ P @ H.T + np.diag(_variances(ids))
        K = np.linalg.solve(S, H @ P).T
        x, P = x + K @ (y - h), (np.eye(3) - K @ H) @ P
        x_ekf, P_ekf = ekf.estimate()
        assert np.allclose(x_ekf, x, atol=1e-9), k
        assert np.allclose(P_ekf, P, rtol=1e-7, atol=1e-13), k
        u = np.array([0.5 + 0.1 * np.sin(k), 0.3 * np.cos(0.5 * k)])
        ekf.predict(u, dt)
        x, P = F @ x + B @ u, F @ P @ F.T + B @ noise.covariance(u) @ B.T
        truth = F @ truth + B @ (u + rng.standard_normal(2) * np.sqrt(noise.variances(u)))


def _numeric_jacobian(fun, x, eps=1e-6):
    cols = []
    for i in range(len(x)):
        d = np.zeros(len(x))
        d[i] = eps
        cols.append((fun(x + d) - fun(x - d)) / (2 * eps))
    return np.column_stack(cols)


def test_the_prediction_maps_the_held_motion_noise_through_v():
    ekf = Ekf(SHARED)
    x0, P0 = ekf.estimate()
    u = np.array([0.7, -0.4])
    ekf.predict(u, 0.1)
    x1, P1 = ekf.estimate()
    G = _numeric_jacobian(lambda x: rk4_np(x, u, 0.1), x0)
    V = _numeric_jacobian(lambda v: rk4_np(x0, v, 0.1), u)
    expected = G @ P0 @ G.T + V @ MotionNoise(SHARED.alpha).covariance(u) @ V.T
    assert np.allclose(x1, rk4_np(x0, u, 0.1), atol=1e-12)
    assert np.allclose(P1, expected, rtol=1e-6, atol=1e-12)


def test_commands_are_clipped_to_the_bounds_and_bad_ones_refused():
    a, b = Ekf(SHARED), Ekf(SHARED)
    a.predict([5.0, -9.0], 0.1)
    b.predict([SHARED.v_max, -SHARED.w_max], 0.1)
    assert np.allclose(a.estimate()[0], b.estimate()[0])
    for bad in ([np.nan, 0.0], [0.0, np.inf], [1.0]):
        with pytest.raises(ValueError):
            a.predict(bad, 0.1)
    with pytest.raises(ValueError):
        a.predict([0.1, 0.0], -0.1)


@pytest.mark.parametrize('ids', [(), (2,), (0, 3), (0, 1, 2, 3)])
def test_a_correction_with_any_subset_of_landmarks_is_the_textbook_update(ids):
    ekf = Ekf(SHARED)
    x, P = ekf.estimate()
    rng = np.random.default_rng(len(ids))
    z = _measurement(0.0, np.array(SHARED.initial_pose), rng, ids)
    ekf.correct(z)
    H = measurement_jacobian_np(x, LANDMARKS)[_rows(ids)]
    h = np.concatenate([[x[2]], landmark_measurement_np(x, LANDMARKS[list(ids)]).ravel()])
    y = np.concatenate([[z.heading], np.column_stack([z.ranges, z.bearings]).ravel()]) - h
    y[0::2][1:] = (y[0::2][1:] + np.pi) % (2 * np.pi) - np.pi  # bearings
    R = np.diag(_variances(ids))
    K = np.linalg.solve(H @ P @ H.T + R, H @ P).T
    A = np.eye(3) - K @ H
    x_ekf, P_ekf = ekf.estimate()
    assert np.allclose(x_ekf, x + K @ y, atol=1e-10)
    assert np.allclose(P_ekf, A @ P @ A.T + K @ R @ K.T, rtol=1e-8, atol=1e-14)
    assert ekf.stats.measurements_used == 1


def test_heading_and_bearing_innovations_are_wrapped():
    shared = SharedConfig(initial_estimate=(0.0, 0.0, np.pi - 0.001),
                          initial_covariance=(1e-4, 1e-4, 1e-4))
    ekf = Ekf(shared)
    truth = np.array([0.0, 0.0, -np.pi + 0.001])  # 2 mrad away, across the cut
    ekf.correct(_measurement(0.0, truth, np.random.default_rng(1)))
    x, _ = ekf.estimate()
    assert abs(np.angle(np.exp(1j * (x[2] - truth[2])))) < 5e-4
    assert np.hypot(x[0], x[1]) < 0.01


def test_non_finite_and_unknown_elements_are_skipped():
    a, b = Ekf(SHARED), Ekf(SHARED)
    z = _measurement(0.0, np.array(SHARED.initial_pose), np.random.default_rng(2), (0, 1, 2))
    r, br = z.ranges, z.bearings
    a.correct(Measurement(t=0.0, heading=z.heading, landmark_ids=[0, 1, 2, 7, 0],
                          ranges=[r[0], r[1], np.nan, 3.0, 1.0],
                          bearings=[br[0], np.inf, br[2], 0.2, 0.3]))
    b.correct(Measurement(t=0.0, heading=z.heading, landmark_ids=[0, 1, 2],
                          ranges=[r[0], r[1], np.nan], bearings=[br[0], np.nan, br[2]]))
    assert np.allclose(a.estimate()[0], b.estimate()[0], atol=1e-12)
    assert np.allclose(a.estimate()[1], b.estimate()[1], atol=1e-15)
    # bearing 1 (inf), range 2 (NaN), id 7 (2 elements), a repeated id 0 (2 elements)
    assert a.stats.elements_skipped == 1 + 1 + 2 + 2


def test_nothing_to_fuse_leaves_the_estimate_alone():
    ekf = Ekf(SHARED)
    before = ekf.estimate()
    ekf.correct(Measurement(t=0.0))
    ekf.correct(Measurement(t=0.0, heading=np.nan, landmark_ids=[1], ranges=[-1.0],
                            bearings=[0.0]))
    assert np.array_equal(ekf.estimate()[0], before[0])
    assert ekf.stats.measurements_used == 0


def test_a_landmark_under_the_robot_is_skipped_not_a_nan():
    shared = SharedConfig(initial_estimate=(4.0, 4.0, 0.0))
    ekf = Ekf(shared)
    ekf.correct(Measurement(t=0.0, heading=0.0, landmark_ids=[0, 2], ranges=[0.01, 11.3],
                            bearings=[0.0, -2.35]))
    x, P = ekf.estimate()
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(P))


def test_time_a_late_sample_is_dropped_a_later_one_predicted_to():
    ekf = Ekf(SHARED)
    ekf.predict([0.5, 0.2], 0.1)
    ekf.correct(Measurement(t=0.0, heading=1.0))
    assert ekf.stats.measurements_dropped == 1
    twin = Ekf(SHARED)
    twin.predict([0.5, 0.2], 0.1)
    twin.predict([0.5, 0.2], 0.2)
    ekf.correct(Measurement(t=0.3, heading=np.nan))  # nothing to fuse, but predicted to t
    assert ekf.t == pytest.approx(0.3)
    assert np.allclose(ekf.estimate()[0], twin.estimate()[0], atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 2.0), st.floats(-2.0, 2.0), st.floats(0.0, 1.0),
                          st.sets(st.integers(0, 3)), st.booleans()),
                min_size=1, max_size=30),
       st.floats(1e-12, 1e-2))
def test_the_covariance_stays_symmetric_positive_definite(steps, floor):
    ekf = Ekf(SHARED, EkfConfig(control_variance_floor=floor))
    rng = np.random.default_rng(0)
    truth = np.array(SHARED.initial_pose)
    for v, w, dt, ids, heading in steps:
        ekf.predict([v, w], dt)
        truth = rk4_np(truth, np.array([v, w]), dt)
        z = _measurement(ekf.t, truth, rng, sorted(ids))
        ekf.correct(Measurement(t=z.t, heading=z.heading if heading else np.nan,
                                landmark_ids=z.landmark_ids, ranges=z.ranges,
                                bearings=z.bearings))
        x, P = ekf.estimate()
        assert np.all(np.isfinite(x))
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() > 0.0

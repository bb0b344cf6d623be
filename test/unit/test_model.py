"""
Tests of the kinematic, error, measurement and noise models (docs/design.md, section 2).

Every model function is checked against an independent statement of its equation: the
error state (3) against its rotation-matrix definition, the error dynamics (4) against finite
differences of (3) along integrated trajectories, RK4 against the exact circular arc, the
measurement Jacobian against finite differences, and every CasADi builder against its numpy
twin.
"""

import casadi as ca
from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.model import (ca_wrap_angle, discrete_dynamics, error_controls, error_dynamics,
                             error_state, error_state_np, heading_measurement,
                             landmark_measurement, landmark_measurement_np,
                             measurement_jacobian_np, MotionNoise, NU, NX, rk4, rk4_np,
                             SensorNoise, unicycle, unicycle_np, wrap_angle)
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

TWO_PI = 2.0 * np.pi

finite_angles = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
coords = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)
headings = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)
poses = st.tuples(coords, coords, headings).map(np.array)
speeds = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)
controls = st.tuples(speeds, speeds).map(np.array)


def angle_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the distance of two angles on the circle, in [0, pi], without wrap_angle."""
    d = np.mod(np.asarray(a) - np.asarray(b), TWO_PI)
    return np.minimum(d, TWO_PI - d)


def dm(value) -> np.ndarray:
    """Evaluate a CasADi numeric result (DM or float) as a flat numpy array."""
    return np.array(ca.DM(value)).reshape(-1)


# --- angle wrapping ------------------------------------------------------------------------


@settings(deadline=None)
@given(finite_angles)
@example(np.pi)
@example(-np.pi)
@example(float(np.nextafter(np.pi, 4.0)))
@example(float(np.nextafter(-np.pi, -4.0)))
@example(3.0 * np.pi)
@example(-3.0 * np.pi)
@example(0.0)
def test_wrap_angle_lands_in_half_open_interval(a):
    w = wrap_angle(a)
    assert isinstance(w, float)
    assert -np.pi < w <= np.pi


@settings(deadline=None)
@given(finite_angles)
@example(float(np.nextafter(np.pi, 4.0)))
def test_wrap_angle_is_idempotent(a):
    w = wrap_angle(a)
    assert wrap_angle(w) == w


@settings(deadline=None)
@given(st.floats(min_value=-np.pi, max_value=np.pi, exclude_min=True))
def test_wrap_angle_keeps_angles_already_in_range(a):
    assert wrap_angle(a) == a


@settings(deadline=None)
@given(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False),
       st.integers(min_value=-1000, max_value=1000))
def test_wrap_angle_ignores_whole_turns(a, k):
    assert angle_distance(wrap_angle(a + TWO_PI * k), wrap_angle(a)) < 1e-9


@settings(deadline=None)
@given(finite_angles)
def test_wrap_angle_differs_from_input_by_whole_turns(a):
    turns = (a - wrap_angle(a)) / TWO_PI
    assert abs(turns - round(turns)) < 1e-12 * max(1.0, abs(a))


@settings(deadline=None)
@given(st.lists(finite_angles, min_size=1, max_size=8))
def test_wrap_angle_of_array_is_elementwise(angles):
    wrapped = wrap_angle(np.array(angles))
    assert wrapped.shape == (len(angles),)
    assert list(wrapped) == [wrap_angle(a) for a in angles]


def test_wrap_angle_keeps_nan():
    assert np.isnan(wrap_angle(float('nan')))
    assert np.isnan(wrap_angle(np.array([0.0, np.nan]))[1])


@settings(deadline=None)
@given(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False))
def test_ca_wrap_angle_matches_numpy_modulo_a_turn(a):
    w = float(ca_wrap_angle(ca.DM(a)))
    assert -np.pi - 1e-15 <= w <= np.pi + 1e-15
    assert angle_distance(w, wrap_angle(a)) < 1e-9


# --- kinematics and RK4 ----------------------------------------------------------------------


def exact_arc(x0: np.ndarray, v: float, w: float, t: float) -> np.ndarray:
    """Solve the unicycle (1) exactly for constant ``v`` and ``w != 0``: a circular arc."""
    th = x0[2] + w * t
    return np.array([x0[0] + v / w * (np.sin(th) - np.sin(x0[2])),
                     x0[1] - v / w * (np.cos(th) - np.cos(x0[2])), th])


@settings(deadline=None)
@given(poses, controls)
def test_unicycle_numpy_and_casadi_agree_with_equation_1(x, u):
    expected = np.array([u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[1]])
    np.testing.assert_allclose(unicycle_np(x, u), expected, atol=1e-12)
    np.testing.assert_allclose(dm(unicycle(ca.DM(x), ca.DM(u))), expected, atol=1e-12)


@pytest.mark.parametrize('v, w', [(1.0, 1.5), (0.5, -2.0), (2.0, 0.3)])
def test_rk4_converges_at_fourth_order_on_the_exact_arc(v, w):
    x0 = np.array([0.3, -1.2, 0.7])
    duration = 2.0
    exact = exact_arc(x0, v, w, duration)
    errors = [np.abs(rk4_np(x0, np.array([v, w]), duration, substeps=n) - exact).max()
              for n in (8, 16, 32, 64)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    # Halving the step of a fourth-order method divides the global error by 2^4 = 16.
    np.testing.assert_allclose(ratios, 16.0, rtol=0.15)
    assert errors[-1] < 1e-7


def test_generic_rk4_converges_at_fourth_order_on_a_linear_system():
    # The unicycle's RK4 stages k2 and k3 coincide; a coupled linear system tells them apart.
    a = np.array([[-0.5, 2.0, 0.0], [-2.0, -0.3, 1.0], [0.0, -1.0, 0.2]])
    b = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, -0.5]])
    x0, u, duration = np.array([1.0, -0.5, 0.25]), np.array([0.3, -0.7]), 2.0
    augmented = np.zeros((4, 4))
    augmented[:3, :3], augmented[:3, 3] = a, b @ u
    exact = (expm(augmented * duration) @ np.append(x0, 1.0))[:3]
    errors = [np.abs(rk4(lambda x, v: a @ x + b @ v, x0, u, duration, n) - exact).max()
              for n in (16, 32, 64, 128)]
    np.testing.assert_allclose(np.array(errors[:-1]) / np.array(errors[1:]), 16.0, rtol=0.15)


def test_rk4_is_exact_for_a_straight_line():
    x0 = np.array([1.0, 2.0, 0.4])
    x1 = rk4_np(x0, np.array([1.5, 0.0]), 2.0)
    np.testing.assert_allclose(x1, [1.0 + 3.0 * np.cos(0.4), 2.0 + 3.0 * np.sin(0.4), 0.4],
                               atol=1e-12)


@settings(deadline=None, max_examples=30)
@given(poses, controls, st.floats(min_value=0.01, max_value=0.5),
       st.integers(min_value=1, max_value=4))
def test_discrete_dynamics_matches_numpy_rk4(x, u, dt, substeps):
    f = discrete_dynamics(dt, substeps)
    np.testing.assert_allclose(dm(f(x, u)), rk4_np(x, u, dt, substeps), atol=1e-12)


@settings(deadline=None)
@given(poses, controls)
def test_generic_rk4_on_casadi_symbols_matches_numpy(x, u):
    xs, us = ca.SX.sym('x', NX), ca.SX.sym('u', NU)
    f = ca.Function('f', [xs, us], [rk4(unicycle, xs, us, 0.1, 2)])
    np.testing.assert_allclose(dm(f(x, u)), rk4(unicycle_np, x, u, 0.1, 2), atol=1e-12)


# --- error frame (3)-(6) ---------------------------------------------------------------------


def rotation(theta: float) -> np.ndarray:
    """Return the planar rotation R(theta) (robot frame to world frame), lifted to 3x3."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@settings(deadline=None)
@given(poses, poses)
def test_error_state_is_the_rotated_pose_difference(x, xr):
    expected = rotation(x[2]).T @ (xr - x)
    got = error_state_np(x, xr)
    np.testing.assert_allclose(got[:2], expected[:2], atol=1e-9)
    assert -np.pi < got[2] <= np.pi
    assert angle_distance(got[2], expected[2]) < 1e-9


@settings(deadline=None)
@given(poses, poses)
def test_error_state_casadi_matches_numpy(x, xr):
    sym = dm(error_state(ca.DM(x), ca.DM(xr)))
    num = error_state_np(x, xr)
    np.testing.assert_allclose(sym[:2], num[:2], atol=1e-9)
    assert angle_distance(sym[2], num[2]) < 1e-9


def test_error_state_numpy_accepts_stacked_rows():
    rng = np.random.default_rng(3)
    x = rng.uniform(-3.0, 3.0, (4, 5, 3))
    xr = rng.uniform(-3.0, 3.0, (4, 5, 3))
    stacked = error_state_np(x, xr)
    assert stacked.shape == (4, 5, 3)
    np.testing.assert_array_equal(stacked[2, 3], error_state_np(x[2, 3], xr[2, 3]))


def test_error_state_is_zero_on_the_reference():
    x = np.array([1.0, -2.0, 3.0])
    np.testing.assert_array_equal(error_state_np(x, x), np.zeros(3))


def smooth_controls(rng: np.random.Generator):
    """Draw random smooth (band-limited) controls ``t -> [v, w]``: a mean plus two sinusoids."""
    mean = rng.uniform([-0.5, -1.0], [1.5, 1.0])
    amp = rng.uniform(0.0, 0.8, (2, 2))
    freq = rng.uniform(0.2, 3.0, (2, 2))
    phase = rng.uniform(0.0, TWO_PI, (2, 2))

    def u(t: float) -> np.ndarray:
        return mean + np.sum(amp * np.sin(freq * t + phase), axis=1)
    return u


@pytest.mark.parametrize('seed', range(8))
def test_error_dynamics_is_the_time_derivative_of_the_error_state(seed):
    rng = np.random.default_rng(seed)
    u, ur = smooth_controls(rng), smooth_controls(rng)

    def rhs(t, s):
        return np.concatenate([unicycle_np(s[:3], u(t)), unicycle_np(s[3:], ur(t))])

    s0 = np.concatenate([rng.uniform(-2.0, 2.0, 3), rng.uniform(-2.0, 2.0, 3)])
    sol = solve_ivp(rhs, (0.0, 4.0), s0, method='DOP853', rtol=1e-12, atol=1e-12,
                    dense_output=True)
    h = 1e-4
    for t in np.linspace(0.2, 3.8, 7):
        e_plus = error_state_np(sol.sol(t + h)[:3], sol.sol(t + h)[3:])
        e_minus = error_state_np(sol.sol(t - h)[:3], sol.sol(t - h)[3:])
        fd = (e_plus - e_minus) / (2.0 * h)
        fd[2] = wrap_angle(e_plus[2] - e_minus[2]) / (2.0 * h)
        xe = error_state_np(sol.sol(t)[:3], sol.sol(t)[3:])
        g = dm(error_dynamics(ca.DM(xe), ca.DM(u(t)), ca.DM(ur(t))))
        np.testing.assert_allclose(g, fd, atol=1e-6, err_msg=f't = {t}')


@settings(deadline=None)
@given(st.tuples(coords, coords, headings).map(np.array), controls, controls)
def test_error_controls_rewrite_the_error_dynamics_as_equation_6(xe, u, ur):
    ue = dm(error_controls(ca.DM(xe), ca.DM(u), ca.DM(ur)))
    np.testing.assert_allclose(ue, [ur[0] * np.cos(xe[2]) - u[0], ur[1] - u[1]], atol=1e-12)
    g = dm(error_dynamics(ca.DM(xe), ca.DM(u), ca.DM(ur)))
    np.testing.assert_allclose(g, [u[1] * xe[1] + ue[0], -u[1] * xe[0] + ur[0] * np.sin(xe[2]),
                                   ue[1]], atol=1e-9)


# --- measurements (7)-(10) -------------------------------------------------------------------


def landmarks_around(x: np.ndarray, rng: np.random.Generator, count: int) -> np.ndarray:
    """Place ``count`` landmarks between 0.5 m and 8 m from the robot, in random directions."""
    r = rng.uniform(0.5, 8.0, count)
    a = rng.uniform(-np.pi, np.pi, count)
    return x[:2] + np.column_stack([r * np.cos(a), r * np.sin(a)])


def stacked_measurement(x: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Return the stacked measurement (9) ``[phi, R_1, beta_1, ..., R_L, beta_L]``."""
    return np.concatenate([[x[2]], landmark_measurement_np(x, landmarks).reshape(-1)])


@settings(deadline=None)
@given(poses, st.integers(min_value=0, max_value=2**32 - 1))
def test_landmark_measurement_matches_its_definition(x, seed):
    landmarks = landmarks_around(x, np.random.default_rng(seed), 5)
    z = landmark_measurement_np(x, landmarks)
    assert z.shape == (5, 2)
    d = landmarks - x[:2]
    np.testing.assert_allclose(z[:, 0], np.linalg.norm(d, axis=1), rtol=1e-12)
    assert np.all((z[:, 1] > -np.pi) & (z[:, 1] <= np.pi))
    # The bearing is measured from the heading: rotating the heading by it points at l.
    direction = x[2] + z[:, 1]
    np.testing.assert_allclose(np.column_stack([np.cos(direction), np.sin(direction)]),
                               d / z[:, :1], atol=1e-9)


@settings(deadline=None)
@given(poses, st.integers(min_value=0, max_value=2**32 - 1))
def test_landmark_measurement_casadi_matches_numpy(x, seed):
    landmarks = landmarks_around(x, np.random.default_rng(seed), 3)
    num = landmark_measurement_np(x, landmarks)
    for lm, row in zip(landmarks, num):
        sym = dm(landmark_measurement(ca.DM(x), ca.DM(lm)))
        assert sym[0] == pytest.approx(row[0], rel=1e-12)
        assert angle_distance(sym[1], row[1]) < 1e-9


def test_heading_measurement_is_the_heading():
    assert heading_measurement(np.array([1.0, 2.0, -0.3])) == -0.3


@settings(deadline=None, max_examples=50)
@given(poses, st.integers(min_value=0, max_value=2**32 - 1), st.integers(1, 5))
def test_measurement_jacobian_matches_finite_differences(x, seed, count):
    landmarks = landmarks_around(x, np.random.default_rng(seed), count)
    H = measurement_jacobian_np(x, landmarks)
    assert H.shape == (1 + 2 * count, 3)
    h = 1e-6
    fd = np.zeros_like(H)
    bearing_rows = np.arange(2, 1 + 2 * count, 2)
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        diff = stacked_measurement(x + step, landmarks) - stacked_measurement(x - step, landmarks)
        diff[bearing_rows] = wrap_angle(diff[bearing_rows])
        fd[:, j] = diff / (2.0 * h)
    np.testing.assert_allclose(H, fd, atol=1e-6)


# --- noise models (11)-(14) and Table I ------------------------------------------------------


def test_motion_noise_variances_follow_equations_13_and_14():
    noise = MotionNoise((0.02, 0.005, 0.003, 0.04))
    # s_v^2 = a1 v^2 + a2 w^2 = 0.02 * 2.25 + 0.005 * 0.25; s_w^2 = a3 v^2 + a4 w^2.
    np.testing.assert_allclose(noise.variances(np.array([1.5, -0.5])),
                               [0.04625, 0.01675], rtol=1e-12)
    np.testing.assert_allclose(noise.covariance(np.array([1.5, -0.5])),
                               [[0.04625, 0.0], [0.0, 0.01675]], rtol=1e-12)


def test_motion_noise_defaults_are_table_1():
    assert MotionNoise().alpha == (0.01, 0.001, 0.001, 0.01)


@settings(deadline=None)
@given(st.tuples(*[st.floats(0.0, 1.0)] * 4), controls)
def test_motion_noise_symbolic_matches_numeric(alpha, u):
    noise = MotionNoise(alpha)
    np.testing.assert_allclose(dm(noise.covariance_ca(ca.DM(u))), noise.variances(u),
                               rtol=1e-12, atol=1e-300)


def test_motion_noise_vanishes_with_the_command():
    np.testing.assert_array_equal(MotionNoise().covariance(np.zeros(2)), np.zeros((2, 2)))


def test_sensor_noise_covariance_stacks_heading_then_range_bearing_pairs():
    noise = SensorNoise(sigma_heading=0.002, sigma_range=0.03, sigma_bearing=0.005)
    q = noise.covariance(2)
    np.testing.assert_allclose(np.diag(q), [4e-6, 9e-4, 2.5e-5, 9e-4, 2.5e-5], rtol=1e-12)
    np.testing.assert_array_equal(q, np.diag(np.diag(q)))
    np.testing.assert_allclose(noise.covariance(0), [[4e-6]], rtol=1e-12)


def test_sensor_noise_defaults_are_table_1():
    noise = SensorNoise()
    assert (noise.sigma_heading, noise.sigma_range, noise.sigma_bearing) == (0.001, 0.01, 0.001)

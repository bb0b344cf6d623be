"""The MHE (20)-(22): batch-exact with a whole-run window, a Kalman filter on a linear problem."""

from __future__ import annotations

import casadi as ca
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.ekf import Ekf, EkfConfig
from p3at_nmpc.estimation.mhe import MAX_CONTROL_SCALE, Mhe, MheConfig
from p3at_nmpc.estimation.models import linear_model
from p3at_nmpc.interfaces import Estimator, Measurement
from p3at_nmpc.model import MotionNoise, rk4, unicycle
from p3at_nmpc.plant import Plant, PlantConfig
import pytest


SHARED = SharedConfig()
DT = SHARED.dt
WIDE = 100.0  # control_bound_sigmas that never binds: the problem of the unbounded batch


def _command(k: int) -> np.ndarray:
    return np.array([0.4 + 0.2 * np.sin(0.3 * k), 0.3 * np.cos(0.2 * k)])


def _samples(n: int, seed: int = 4, shared: SharedConfig = SHARED,
             dropout: float = 0.3) -> list[Measurement]:
    """``n`` samples of the plant under :func:`_command`, some elements missing at random."""
    plant = Plant(shared, PlantConfig(rate=10.0))
    rng = np.random.default_rng(seed)
    samples = []
    for k in range(n):
        z = plant.measure(k * DT)
        keep = rng.random(len(z.landmark_ids)) > dropout
        heading = z.heading if rng.random() > dropout / 2 else np.nan
        samples.append(Measurement(t=z.t, heading=heading, landmark_ids=z.landmark_ids[keep],
                                   ranges=z.ranges[keep], bearings=z.bearings[keep]))
        plant.step(_command(k), DT)
    return samples


def _step(estimator: Estimator, k: int, z: Measurement) -> None:
    """Sample ``k``: predict from sample ``k - 1`` under its command, then correct."""
    if k:
        estimator.predict(_command(k - 1), DT)
    estimator.correct(z)


def _feed(estimator: Estimator, samples: list[Measurement]) -> None:
    for k, z in enumerate(samples):
        _step(estimator, k, z)


def _batch(samples: list[Measurement], shared: SharedConfig = SHARED) -> np.ndarray:
    """Return the full-information estimate (20) of every sample, solved here by ipopt."""
    n = len(samples)
    xs = [ca.SX.sym(f'x{k}', 3) for k in range(n)]
    us = [ca.SX.sym(f'u{k}', 2) for k in range(n - 1)]
    noise = MotionNoise(shared.alpha)
    e0 = xs[0] - np.array(shared.initial_estimate)
    cost = 0.5 * ca.sumsqr(e0 / np.sqrt(shared.initial_covariance))
    gaps = []
    for k, z in enumerate(samples):
        x = xs[k]
        if np.isfinite(z.heading):
            d = z.heading - x[2]
            cost += 0.5 * ca.atan2(ca.sin(d), ca.cos(d)) ** 2 / shared.sigma_heading ** 2
        for i, r, b in zip(z.landmark_ids, z.ranges, z.bearings):
            dx, dy = shared.landmarks_x[i] - x[0], shared.landmarks_y[i] - x[1]
            d = b - (ca.atan2(dy, dx) - x[2])
            cost += 0.5 * ((ca.sqrt(dx ** 2 + dy ** 2) - r) ** 2 / shared.sigma_range ** 2
                           + ca.atan2(ca.sin(d), ca.cos(d)) ** 2 / shared.sigma_bearing ** 2)
        if k < n - 1:
            u_cmd = _command(k)
            cost += 0.5 * ca.sumsqr((us[k] - u_cmd) / np.sqrt(noise.variances(u_cmd)))
            gaps.append(xs[k + 1] - rk4(unicycle, x, us[k], DT))
    w = ca.vertcat(*xs, *us)
    solver = ca.nlpsol('batch', 'ipopt', {'x': w, 'f': cost, 'g': ca.vertcat(*gaps)},
                       {'print_time': False, 'ipopt': {'print_level': 0, 'sb': 'yes',
                                                       'tol': 1e-12}})
    guess = [np.array(shared.initial_estimate)]
    for k in range(n - 1):
        guess.append(np.array(rk4(unicycle, guess[-1], _command(k), DT)).reshape(-1))
    w0 = np.concatenate(guess + [_command(k) for k in range(n - 1)])
    sol = solver(x0=w0, lbg=0.0, ubg=0.0)
    assert solver.stats()['success']
    return np.array(sol['x'][:3 * n]).reshape(n, 3)


def test_the_mhe_is_an_estimator():
    assert isinstance(Mhe(SHARED), Estimator)


@pytest.mark.parametrize('solver', ['ipopt', 'fatrop', 'rti'])
def test_a_whole_run_window_solved_to_convergence_equals_the_batch_estimate(solver):
    samples = _samples(20)
    mhe = Mhe(SHARED, MheConfig(window=2.5, solver=solver, control_bound_sigmas=WIDE))
    _feed(mhe, samples)
    for _ in range(8 if solver == 'rti' else 0):
        mhe.iterate()
    t, xs, _ = mhe.trajectory()
    assert np.allclose(t, [z.t for z in samples])
    assert np.abs(xs - _batch(samples)).max() < 1e-6


def test_before_the_window_fills_a_short_window_serves():
    samples = _samples(11)
    short, long_ = Mhe(SHARED), Mhe(SHARED, MheConfig(window=2.0))
    first, ekf = Mhe(SHARED), Ekf(SHARED)
    first.correct(samples[0])
    ekf.correct(samples[0])
    assert np.allclose(first.estimate()[0], ekf.estimate()[0], atol=1e-12)
    assert np.allclose(first.estimate()[1], ekf.estimate()[1], rtol=1e-9)
    for k, z in enumerate(samples):
        _step(short, k, z)
        _step(long_, k, z)
        assert np.allclose(short.estimate()[0], long_.estimate()[0], atol=1e-9), k
        assert np.allclose(short.estimate()[1], long_.estimate()[1], rtol=1e-6), k
    assert short.window.full and not long_.window.full


LINEAR = SharedConfig(landmarks_x=(-4.0, -5.0, -6.0, -7.0), landmarks_y=(4.0, 4.0, -4.0, -4.0))
A_LIN = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, -0.1], [0.0, 0.0, 0.0]])
B_LIN = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]])


def test_on_a_linear_problem_the_mhe_is_the_kalman_filter_and_its_arrival_weight_the_ekfs():
    """
    The EKF equals the textbook Kalman filter on this problem (test_ekf.py).

    The truth is driven with a control noise unlike the model's (so that the arrival update
    works away from its prediction); the innovation gate, which would refuse some of it, is
    off.
    """
    model = linear_model(A_LIN, B_LIN)
    mhe = Mhe(LINEAR, MheConfig(window=0.5, control_bound_sigmas=WIDE, innovation_gate=0.0),
              model=model)
    ekf = Ekf(LINEAR, EkfConfig(innovation_gate=0.0), model=model)
    rng = np.random.default_rng(5)
    x = np.array(LINEAR.initial_pose)
    priors = {}
    landmarks = np.column_stack([LINEAR.landmarks_x, LINEAR.landmarks_y])
    for k in range(30):
        if k:
            u = _command(k - 1)
            mhe.predict(u, DT)
            ekf.predict(u, DT)
            x = x + DT * (A_LIN @ x + B_LIN @ (u + 0.05 * rng.standard_normal(2)))
        priors[k] = ekf.estimate()
        ids = np.flatnonzero(rng.random(4) < 0.6)
        rb = x[:2] - landmarks[ids] + 0.01 * rng.standard_normal((len(ids), 2))
        z = Measurement(t=k * DT, heading=x[2] + 0.001 * rng.standard_normal(),
                        landmark_ids=ids, ranges=rb[:, 0], bearings=rb[:, 1])
        mhe.correct(z)
        ekf.correct(z)
        assert np.allclose(mhe.estimate()[0], ekf.estimate()[0], atol=1e-9), k
        assert np.allclose(mhe.estimate()[1], ekf.estimate()[1], rtol=1e-6, atol=1e-14), k
        win = mhe.window
        oldest = int(round(win.t[win.oldest] / DT))
        x_bar, pi = win.prior[:3], win.prior[3:].reshape(3, 3)
        assert np.allclose(x_bar, priors[oldest][0], atol=1e-9), k
        assert np.allclose(pi, priors[oldest][1], rtol=1e-6, atol=1e-14), k
    assert win.full and oldest > 0


def test_on_the_robot_the_arrival_weight_stays_close_to_the_ekf_covariance():
    samples = _samples(60, dropout=0.0)
    mhe, ekf = Mhe(SHARED), Ekf(SHARED)
    priors = {}
    for k, z in enumerate(samples):
        if k:
            mhe.predict(_command(k - 1), DT)
            ekf.predict(_command(k - 1), DT)
        priors[k] = ekf.estimate()[1]
        mhe.correct(z)
        ekf.correct(z)
        if k > 20:
            win = mhe.window
            pi = win.prior[3:].reshape(3, 3)
            ekf_pi = priors[int(round(win.t[win.oldest] / DT))]
            assert np.allclose(np.diag(pi), np.diag(ekf_pi), rtol=0.05), k
            assert np.allclose(mhe.estimate()[1], ekf.estimate()[1], rtol=0.05, atol=1e-9), k


@pytest.mark.parametrize('solver', ['ipopt', 'fatrop'])
def test_soft_bounds_the_rti_converges_to_the_converged_estimate_of_the_same_cost(solver):
    """
    With a reach of 1 sigma the soft bounds act; iterated, the RTI reaches the NLP's optimum.

    The RTI takes the Huber cost by reweighting (its fixed point is the optimum); ipopt and
    fatrop solve it exactly.  Beyond the reach a real control is allowed, at a linear cost.
    """
    rti = Mhe(SHARED, MheConfig(control_bound_sigmas=1.0))
    ref = Mhe(SHARED, MheConfig(control_bound_sigmas=1.0, solver=solver))
    samples = _samples(8, dropout=0.0)
    _feed(rti, samples)
    _feed(ref, samples)
    assert rti.soft_steps > 0 and ref.status == 'converged'
    for _ in range(20):
        rti.iterate()
    _, xs, us = rti.trajectory()
    _, xs_ref, us_ref = ref.trajectory()
    assert np.abs(xs - xs_ref).max() < 1e-7
    assert np.abs(us - us_ref).max() < 1e-6
    noise = MotionNoise(SHARED.alpha)
    reach = np.array([np.sqrt(noise.variances(_command(k))) for k in range(len(us))])
    commands = np.array([_command(k) for k in range(len(us))])
    assert np.any(np.abs(us - commands) > 1.5 * reach)


@pytest.mark.parametrize('solver', ['ipopt', 'rti'])
def test_out_of_order_samples_are_placed_by_their_stamps(solver):
    samples = _samples(9)
    s3, s5 = samples[3], samples[5]
    config = MheConfig(solver=solver)
    shuffled = Mhe(SHARED, config)
    _feed(shuffled, samples[:3])
    # sample 3 arrives in two halves, its landmarks after sample 4 ...
    _step(shuffled, 3, Measurement(t=s3.t, heading=s3.heading))
    _step(shuffled, 4, samples[4])
    shuffled.correct(Measurement(t=s3.t, landmark_ids=s3.landmark_ids, ranges=s3.ranges,
                                 bearings=s3.bearings))
    # ... and sample 5 after sample 6, so the node of 6 was predicted under command 4
    shuffled.predict(_command(4), 2 * DT)
    shuffled.correct(samples[6])
    shuffled.correct(s5)
    # in order, with the command that the split interval kept
    twin = Mhe(SHARED, config)
    _feed(twin, samples[:6])
    twin.predict(_command(4), DT)
    twin.correct(samples[6])
    for k in (7, 8):
        _step(shuffled, k, samples[k])
        _step(twin, k, samples[k])
    for _ in range(6 if solver == 'rti' else 0):
        shuffled.iterate()
        twin.iterate()
    t, xs, _ = shuffled.trajectory()
    assert np.allclose(t, [z.t for z in samples])
    assert np.abs(xs - twin.trajectory()[1]).max() < 1e-7
    assert shuffled.stats.measurements_dropped == 0


def test_a_sample_older_than_the_window_is_dropped_and_counted():
    samples = _samples(15)
    mhe = Mhe(SHARED)
    _feed(mhe, samples)
    before = mhe.estimate()
    mhe.correct(samples[2])
    assert mhe.stats.measurements_dropped == 1
    assert np.array_equal(mhe.estimate()[0], before[0])


@pytest.mark.parametrize('deviation, scale', [(np.inf, MAX_CONTROL_SCALE),
                                              (1e300, MAX_CONTROL_SCALE), (np.nan, 1.0),
                                              (4.0, 4.0)])
def test_the_control_noise_adaptation_is_bounded(deviation, scale):
    # Found by the fuzzing: landmarks 1e-63 m apart gave control deviations of 1e300 and
    # more, and the adapted scale (their median) reached /diagnostics as inf.
    mhe = Mhe(SharedConfig())
    n = mhe.layout.n_intervals
    mhe._watch_actuators(np.full((len(mhe.window.rows), 2), deviation), n)
    assert mhe.actuator_fault
    np.testing.assert_array_equal(mhe.control_scale, [scale, scale])

"""
The Kalman steps of (22), evaluated numerically and compared with the textbook's matrices.

Each step is built on CasADi symbols and evaluated at numbers; the reference is numpy's
batch formula (``K = S H^T (H S H^T + R)^-1``) over the measured rows only.
"""

import math

import casadi as ca
import numpy as np
from p3at_nmpc.estimation.kalman import (information_update, innovations,
                                         measurement_update, time_update)
import pytest

RNG = np.random.default_rng(5)
NY = 5
WRAPPED = (True, False, True, False, True)


def _spd(n: int, scale: float = 1.0) -> np.ndarray:
    a = RNG.normal(size=(n, n))
    return scale * (a @ a.T + n * np.eye(n))


def _evaluate(build, *values):
    """Evaluate ``build(*symbols)`` at ``values`` (each a numpy array), return numpy arrays."""
    symbols = [ca.SX.sym(f'a{i}', *np.atleast_2d(v).T.shape if np.ndim(v) == 1 else
                         np.shape(v)) for i, v in enumerate(values)]
    outputs = build(*symbols)
    fn = ca.Function('f', symbols, list(outputs))
    result = fn(*[ca.DM(v) for v in values])
    return [np.array(o) for o in (result if isinstance(result, (list, tuple)) else [result])]


def test_the_time_update_propagates_mean_and_covariance_through_g_and_v():
    f, dx, du = RNG.normal(size=3), RNG.normal(size=3), RNG.normal(size=2)
    G, V = RNG.normal(size=(3, 3)), RNG.normal(size=(3, 2))
    sigma, p_var = _spd(3), np.array([0.04, 0.09])
    mean, cov = _evaluate(time_update, f, G, V, dx, du, sigma, p_var)
    np.testing.assert_allclose(mean.ravel(), f + G @ dx + V @ du, atol=1e-12)
    np.testing.assert_allclose(cov, G @ sigma @ G.T + V @ np.diag(p_var) @ V.T, rtol=1e-12)
    np.testing.assert_array_equal(cov, cov.T)


def test_innovations_wrap_the_angle_rows_only():
    z = np.array([math.pi - 0.05, 10.0, -math.pi + 0.05, 3.0, 0.2])
    h = np.array([-math.pi + 0.05, 2.0 * math.pi + 9.0, math.pi - 0.05, 1.0, 0.1])
    (y,) = _evaluate(lambda z, h: [innovations(z, h, WRAPPED)], z, h)
    np.testing.assert_allclose(y.ravel(), [-0.1, 1.0 - 2.0 * math.pi, 0.1, 2.0, 0.1],
                               atol=1e-12)


def _case():
    h, z = RNG.normal(size=NY), RNG.normal(size=NY)
    H = RNG.normal(size=(NY, 3))
    dx, sigma = RNG.normal(size=3) * 0.1, _spd(3, 0.01)
    r = np.array([1e-4, 4e-4, 1e-4, 9e-4, 1e-4])
    return h, H, dx, sigma, z, r


def _textbook(h, H, dx, sigma, z, r, rows):
    """Return the batch update over ``rows``, innovations wrapped, about ``dx``."""
    y = z - h
    y[list(WRAPPED)] = np.remainder(y[list(WRAPPED)] + math.pi, 2 * math.pi) - math.pi
    Hr, yr = H[rows], (y - H @ dx)[rows]
    K = sigma @ Hr.T @ np.linalg.inv(Hr @ sigma @ Hr.T + np.diag(r[rows]))
    return dx + K @ yr, (np.eye(3) - K @ Hr) @ sigma


@pytest.mark.parametrize('update', [measurement_update, information_update])
@pytest.mark.parametrize('mask', [[1, 1, 1, 1, 1], [1, 0, 0, 1, 1], [0, 1, 1, 0, 0]])
def test_an_update_of_the_measured_rows_is_the_textbook_kalman_update(update, mask):
    h, H, dx, sigma, z, r = _case()
    valid = np.ones(NY)
    out = _evaluate(lambda *a: update(*a, WRAPPED)[:2], h, H, valid, dx, sigma, z,
                    np.array(mask, float), r)
    want_dx, want_sigma = _textbook(h, H, dx, sigma, z, r, np.flatnonzero(mask))
    np.testing.assert_allclose(out[0].ravel(), want_dx, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(out[1], want_sigma, rtol=1e-7, atol=1e-14)
    np.testing.assert_array_equal(out[1], out[1].T)


@pytest.mark.parametrize('update', [measurement_update, information_update])
def test_unmeasured_or_invalid_rows_leave_the_estimate_exactly_alone(update):
    h, H, dx, sigma, z, r = _case()
    for valid, mask in ((np.ones(NY), np.zeros(NY)), (np.zeros(NY), np.ones(NY))):
        z_bad = z.copy()
        z_bad[:] = 1e6  # whatever an unused row holds does not matter
        out = _evaluate(lambda *a: update(*a, WRAPPED)[:2], h, H, valid, dx, sigma, z_bad,
                        mask, r)
        np.testing.assert_allclose(out[0].ravel(), dx, rtol=0, atol=1e-15)
        np.testing.assert_allclose(out[1], sigma, rtol=1e-12)


def test_the_information_form_returns_the_prior_s_inverse_for_the_smoother():
    h, H, dx, sigma, z, r = _case()
    out = _evaluate(lambda *a: information_update(*a, WRAPPED), h, H, np.ones(NY), dx,
                    sigma, z, np.ones(NY), r)
    np.testing.assert_allclose(out[2], np.linalg.inv(sigma), rtol=1e-10)
    # the posterior information is the prior's plus H^T R^-1 H
    np.testing.assert_allclose(np.linalg.inv(out[1]),
                               np.linalg.inv(sigma) + H.T @ np.diag(1 / r) @ H, rtol=1e-8)


@pytest.mark.parametrize('update', [measurement_update, information_update])
def test_a_measurement_never_adds_uncertainty(update):
    h, H, dx, sigma, z, r = _case()
    out = _evaluate(lambda *a: update(*a, WRAPPED)[:2], h, H, np.ones(NY), dx, sigma, z,
                    np.array([1.0, 0, 1, 1, 0]), r)
    assert np.linalg.eigvalsh(sigma - out[1]).min() > -1e-15  # S - S+ is semi-definite
    assert np.linalg.eigvalsh(out[1]).min() > 0.0

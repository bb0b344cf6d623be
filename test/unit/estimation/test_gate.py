"""
The innovation gate: each group's distance from the prediction, and the groups it refuses.

A group is the heading, or one landmark's range and bearing; its distance is the squared
Mahalanobis distance ``y^T (H P H^T + Q)^-1 y``, compared here with numpy's, group by group,
at the paper's landmarks.
"""

import math

import casadi as ca
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.gate import gate_function, gated_mask, InnovationGate
from p3at_nmpc.estimation.models import landmark_positions, noise_parameters, UNICYCLE
from p3at_nmpc.model import landmark_measurement_np, measurement_jacobian_np
import pytest

SHARED = SharedConfig()
LANDMARKS = landmark_positions(SHARED).reshape(-1, 2)
X = np.array([1.0, 0.5, 0.3])
SIGMA = np.diag([0.01, 0.02, 0.001]) + 0.002


def _sample(offsets: np.ndarray) -> np.ndarray:
    """Return the exact measurement (9) at X plus ``offsets``."""
    h = np.concatenate([[X[2]], landmark_measurement_np(X, LANDMARKS).ravel()])
    return h + offsets


def _numpy_d2(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    h = np.concatenate([[X[2]], landmark_measurement_np(X, LANDMARKS).ravel()])
    H = measurement_jacobian_np(X, LANDMARKS)
    pair = [SHARED.sigma_range ** 2, SHARED.sigma_bearing ** 2]
    r = np.array([SHARED.sigma_heading ** 2] + pair * 4)
    y = values - h
    y[0::2] = np.remainder(y[0::2] + math.pi, 2 * math.pi) - math.pi  # heading, bearings
    out = []
    for rows in [[0]] + [[1 + 2 * i, 2 + 2 * i] for i in range(4)]:
        rows = [k for k in rows if mask[k]]
        if not rows:
            out.append(0.0)
            continue
        s = H[rows] @ SIGMA @ H[rows].T + np.diag(r[rows])
        out.append(float(y[rows] @ np.linalg.solve(s, y[rows])))
    return np.array(out)


@pytest.fixture(scope='module')
def gate():
    """Return the gate at the paper's noise and landmarks, at 3 sigma."""
    g = InnovationGate(UNICYCLE, 4)
    g.configure(SHARED, 3.0)
    return g


@pytest.mark.parametrize('mask', [np.ones(9), np.array([1, 1, 1, 0, 0, 1, 0, 0, 1.0]),
                                  np.array([0, 0, 0, 1, 1, 0, 0, 0, 0.0])])
def test_each_group_s_distance_is_its_own_mahalanobis_distance(gate, mask):
    offsets = np.array([0.02, 0.05, -0.01, 0.3, 0.02, -0.1, 0.0, 0.02, 0.03])
    values = _sample(offsets)
    d2 = gate.distances(X, SIGMA, values, mask)
    np.testing.assert_allclose(d2, _numpy_d2(values, mask), rtol=1e-9, atol=1e-12)
    assert d2.shape == (5,)


def test_an_unmeasured_group_is_at_distance_zero_whatever_its_values(gate):
    values = _sample(np.zeros(9))
    values[3:5] = 1e9
    mask = np.ones(9)
    mask[3:5] = 0.0
    assert gate.distances(X, SIGMA, values, mask)[2] == 0.0


def test_a_bearing_across_the_cut_is_near_not_two_pi_away(gate):
    x = np.array([5.0, 4.0, math.pi])  # landmark 0 at (4, 4): bearing 0 from heading pi
    h = np.concatenate([[x[2]], landmark_measurement_np(x, LANDMARKS).ravel()])
    values = h.copy()
    values[2] = values[2] - 2 * math.pi + 1e-4  # the same bearing written a turn away
    d2 = gate.distances(x, SIGMA, values, np.ones(9))
    assert d2[1] < 1.0


def test_the_gate_refuses_groups_beyond_it_and_no_gate_refuses_nothing(gate):
    assert gate.gate2 == 9.0
    d2 = np.array([8.9, 9.0, 9.1, math.nan, math.inf])
    np.testing.assert_array_equal(gate.beyond(d2), [False, False, True, True, True])
    free = InnovationGate(UNICYCLE, 4)
    free.configure(SHARED, 0.0)
    assert free.gate2 == -1.0 and not free.beyond(d2).any()


def _gated(d2, mask, gate2):
    d = ca.SX.sym('d2', 5)
    m = ca.SX.sym('mask', 9)
    g = ca.SX.sym('gate2')
    kept, refused = gated_mask(d, m, g)
    fn = ca.Function('g', [d, m, g], [kept, refused])
    kept, refused = fn(d2, mask, gate2)
    return np.array(kept).ravel(), float(refused)


def test_the_symbolic_gate_drops_both_rows_of_a_refused_landmark():
    mask = np.array([1, 1, 1, 1, 0, 1, 1, 1, 1.0])
    kept, refused = _gated([1.0, 30.0, 2.0, math.nan, 9.0], mask, 9.0)
    np.testing.assert_array_equal(kept, [1, 0, 0, 1, 0, 0, 0, 1, 1])
    assert refused == 2  # landmark 0 (30 > 9) and landmark 2 (NaN: beyond any gate)
    kept, refused = _gated([1e9] * 5, mask, -1.0)
    np.testing.assert_array_equal(kept, mask)
    assert refused == 0


def test_the_function_takes_noise_and_landmarks_as_parameters():
    fn = gate_function(UNICYCLE, 4)
    assert fn.name_in() == ['x', 'sigma', 'z', 'mask', 'landmarks', 'noise']
    values = _sample(np.array([0.0, 0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    loud = SharedConfig(sigma_range=0.1)
    quiet = np.array(fn(X, SIGMA.ravel(), values, np.ones(9), landmark_positions(SHARED),
                        noise_parameters(SHARED, 1.0))).ravel()
    noisy = np.array(fn(X, SIGMA.ravel(), values, np.ones(9), landmark_positions(SHARED),
                        noise_parameters(loud, 1.0))).ravel()
    assert noisy[1] < quiet[1]  # a noisier range: the same residual is nearer

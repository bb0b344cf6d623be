"""
The MHE problem's Functions, evaluated on parameter vectors written by hand in its layout.

The NLP's cost and gaps are compared with (20)-(21) written in numpy; the real-time
iteration is checked on a linear model, where one Gauss-Newton step must reach the optimum
(a point where the dynamics hold and the cost's gradient lies in their span); the arrival
update against the EKF's prediction (22).
"""

import math

import casadi as ca
import numpy as np
from p3at_nmpc.estimation.mhe_problem import (marginalise_function, MheLayout, nlp,
                                              rti_function, soft_variances)
from p3at_nmpc.estimation.models import linear_model, N_NOISE, UNICYCLE
from p3at_nmpc.model import landmark_measurement_np, MotionNoise, rk4_np
import pytest

N, L = 3, 2
LAYOUT = MheLayout(N, L)
LANDMARKS = np.array([[4.0, 4.0], [-4.0, 2.0]])
#: [s_phi, s_R, s_beta, a1..a4, floor]
NOISE = np.array([0.001, 0.01, 0.001, 0.01, 0.001, 0.001, 0.01, 1e-8])
R = np.array([NOISE[0] ** 2] + [NOISE[1] ** 2, NOISE[2] ** 2] * L)
A_LIN = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, -0.1], [0.0, 0.0, 0.0]])
B_LIN = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]])


def test_the_layout_counts_what_the_problem_holds():
    assert LAYOUT.ny == 1 + 2 * L == 5
    assert LAYOUT.nw == 5 * N + 3  # x_0, u_0, ..., u_{N-1}, x_N
    assert LAYOUT.node_width == 2 * 5 + 2 + 1  # z, mask, u_cmd, dt
    assert LAYOUT.header == 3 + 9 + 2 * L + N_NOISE + 1 + 2 + 1
    assert LAYOUT.np == LAYOUT.header + (N + 1) * LAYOUT.node_width
    assert MheLayout(0, 4).np == MheLayout(0, 4).header + MheLayout(0, 4).node_width


def _parameters(x_bar, pi, z, mask, u_cmd, dt, c=3.0, scale=(1.0, 1.0), gate2=-1.0):
    """Write ``p`` in the order the layout documents: header, then one block per node."""
    header = [x_bar, np.asarray(pi).ravel(order='F'), LANDMARKS.ravel(), NOISE, [c], scale,
              [gate2]]
    nodes = [np.concatenate([z[k], mask[k], u_cmd[k], [dt[k]]]) for k in range(N + 1)]
    p = np.concatenate([np.concatenate(header)] + nodes)
    assert p.size == LAYOUT.np
    return p


def _w(xs, us):
    return np.concatenate([np.concatenate([xs[k], us[k]]) for k in range(N)] + [xs[N]])


def _case(c=3.0, gate2=-1.0, noise_scale=1.0, seed=11):
    """Return a window on the unicycle: states near a path, commands, samples, masks."""
    rng = np.random.default_rng(seed)
    truth = [np.array([0.5, -0.3, 0.4])]
    u_cmd = [np.array([0.5 + 0.1 * k, 0.3 - 0.2 * k]) for k in range(N)] + [np.zeros(2)]
    dt = [0.1, 0.12, 0.08, 0.0]
    for k in range(N):
        truth.append(rk4_np(truth[k], u_cmd[k], dt[k]))
    z, mask = [], []
    for k, x in enumerate(truth):
        h = np.concatenate([[x[2]], landmark_measurement_np(x, LANDMARKS).ravel()])
        z.append(h + noise_scale * rng.normal(size=5) * np.sqrt(R))
        mask.append(np.array([1, 1, 1, k % 2, k % 2], dtype=float))
    xs = [x + rng.normal(size=3) * [0.01, 0.01, 0.003] for x in truth]
    us = [u + rng.normal(size=2) * [0.02, 0.04] for u in u_cmd[:N]]
    p = _parameters(truth[0] + [0.02, -0.01, 0.005], np.diag([0.01, 0.01, 0.004]), z, mask,
                    u_cmd, dt, c=c, gate2=gate2)
    return _w(xs, us), p, (xs, us, z, mask, u_cmd, dt)


def _numpy_cost(xs, us, z, mask, u_cmd, dt, x_bar, pi, c, scale=(1.0, 1.0)):
    """(20) with the soft control bounds, halved, angle residuals wrapped; and (21)'s gaps."""
    cost = 0.0
    for k in range(N + 1):
        h = np.concatenate([[xs[k][2]], landmark_measurement_np(xs[k], LANDMARKS).ravel()])
        y = z[k] - h
        y[0::2] = np.remainder(y[0::2] + math.pi, 2 * math.pi) - math.pi
        cost += 0.5 * np.sum(mask[k] * y ** 2 / R)
    gaps = []
    for k in range(N):
        p_var = np.maximum(MotionNoise(tuple(NOISE[3:7])).variances(u_cmd[k]), NOISE[7])
        ratio = np.abs(us[k] - u_cmd[k]) / np.sqrt(p_var * np.asarray(scale))
        cost += np.sum(np.where(ratio <= c, 0.5 * ratio ** 2, c * ratio - 0.5 * c ** 2))
        gaps.append(xs[k + 1] - rk4_np(xs[k], us[k], dt[k]))
    e = xs[0] - x_bar
    cost += 0.5 * e @ np.linalg.solve(pi, e)
    return cost, np.concatenate(gaps)


@pytest.mark.parametrize('c', [3.0, 0.5])  # 0.5: some controls beyond the reach
def test_the_nlp_is_20_and_21_with_soft_control_bounds(c):
    w, p, (xs, us, z, mask, u_cmd, dt) = _case(c=c)
    problem = nlp(UNICYCLE, LAYOUT)
    fn = ca.Function('fg', [problem['x'], problem['p']], [problem['f'], problem['g']])
    f, g = (np.array(v).ravel() for v in fn(w, p))
    x_bar = p[:3]
    pi = p[3:12].reshape(3, 3, order='F')
    cost, gaps = _numpy_cost(xs, us, z, mask, u_cmd, dt, x_bar, pi, c)
    assert f[0] == pytest.approx(cost, rel=1e-10)
    beyond = [np.abs(us[k] - u_cmd[k]) / np.sqrt(np.maximum(MotionNoise(
        tuple(NOISE[3:7])).variances(u_cmd[k]), NOISE[7])) > c for k in range(N)]
    assert np.any(beyond) == (c < 1.0)  # the small reach puts the Huber term to work
    np.testing.assert_allclose(g, gaps, atol=1e-12)


def test_soft_variances_weigh_a_deviation_as_the_huber_cost_does():
    p_var = np.array([0.04, 0.01])
    for deviation, c in (([0.1, -0.05], 3.0), ([0.9, -0.5], 2.0), ([0.0, 0.0], 1.0)):
        deviation = np.array(deviation)
        got = np.array(ca.DM(soft_variances(ca.DM(p_var), ca.DM(deviation), c))).ravel()
        sigma = np.sqrt(p_var)
        inside = np.abs(deviation) <= c * sigma
        np.testing.assert_allclose(got[inside], p_var[inside])
        # beyond the reach deviation / variance is the Huber slope c / sigma
        np.testing.assert_allclose((np.abs(deviation) / got)[~inside], (c / sigma)[~inside])


def _rti(model, w, p, layout=LAYOUT):
    fn = rti_function(model, layout)
    out = fn(w, p)
    return [np.array(v).ravel() for v in out]


def _linear_case():
    """Return a window of the linear model: its optimum is one Gauss-Newton step away."""
    rng = np.random.default_rng(12)
    model = linear_model(A_LIN, B_LIN)
    truth = [np.array([5.0, 3.0, 0.2])]
    u_cmd = [np.array([0.5, 0.2 * k]) for k in range(N)] + [np.zeros(2)]
    dt = [0.1] * N + [0.0]
    for k in range(N):
        truth.append(truth[k] + dt[k] * (A_LIN @ truth[k] + B_LIN @ u_cmd[k]))
    z = [np.concatenate([[x[2]], (x[:2] - LANDMARKS).ravel()]) + rng.normal(size=5) * 0.01
         for x in truth]
    mask = [np.array([1, 1, 1, 0, 0.0]), np.ones(5), np.array([0, 1, 1, 1, 1.0]), np.ones(5)]
    p = _parameters(truth[0] + 0.05, np.diag([0.1, 0.1, 0.1]), z, mask, u_cmd, dt, c=1e3)
    w = _w([x + 0.3 for x in truth], [u - 0.1 for u in u_cmd[:N]])
    return model, w, p


def test_on_a_linear_model_one_step_reaches_the_optimum():
    model, w, p = _linear_case()
    w1, sigma_n, _, beyond, refused, _, definite = _rti(model, w, p)
    assert np.abs(w1 - w).max() > 0.1  # it started far from the optimum
    problem = nlp(model, LAYOUT)
    grad = ca.Function('kkt', [problem['x'], problem['p']],
                       [ca.gradient(problem['f'], problem['x']),
                        ca.jacobian(problem['g'], problem['x']), problem['g']])
    gradient, jacobian, gaps = (np.array(v) for v in grad(w1, p))
    np.testing.assert_allclose(gaps.ravel(), 0.0, atol=1e-10)  # (21) holds
    multipliers = np.linalg.lstsq(jacobian.T, -gradient.ravel(), rcond=None)[0]
    stationarity = jacobian.T @ multipliers + gradient.ravel()
    assert np.abs(stationarity).max() < 1e-6 * max(1.0, np.abs(gradient).max())
    w2 = _rti(model, w1, p)[0]
    np.testing.assert_allclose(w2, w1, atol=1e-9)  # a fixed point: nothing left to gain
    assert (beyond[0], refused[0], definite[0]) == (0.0, 0.0, 1.0)
    sigma = sigma_n.reshape(3, 3)
    np.testing.assert_allclose(sigma, sigma.T, atol=1e-15)
    assert np.linalg.eigvalsh(sigma).min() > 0.0


def test_the_newest_node_s_absurd_landmark_is_gated_and_changes_nothing():
    w, p, (xs, us, z, mask, u_cmd, dt) = _case(gate2=25.0)
    base = LAYOUT.header + N * LAYOUT.node_width  # the newest node's block
    bad = p.copy()
    bad[base + 3] = 1e6  # landmark 1's range (mask on: N is odd)
    assert bad[base + LAYOUT.ny + 3] == 1.0
    cut = p.copy()
    cut[base + LAYOUT.ny + 3:base + LAYOUT.ny + 5] = 0.0  # the same node without it
    w_bad, _, _, _, refused, d2, _ = _rti(UNICYCLE, w, bad)
    w_cut, *_ = _rti(UNICYCLE, w, cut)
    assert refused[0] == 1.0 and d2[2] > 25.0 and d2[:2].max() < 25.0
    np.testing.assert_allclose(w_bad, w_cut, atol=1e-12)
    ungated = bad.copy()
    ungated[LAYOUT.header - 1] = -1.0  # gate^2 < 0: no gate
    w_free, _, _, _, refused, _, _ = _rti(UNICYCLE, w, ungated)
    assert refused[0] == 0.0 and np.abs(w_free - w_cut).max() > 1.0


def test_the_deviations_are_the_new_controls_in_units_of_14():
    w, p, (xs, us, z, mask, u_cmd, dt) = _case(c=0.5, noise_scale=30.0)
    w1, _, deviation, beyond, _, _, _ = _rti(UNICYCLE, w, p)
    new_u = [w1[5 * k + 3:5 * k + 5] for k in range(N)]
    nominal = [np.maximum(MotionNoise(tuple(NOISE[3:7])).variances(u_cmd[k]), NOISE[7])
               for k in range(N)]
    expected = np.concatenate([(new_u[k] - u_cmd[k]) ** 2 / nominal[k] for k in range(N)])
    np.testing.assert_allclose(deviation, expected, rtol=1e-9)
    assert beyond[0] == sum(expected.reshape(N, 2).max(axis=1) > 0.5 ** 2)
    assert beyond[0] > 0  # the case is built to reach beyond


def _jacobian(fun, x, eps=1e-6):
    return np.column_stack([(fun(x + eps * e) - fun(x - eps * e)) / (2 * eps)
                            for e in np.eye(len(x))])


def test_the_arrival_update_is_the_ekf_step_22_at_the_estimate():
    fn = marginalise_function(UNICYCLE, L)
    x_bar, pi = np.array([0.5, -0.3, 0.4]), np.diag([0.01, 0.02, 0.003])
    u_cmd, dt = np.array([0.6, 0.3]), 0.1
    layout0 = MheLayout(0, L)
    node = np.zeros(layout0.node_width)
    node[2 * 5:2 * 5 + 2], node[2 * 5 + 2] = u_cmd, dt
    soft = np.array([1e3, 1.0, 1.0])
    prior = np.concatenate([x_bar, pi.ravel()])
    out = np.array(fn(x_bar, u_cmd, prior, node, LANDMARKS.ravel(), NOISE, soft)).ravel()
    G = _jacobian(lambda x: rk4_np(x, u_cmd, dt), x_bar)
    V = _jacobian(lambda u: rk4_np(x_bar, u, dt), u_cmd)
    P = np.diag(MotionNoise(tuple(NOISE[3:7])).variances(u_cmd))
    np.testing.assert_allclose(out[:3], rk4_np(x_bar, u_cmd, dt), atol=1e-12)
    np.testing.assert_allclose(out[3:].reshape(3, 3), G @ pi @ G.T + V @ P @ V.T, rtol=1e-6)
    # a measurement of the leaving node shrinks what is carried forward
    node[:5] = np.concatenate([[x_bar[2]], landmark_measurement_np(x_bar, LANDMARKS).ravel()])
    node[5:10] = 1.0
    measured = np.array(fn(x_bar, u_cmd, prior, node, LANDMARKS.ravel(), NOISE, soft)).ravel()
    np.testing.assert_allclose(measured[:3], out[:3], atol=1e-12)  # the residual is zero
    gap = out[3:].reshape(3, 3) - measured[3:].reshape(3, 3)
    assert np.linalg.eigvalsh(gap).min() > 0.0

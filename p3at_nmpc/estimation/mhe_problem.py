"""
The MHE problem (20)-(21), built once as structured CasADi Functions.

Decision vector ``w = [x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N]``: the window's states and real
controls (multiple shooting).  Parameter vector ``p`` (:class:`MheLayout`): the arrival mean
and weight ``x_bar, Pi``, the landmark positions, the noise vector
(:mod:`p3at_nmpc.estimation.models`), the reach ``c``, the control-noise scale ``s`` (one
per control), the squared innovation gate, and per node ``k`` its measurement ``z_k``, mask,
command ``u_cmd,k`` and interval ``dt_k`` to the next node.  A missing landmark or a short
window only changes ``p``; nothing is rebuilt per sample.

Cost (20): ``sum rho(u_k - u_cmd,k) + sum ||Z_k - h(x_k)||^2_{Q^-1}
+ ||x_0 - x_bar||^2_{Pi^-1}`` (halved), angle residuals wrapped, subject to the dynamics
(21) ``x_{k+1} - F(x_k, u_k, dt_k) = 0``.  The control term is the paper's
``||u_k - u_cmd,k||^2_{P_k^-1}`` within the noise's reach ``|u - u_cmd| <= c sigma`` and grows
linearly beyond it (per control, a Huber cost: the quadratic with a soft L1 bound whose slope
matches at the bound), ``sigma^2 = s P_k`` from (14) at the command (floored).  The bounds
(21) of the paper are soft here on purpose: a hard bound at the noise's reach makes an
actuator fault (real controls far from the commands) unexplainable, and the estimate then
trusts a wrong motion model with a converged covariance (``docs/reliability.md``, O3).
Noise legitimately drives the real controls past the command bounds (15), so those are not
imposed on them either (``docs/background.md``).  ``s`` is 1 unless
:class:`~p3at_nmpc.estimation.mhe.Mhe` has found the actuators persistently disagreeing
with the commands and re-estimated the control noise from the window.

Two Functions solve it:

- :func:`rti_function`: one Gauss-Newton step.  The Gauss-Newton QP of a least-squares
  problem with linearised dynamics is a linear-Gaussian smoothing problem, so its exact
  solution is a Kalman filter forward (the steps of (22)) and a Rauch-Tung-Striebel pass
  backward: O(N) 3x3 algebra, fused with the linearisation in one call.  The Huber term
  enters by iteratively reweighted least squares: beyond the reach, a control's variance is
  taken as ``sigma^2 |u - u_cmd| / (c sigma)`` at the iterate, whose fixed point is the
  minimiser of the Huber cost (the real-time iteration, warm-started, iterates towards it).
  It gates the newest node's measurement against the forward pass's prediction of it (the
  MHE's innovation, :mod:`p3at_nmpc.estimation.consistency`), and returns the filtered
  covariance of the newest state (the estimate's covariance), each interval's squared
  control deviation in units of the nominal (14) and how many intervals lie beyond the
  reach;
- :func:`nlp`: the NLP for ipopt or fatrop, the fully converged reference (no bounds).

:func:`marginalise_function` is the arrival-cost update: when the oldest node leaves the
window, its measurement and control are folded into the arrival cost of the next node by one
filter step (22) linearised at the MHE's estimate (with the same reweighted control
variance).  The arrival mean is that step's prediction, not the previous window's smoothed
estimate (which would count the window's measurements twice and make the covariance
optimistic).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca

from .gate import gate_distances, gated_mask
from .kalman import information_update, innovations, time_update
from .models import (control_variances, dynamics_function, EstimationModel,
                     measurement_function, measurement_variances, N_NOISE)
from ..model import NU, NX
from ..numerics.fastcall import FUNCTION_OPTIONS

__all__ = ['MheLayout', 'rti_function', 'nlp', 'marginalise_function', 'soft_variances']

_NXU = NX + NU


@dataclass(frozen=True)
class MheLayout:
    """Where everything lives in ``w`` and ``p`` for ``N`` intervals and ``L`` landmarks."""

    n_intervals: int
    n_landmarks: int

    @property
    def ny(self) -> int:
        """Rows of the stacked measurement (9)."""
        return 1 + 2 * self.n_landmarks

    @property
    def nw(self) -> int:
        """Length of the decision vector."""
        return _NXU * self.n_intervals + NX

    @property
    def node_width(self) -> int:
        """Parameters per node: ``z`` (ny), mask (ny), ``u_cmd`` (2), ``dt`` (1)."""
        return 2 * self.ny + NU + 1

    @property
    def header(self) -> int:
        """Parameters before the nodes: ``x_bar``, ``vec(Pi)``, landmarks, noise, c, s, gate^2."""
        return NX + NX * NX + 2 * self.n_landmarks + N_NOISE + 1 + NU + 1

    @property
    def np(self) -> int:
        """Length of the parameter vector."""
        return self.header + (self.n_intervals + 1) * self.node_width


class _Parameters(NamedTuple):
    x_bar: ca.SX
    pi: ca.SX
    landmarks: ca.SX
    noise: ca.SX
    c: ca.SX
    scale: ca.SX
    gate2: ca.SX
    z: list
    mask: list
    u_cmd: list
    dt: list


def _split_w(layout: MheLayout, w: ca.SX) -> tuple[list, list]:
    n = layout.n_intervals
    xs = [w[_NXU * k:_NXU * k + NX] for k in range(n + 1)]
    us = [w[_NXU * k + NX:_NXU * (k + 1)] for k in range(n)]
    return xs, us


def _split_p(layout: MheLayout, p: ca.SX) -> _Parameters:
    lm0 = NX + NX * NX
    no0 = lm0 + 2 * layout.n_landmarks
    ny, width = layout.ny, layout.node_width
    nodes = [p[layout.header + k * width:layout.header + (k + 1) * width]
             for k in range(layout.n_intervals + 1)]
    return _Parameters(
        x_bar=p[:NX], pi=ca.reshape(p[NX:lm0], NX, NX), landmarks=p[lm0:no0],
        noise=p[no0:no0 + N_NOISE], c=p[no0 + N_NOISE],
        scale=p[no0 + N_NOISE + 1:no0 + N_NOISE + 1 + NU], gate2=p[no0 + N_NOISE + 1 + NU],
        z=[q[:ny] for q in nodes], mask=[q[ny:2 * ny] for q in nodes],
        u_cmd=[q[2 * ny:2 * ny + NU] for q in nodes], dt=[q[2 * ny + NU] for q in nodes])


def _symbols(layout: MheLayout) -> tuple[ca.SX, ca.SX]:
    return ca.SX.sym('w', layout.nw), ca.SX.sym('p', layout.np)


def soft_variances(p_var: ca.SX, deviation: ca.SX, c: ca.SX) -> ca.SX:
    """
    Return the control variances that weigh ``deviation`` as the Huber cost does.

    ``p_var`` within the reach ``c sigma``, ``p_var |deviation| / (c sigma)`` beyond it: the
    weight of iteratively reweighted least squares, so that ``deviation / variance`` is the
    Huber cost's slope.
    """
    return p_var * ca.fmax(1.0, ca.fabs(deviation) / (c * ca.sqrt(p_var)))


def _huber(deviation: ca.SX, p_var: ca.SX, c: ca.SX) -> ca.SX:
    """Return the control cost of (20) with soft bounds at ``c sigma`` (summed)."""
    ratio = ca.fabs(deviation) / ca.sqrt(p_var)
    return ca.sum1(ca.if_else(ratio <= c, 0.5 * ratio ** 2, c * ratio - 0.5 * c ** 2))


def rti_function(model: EstimationModel, layout: MheLayout) -> ca.Function:
    """
    ``(w, p) -> (w+, vec(Sigma_N), deviation, beyond, refused, d2, definite)``: one step.

    Forward: the filter steps of (22) about the iterate, from ``(x_bar, Pi)`` at node 0, with
    the control variances reweighted at the iterate (:func:`soft_variances`), and the newest
    node's groups beyond the innovation gate left out; backward: the RTS smoother, which
    also recovers the control deviations.  ``Sigma_N`` is the filtered covariance of the
    newest state; ``deviation`` holds, per interval, the new controls'
    ``(u - u_cmd)^2 / P`` with ``P`` the nominal (14) (unscaled): ``[v_0, w_0, v_1, ...]``;
    ``beyond`` counts the intervals with a control beyond the reach ``c sigma``;
    ``refused`` the newest node's groups beyond the gate, and ``d2`` holds their squared
    Mahalanobis distances; ``definite`` is 1 if ``Sigma_N`` is positive definite.
    """
    w, p = _symbols(layout)
    xs, us = _split_w(layout, w)
    q = _split_p(layout, p)
    n = layout.n_intervals
    dyn = dynamics_function(model)
    meas = measurement_function(model, layout.n_landmarks)
    r = measurement_variances(q.noise, layout.n_landmarks)
    wrapped = model.wrapped_rows(layout.n_landmarks)
    dx, sigma = q.x_bar - xs[0], q.pi
    filtered, predicted, jacobians = [], [], []
    for k in range(n + 1):
        h, H, valid = meas(xs[k], q.landmarks)
        prior, mask = dx, q.mask[k]
        if k == n:
            d2 = gate_distances(h, H, valid, dx, sigma, q.z[k], mask, r, wrapped)
            mask, refused = gated_mask(d2, mask, q.gate2)
        dx, sigma, prior_inv = information_update(h, H, valid, dx, sigma, q.z[k], mask, r,
                                                  wrapped)
        filtered.append((dx, sigma))
        predicted.append((prior, prior_inv))
        if k == n:
            break
        f, G, V = dyn(xs[k], us[k], q.dt[k])
        nominal = control_variances(q.noise, q.u_cmd[k])
        p_var = soft_variances(nominal * q.scale, us[k] - q.u_cmd[k], q.c)
        mean, sigma = time_update(f, G, V, dx, q.u_cmd[k] - us[k], sigma, p_var)
        dx = mean - xs[k + 1]
        jacobians.append((G, V, p_var, nominal))
    ds = filtered[n][0]
    new_x, new_u = [None] * n + [xs[n] + ds], [None] * n
    deviation = [None] * n
    beyond = ca.SX(0)
    for k in range(n - 1, -1, -1):
        G, V, p_var, nominal = jacobians[k]
        prior, prior_inv = predicted[k + 1]
        gain = prior_inv @ (ds - prior)
        new_u[k] = q.u_cmd[k] + ca.diag(p_var) @ V.T @ gain
        ds = filtered[k][0] + filtered[k][1] @ G.T @ gain
        new_x[k] = xs[k] + ds
        deviation[k] = (new_u[k] - q.u_cmd[k]) ** 2 / nominal
        beyond += ca.mmax(deviation[k]) > q.c ** 2
    w_next = ca.vertcat(*[v for k in range(n) for v in (new_x[k], new_u[k])], new_x[n])
    s = filtered[n][1]
    definite = ((s[0, 0] > 0) * (s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0] > 0)
                * (ca.det(s) > 0))  # Sylvester: lost to rounding after absurd intervals
    return ca.Function('mhe_rti', [w, p], [w_next, ca.vec(s), ca.vertcat(*deviation), beyond,
                                           refused, d2, definite],
                       ['w', 'p'], ['w_next', 'sigma_n', 'deviation', 'beyond', 'refused',
                                    'd2', 'definite'], FUNCTION_OPTIONS)


def marginalise_function(model: EstimationModel, n_landmarks: int) -> ca.Function:
    """
    ``(x_hat, u_hat, prior, node, landmarks, noise, soft) -> prior+``: the arrival update.

    ``prior = [x_bar, vec(Pi)]`` is the arrival cost of the node that leaves the window,
    ``node`` its row of ``p`` (measurement, mask, command, interval), ``x_hat, u_hat`` the
    MHE's estimate of its state and real control (the linearisation point), ``soft`` the
    reach and the control-noise scale ``[c, s_v, s_w]``.  Returns the arrival cost of the
    next node: the filter's prediction (22) and its covariance.
    """
    layout = MheLayout(0, n_landmarks)
    x_hat = ca.SX.sym('x_hat', NX)
    u_hat = ca.SX.sym('u_hat', NU)
    prior = ca.SX.sym('prior', NX + NX * NX)
    node = ca.SX.sym('node', layout.node_width)
    lm = ca.SX.sym('landmarks', 2 * n_landmarks)
    noise = ca.SX.sym('noise', N_NOISE)
    soft = ca.SX.sym('soft', 1 + NU)
    ny = layout.ny
    u_cmd, dt = node[2 * ny:2 * ny + NU], node[2 * ny + NU]
    h, H, valid = measurement_function(model, n_landmarks)(x_hat, lm)
    dx, sigma, _ = information_update(h, H, valid, prior[:NX] - x_hat,
                                      ca.reshape(prior[NX:], NX, NX), node[:ny],
                                      node[ny:2 * ny], measurement_variances(noise, n_landmarks),
                                      model.wrapped_rows(n_landmarks))
    f, G, V = dynamics_function(model)(x_hat, u_hat, dt)
    p_var = soft_variances(control_variances(noise, u_cmd) * soft[1:], u_hat - u_cmd, soft[0])
    mean, sigma = time_update(f, G, V, dx, u_cmd - u_hat, sigma, p_var)
    return ca.Function('mhe_marginalise', [x_hat, u_hat, prior, node, lm, noise, soft],
                       [ca.vertcat(mean, ca.vec(sigma))], FUNCTION_OPTIONS)


class _Cost(NamedTuple):
    """The cost (20) as its measurement, control and arrival terms, and the gaps (21)."""

    residuals: ca.SX  # measurement residuals
    weights: ca.SX  # their inverse variances (zero: not measured)
    controls: ca.SX  # the control term, with its soft bounds
    arrival: ca.SX  # x_0 - x_bar
    pi: ca.SX  # arrival weight's inverse
    gaps: ca.SX  # x_{k+1} - F(x_k, u_k, dt_k)


def _cost(model: EstimationModel, layout: MheLayout, w: ca.SX, p: ca.SX) -> _Cost:
    xs, us = _split_w(layout, w)
    q = _split_p(layout, p)
    dyn = dynamics_function(model)
    meas = measurement_function(model, layout.n_landmarks)
    r = measurement_variances(q.noise, layout.n_landmarks)
    wrapped = model.wrapped_rows(layout.n_landmarks)
    residuals, weights, gaps = [], [], []
    controls = ca.SX(0)
    for k in range(layout.n_intervals + 1):
        h, _, valid = meas(xs[k], q.landmarks)
        use = q.mask[k] * valid
        residuals.append(ca.if_else(use > 0, innovations(q.z[k], h, wrapped), 0))
        weights.append(use / r)
        if k == layout.n_intervals:
            break
        p_var = control_variances(q.noise, q.u_cmd[k]) * q.scale
        controls += _huber(us[k] - q.u_cmd[k], p_var, q.c)
        gaps.append(xs[k + 1] - dyn(xs[k], us[k], q.dt[k])[0])
    return _Cost(ca.vertcat(*residuals), ca.vertcat(*weights), controls, xs[0] - q.x_bar,
                 q.pi, ca.vertcat(*gaps))


def nlp(model: EstimationModel, layout: MheLayout) -> dict[str, ca.SX]:
    """Return the MHE (20)-(21) as an NLP ``{x: w, p, f, g}``, ``g = 0`` the dynamics gaps."""
    w, p = _symbols(layout)
    cost = _cost(model, layout, w, p)
    f = (0.5 * ca.dot(cost.weights, cost.residuals ** 2) + cost.controls
         + 0.5 * ca.dot(cost.arrival, ca.solve(cost.pi, cost.arrival)))
    return {'x': w, 'p': p, 'f': f, 'g': cost.gaps}

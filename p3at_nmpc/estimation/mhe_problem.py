"""
The MHE problem (20)-(21), built once as structured CasADi Functions.

Decision vector ``w = [x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N]``: the window's states and real
controls (multiple shooting).  Parameter vector ``p`` (:class:`MheLayout`): the arrival mean
and weight ``x_bar, Pi``, the landmark positions, the noise vector
(:mod:`p3at_nmpc.estimation.models`), the bound width ``c``, and per node ``k`` its
measurement ``z_k``, mask, command ``u_cmd,k`` and interval ``dt_k`` to the next node.  A
missing landmark or a short window only changes ``p``; nothing is rebuilt per sample.

Cost (20): ``sum ||u_k - u_cmd,k||^2_{P_k^-1} + sum ||Z_k - h(x_k)||^2_{Q^-1}
+ ||x_0 - x_bar||^2_{Pi^-1}`` (halved), angle residuals wrapped, P_k from (14) at the command
(floored).  Constraints (21): ``x_{k+1} - F(x_k, u_k, dt_k) = 0`` and
``|u_k - u_cmd,k| <= c sigma_k``.  The real controls are bounded by the noise's reach, not by
the command bounds (15): noise legitimately drives them past (15), and bounding them there
biases the estimate (``notes/paper-reference.md``).

Three Functions solve it:

- :func:`rti_function`: one Gauss-Newton step without the bounds.  The Gauss-Newton QP of
  a least-squares problem with linearised dynamics is a linear-Gaussian smoothing problem, so
  its exact solution is a Kalman filter forward (the steps of (22)) and a
  Rauch-Tung-Striebel pass backward: O(N) 3x3 algebra, fused with the linearisation in one
  call.  It also returns the filtered covariance of the newest state (the estimate's
  covariance) and how far the step leaves the bounds;
- :func:`qp_function`: the same Gauss-Newton QP with the bounds, by qrqp, for the steps
  whose unbounded solution leaves them (a convex QP whose unbounded minimiser is feasible is
  solved by it, so the two agree wherever both apply);
- :func:`nlp`: the NLP for ipopt or fatrop, the fully converged reference.

:func:`marginalise_function` is the arrival-cost update: when the oldest node leaves the
window, its measurement and control are folded into the arrival cost of the next node by one
filter step (22) linearised at the MHE's estimate.  The arrival mean is that step's
prediction, not the previous window's smoothed estimate (which would count the window's
measurements twice and make the covariance optimistic).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca

from .kalman import information_update, innovations, time_update
from .models import (control_variances, dynamics_function, EstimationModel,
                     measurement_function, measurement_variances, N_NOISE)
from ..fastcall import FUNCTION_OPTIONS
from ..model import NU, NX

__all__ = ['MheLayout', 'rti_function', 'qp_function', 'nlp', 'bounds_function',
           'marginalise_function']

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
        """Parameters before the nodes: ``x_bar`` (3), ``vec(Pi)`` (9), landmarks, noise, c."""
        return NX + NX * NX + 2 * self.n_landmarks + N_NOISE + 1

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
        z=[q[:ny] for q in nodes], mask=[q[ny:2 * ny] for q in nodes],
        u_cmd=[q[2 * ny:2 * ny + NU] for q in nodes], dt=[q[2 * ny + NU] for q in nodes])


def _symbols(layout: MheLayout) -> tuple[ca.SX, ca.SX]:
    return ca.SX.sym('w', layout.nw), ca.SX.sym('p', layout.np)


def _control_bounds(u_cmd: ca.SX, p_var: ca.SX, c: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Return the noise's reach around the command: ``u_cmd -+ c sigma`` (14)."""
    reach = c * ca.sqrt(p_var)
    return u_cmd - reach, u_cmd + reach


def rti_function(model: EstimationModel, layout: MheLayout) -> ca.Function:
    """
    ``(w, p) -> (w+, vec(Sigma_N), violation)``: one unbounded Gauss-Newton step.

    Forward: the filter steps of (22) about the iterate, from ``(x_bar, Pi)`` at node 0;
    backward: the RTS smoother, which also recovers the control deviations.  ``Sigma_N`` is
    the filtered covariance of the newest state; ``violation`` the largest amount by which
    the new controls leave their bounds (zero: the step solves the bounded QP).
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
        prior = dx
        dx, sigma, prior_inv = information_update(h, H, valid, dx, sigma, q.z[k], q.mask[k],
                                                  r, wrapped)
        filtered.append((dx, sigma))
        predicted.append((prior, prior_inv))
        if k == n:
            break
        f, G, V = dyn(xs[k], us[k], q.dt[k])
        p_var = control_variances(q.noise, q.u_cmd[k])
        mean, sigma = time_update(f, G, V, dx, q.u_cmd[k] - us[k], sigma, p_var)
        dx = mean - xs[k + 1]
        jacobians.append((G, V, p_var))
    ds = filtered[n][0]
    new_x, new_u = [None] * n + [xs[n] + ds], [None] * n
    violation = ca.SX(0)
    for k in range(n - 1, -1, -1):
        G, V, p_var = jacobians[k]
        prior, prior_inv = predicted[k + 1]
        gain = prior_inv @ (ds - prior)
        new_u[k] = q.u_cmd[k] + ca.diag(p_var) @ V.T @ gain
        ds = filtered[k][0] + filtered[k][1] @ G.T @ gain
        new_x[k] = xs[k] + ds
        lo, hi = _control_bounds(q.u_cmd[k], p_var, q.c)
        violation = ca.fmax(violation, ca.mmax(ca.fmax(lo - new_u[k], new_u[k] - hi)))
    w_next = ca.vertcat(*[v for k in range(n) for v in (new_x[k], new_u[k])], new_x[n])
    return ca.Function('mhe_rti', [w, p], [w_next, ca.vec(filtered[n][1]), violation],
                       ['w', 'p'], ['w_next', 'sigma_n', 'violation'], FUNCTION_OPTIONS)


def marginalise_function(model: EstimationModel, n_landmarks: int) -> ca.Function:
    """
    ``(x_hat, u_hat, prior, node, landmarks, noise) -> prior+``: the arrival update (22).

    ``prior = [x_bar, vec(Pi)]`` is the arrival cost of the node that leaves the window,
    ``node`` its row of ``p`` (measurement, mask, command, interval), ``x_hat, u_hat`` the
    MHE's estimate of its state and real control (the linearisation point).  Returns the
    arrival cost of the next node: the filter's prediction and its covariance.
    """
    layout = MheLayout(0, n_landmarks)
    x_hat = ca.SX.sym('x_hat', NX)
    u_hat = ca.SX.sym('u_hat', NU)
    prior = ca.SX.sym('prior', NX + NX * NX)
    node = ca.SX.sym('node', layout.node_width)
    lm = ca.SX.sym('landmarks', 2 * n_landmarks)
    noise = ca.SX.sym('noise', N_NOISE)
    ny = layout.ny
    u_cmd, dt = node[2 * ny:2 * ny + NU], node[2 * ny + NU]
    h, H, valid = measurement_function(model, n_landmarks)(x_hat, lm)
    dx, sigma, _ = information_update(h, H, valid, prior[:NX] - x_hat,
                                      ca.reshape(prior[NX:], NX, NX), node[:ny],
                                      node[ny:2 * ny], measurement_variances(noise, n_landmarks),
                                      model.wrapped_rows(n_landmarks))
    f, G, V = dynamics_function(model)(x_hat, u_hat, dt)
    mean, sigma = time_update(f, G, V, dx, u_cmd - u_hat, sigma,
                              control_variances(noise, u_cmd))
    return ca.Function('mhe_marginalise', [x_hat, u_hat, prior, node, lm, noise],
                       [ca.vertcat(mean, ca.vec(sigma))], FUNCTION_OPTIONS)


class _LeastSquares(NamedTuple):
    """The cost (20) as weighted residuals plus the arrival term, and the gaps (21)."""

    residuals: ca.SX  # control deviations and measurement residuals
    weights: ca.SX  # their inverse variances (zero: not measured)
    arrival: ca.SX  # x_0 - x_bar
    pi: ca.SX  # arrival weight's inverse
    gaps: ca.SX  # x_{k+1} - F(x_k, u_k, dt_k)
    lower: ca.SX  # bounds on w
    upper: ca.SX


def _least_squares(model: EstimationModel, layout: MheLayout, w: ca.SX, p: ca.SX
                   ) -> _LeastSquares:
    xs, us = _split_w(layout, w)
    q = _split_p(layout, p)
    dyn = dynamics_function(model)
    meas = measurement_function(model, layout.n_landmarks)
    r = measurement_variances(q.noise, layout.n_landmarks)
    wrapped = model.wrapped_rows(layout.n_landmarks)
    residuals, weights, gaps, lower, upper = [], [], [], [], []
    free = ca.DM.inf(NX)
    for k in range(layout.n_intervals + 1):
        h, _, valid = meas(xs[k], q.landmarks)
        use = q.mask[k] * valid
        residuals.append(ca.if_else(use > 0, innovations(q.z[k], h, wrapped), 0))
        weights.append(use / r)
        lower.append(-free)
        upper.append(free)
        if k == layout.n_intervals:
            break
        p_var = control_variances(q.noise, q.u_cmd[k])
        residuals.append(us[k] - q.u_cmd[k])
        weights.append(1.0 / p_var)
        gaps.append(xs[k + 1] - dyn(xs[k], us[k], q.dt[k])[0])
        lo, hi = _control_bounds(q.u_cmd[k], p_var, q.c)
        lower.append(lo)
        upper.append(hi)
    return _LeastSquares(ca.vertcat(*residuals), ca.vertcat(*weights), xs[0] - q.x_bar, q.pi,
                         ca.vertcat(*gaps), ca.vertcat(*lower), ca.vertcat(*upper))


def nlp(model: EstimationModel, layout: MheLayout) -> dict[str, ca.SX]:
    """
    Return the MHE (20)-(21) as an NLP ``{x: w, p, f, g}``, ``g = 0`` the dynamics gaps.

    The bounds on ``w`` come from :func:`bounds_function`.
    """
    w, p = _symbols(layout)
    ls = _least_squares(model, layout, w, p)
    f = 0.5 * (ca.dot(ls.weights, ls.residuals ** 2)
               + ca.dot(ls.arrival, ca.solve(ls.pi, ls.arrival)))
    return {'x': w, 'p': p, 'f': f, 'g': ls.gaps}


def bounds_function(model: EstimationModel, layout: MheLayout) -> ca.Function:
    """``p -> (lbw, ubw)``: the bounds (21) on the decision vector (states are free)."""
    w, p = _symbols(layout)
    ls = _least_squares(model, layout, w, p)
    return ca.Function('mhe_bounds', [p], [ls.lower, ls.upper], ['p'], ['lbw', 'ubw'])


def qp_function(model: EstimationModel, layout: MheLayout) -> ca.Function:
    """``(w, p) -> w+``: one Gauss-Newton step with the bounds, by qrqp (one fused call)."""
    w, p = _symbols(layout)
    ls = _least_squares(model, layout, w, p)
    jr = ca.jacobian(ls.residuals, w)
    ja = ca.jacobian(ls.arrival, w)
    pi_inv = ca.inv(ls.pi)
    hessian = jr.T @ ca.diag(ls.weights) @ jr + ja.T @ pi_inv @ ja
    gradient = jr.T @ (ls.weights * ls.residuals) + ja.T @ (pi_inv @ ls.arrival)
    jg = ca.jacobian(ls.gaps, w)
    data = ca.Function('mhe_qp_data', [w, p], [hessian, gradient, jg, -ls.gaps,
                                               ls.lower - w, ls.upper - w], FUNCTION_OPTIONS)
    qp = ca.conic('mhe_qp', 'qrqp', {'h': hessian.sparsity(), 'a': jg.sparsity()},
                  {'print_iter': False, 'print_header': False, 'print_info': False,
                   'error_on_fail': False})
    wm = ca.MX.sym('w', layout.nw)
    pm = ca.MX.sym('p', layout.np)
    h, g, a, b, lo, hi = data(wm, pm)
    step = qp(h=h, g=g, a=a, lba=b, uba=b, lbx=lo, ubx=hi)['x']
    return ca.Function('mhe_qp_step', [wm, pm], [wm + step], ['w', 'p'], ['w_next'])

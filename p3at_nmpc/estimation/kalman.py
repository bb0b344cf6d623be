"""
The Kalman steps of the Riccati recursion (22), symbolically: shared by the EKF and the MHE.

Both steps work about a linearisation point and carry the estimate as a deviation ``dx``
from it, so that one implementation serves the EKF (linearised at its own mean, ``dx = 0``),
the MHE's arrival-cost update (linearised at the MHE's estimate of the state that leaves the
window) and the MHE's Gauss-Newton step (a Kalman smoother about the current iterate).

A row whose mask is zero (not measured, NaN, an unknown landmark) gets H = 0 and a zero
innovation, hence a zero gain: it leaves the estimate exactly unchanged, so missing
landmarks never change the structure of a solver.  The EKF's update processes the rows of
(9) one at a time, exact for the diagonal Q of (10) and free of matrix inverses, with the
covariance in Joseph's form ``(I - K H) S (I - K H)^T + K r K^T``, symmetric positive
definite by construction.  The MHE's forward pass, which runs once per node of the window
at every sample, uses the information form of the same update
(:func:`information_update`): two 3x3 inverses instead of a rank-one Joseph update per row,
a third of the operations.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca

from ..model import ca_wrap_angle

__all__ = ['time_update', 'measurement_update', 'information_update', 'innovations']


def time_update(f: ca.SX, G: ca.SX, V: ca.SX, dx: ca.SX, du: ca.SX, sigma: ca.SX,
                p_var: ca.SX) -> tuple[ca.SX, ca.SX]:
    """
    Propagate a Gaussian through the linearised transition (2): the first terms of (22).

    ``f = F(x_lin, u_lin)`` with Jacobians ``G``, ``V``; the state is ``x_lin + dx`` with
    covariance ``sigma``, the command ``u_lin + du`` with noise variances ``p_var`` (14).
    Returns the predicted mean ``f + G dx + V du`` and covariance ``G S G^T + V P V^T``.
    """
    mean = f + G @ dx + V @ du
    cov = G @ sigma @ G.T + V @ ca.diag(p_var) @ V.T
    return mean, 0.5 * (cov + cov.T)


def innovations(z: ca.SX, h: ca.SX, wrapped: Sequence[bool]) -> ca.SX:
    """``z - h`` row by row, wrapped to (-pi, pi] on the angle rows (heading, bearing)."""
    rows = [ca_wrap_angle(z[i] - h[i]) if w else z[i] - h[i] for i, w in enumerate(wrapped)]
    return ca.vertcat(*rows)


def measurement_update(h: ca.SX, H: ca.SX, valid: ca.SX, dx: ca.SX, sigma: ca.SX, z: ca.SX,
                       mask: ca.SX, r: ca.SX, wrapped: Sequence[bool]
                       ) -> tuple[ca.SX, ca.SX]:
    """
    Fuse the measured rows of (9) into ``(dx, sigma)``: the gain term of (22), Joseph form.

    ``h``, ``H``, ``valid`` come from :func:`p3at_nmpc.estimation.models.measurement_function`
    at the linearisation point; ``dx`` is the prior deviation from it; ``r`` the (positive)
    variances.  Rows with ``mask * valid == 0`` are skipped exactly.  Returns the posterior
    deviation and covariance.
    """
    rows, residual, _ = _used_rows(h, H, valid, dx, z, mask, r, wrapped)
    eye = ca.SX.eye(sigma.shape[0])
    post = dx
    for i in range(h.shape[0]):
        hi = rows[i, :]
        sh = sigma @ hi.T
        gain = sh / (hi @ sh + r[i])
        post = post + gain * (residual[i] - hi @ (post - dx))
        a = eye - gain @ hi
        sigma = a @ sigma @ a.T + r[i] * (gain @ gain.T)
    return post, 0.5 * (sigma + sigma.T)


def _used_rows(h: ca.SX, H: ca.SX, valid: ca.SX, dx: ca.SX, z: ca.SX, mask: ca.SX, r: ca.SX,
               wrapped: Sequence[bool]) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Return the rows' Jacobian, residual about ``dx`` and weights, zero where unused."""
    use = mask * valid
    rows = ca.if_else(ca.repmat(use, 1, H.shape[1]) > 0, H, 0)
    residual = ca.if_else(use > 0, innovations(z, h, wrapped) - rows @ dx, 0)
    return rows, residual, use / r


def information_update(h: ca.SX, H: ca.SX, valid: ca.SX, dx: ca.SX, sigma: ca.SX, z: ca.SX,
                       mask: ca.SX, r: ca.SX, wrapped: Sequence[bool]
                       ) -> tuple[ca.SX, ca.SX, ca.SX]:
    """
    Fuse like :func:`measurement_update`, in information form (the MHE's passes).

    ``S+ = (S^-1 + H^T W H)^-1`` and ``dx+ = dx + S+ H^T W (z - h - H dx)`` with ``W`` the
    inverse variances of the used rows.  Returns ``dx+``, ``S+`` and the prior's inverse
    ``S^-1`` (the smoother's backward pass reuses it).
    """
    rows, residual, weight = _used_rows(h, H, valid, dx, z, mask, r, wrapped)
    weighted = rows.T @ ca.diag(weight)
    prior_inv = ca.inv(sigma)
    post = ca.inv(prior_inv + weighted @ rows)
    post = 0.5 * (post + post.T)
    return dx + post @ (weighted @ residual), post, prior_inv

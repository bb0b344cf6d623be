"""
The innovation gate shared by the EKF and the MHE (robot_localization's rejection threshold).

The heading (one dof) and each landmark's range and bearing (two dof) are tested against the
predicted estimate, ``d^2 = y^T (H P H^T + Q)^-1 y``; a group beyond ``innovation_gate`` is
not fused.  :func:`gate_distances` and :func:`gated_mask` are symbolic, so that the EKF's
correction and the MHE's real-time iteration gate inside their own CasADi Functions;
:class:`InnovationGate` evaluates the distances numerically for a sample the estimator
places itself.  An absurd but finite range (1e9 m) is refused this way; a non-finite distance
(an overflow) is beyond any gate.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .kalman import innovations
from .models import (EstimationModel, landmark_positions, measurement_function,
                     measurement_variances, N_NOISE, noise_parameters)
from ..config import SharedConfig
from ..model import NX
from ..numerics.fastcall import BufferedFunction, FUNCTION_OPTIONS

__all__ = ['gate_distances', 'gated_mask', 'gate_function', 'InnovationGate']


def gate_distances(h: ca.SX, H: ca.SX, valid: ca.SX, dx: ca.SX, sigma: ca.SX, z: ca.SX,
                   mask: ca.SX, r: ca.SX, wrapped: tuple[bool, ...]) -> ca.SX:
    """
    Return the squared Mahalanobis distance of each group of (9), symbolically.

    The groups are the heading, then each landmark (its range and bearing, jointly); the
    prediction is ``x_lin + dx`` with covariance ``sigma`` (the arguments of
    :func:`~p3at_nmpc.estimation.kalman.measurement_update`).  Unmeasured rows do not count;
    a group without measured rows gets 0.
    """
    n_landmarks = (h.shape[0] - 1) // 2
    use = mask * valid
    rows = ca.if_else(ca.repmat(use, 1, H.shape[1]) > 0, H, 0)
    y = ca.if_else(use > 0, innovations(z, h, wrapped) - rows @ dx, 0)
    s = rows @ sigma @ rows.T + ca.diag(ca.if_else(use > 0, r, 1))
    d2 = [y[0] ** 2 / s[0, 0]]
    for i in range(n_landmarks):
        a, b = 1 + 2 * i, 2 + 2 * i
        det = s[a, a] * s[b, b] - s[a, b] * s[b, a]
        d2.append((s[b, b] * y[a] ** 2 - 2 * s[a, b] * y[a] * y[b] + s[a, a] * y[b] ** 2)
                  / det)
    return ca.vertcat(*d2)


def gated_mask(d2: ca.SX, mask: ca.SX, gate2: ca.SX) -> tuple[ca.SX, ca.SX]:
    """
    Return ``mask`` without the groups beyond the gate, and how many groups those are.

    ``gate2`` is the squared gate; a negative one gates nothing.  A non-finite distance (an
    overflow) is beyond any gate.
    """
    refused = (gate2 >= 0) * ca.logic_not(d2 <= gate2)
    keep = [1 - refused[0]]
    for i in range(d2.shape[0] - 1):
        keep += [1 - refused[1 + i]] * 2
    return mask * ca.vertcat(*keep), ca.sum1(refused)


def gate_function(model: EstimationModel, n_landmarks: int) -> ca.Function:
    """``(x, sigma, z, mask, landmarks, noise) -> d2``: :func:`gate_distances` at ``x``."""
    ny = 1 + 2 * n_landmarks
    x = ca.SX.sym('x', NX)
    sigma = ca.reshape(ca.SX.sym('sigma', NX * NX), NX, NX)
    z = ca.SX.sym('z', ny)
    mask = ca.SX.sym('mask', ny)
    lm = ca.SX.sym('landmarks', 2 * n_landmarks)
    noise = ca.SX.sym('noise', N_NOISE)
    h, H, valid = measurement_function(model, n_landmarks)(x, lm)
    d2 = gate_distances(h, H, valid, ca.SX.zeros(NX), sigma, z, mask,
                        measurement_variances(noise, n_landmarks),
                        model.wrapped_rows(n_landmarks))
    return ca.Function('gate', [x, ca.vec(sigma), z, mask, lm, noise], [d2],
                       ['x', 'sigma', 'z', 'mask', 'landmarks', 'noise'], ['d2'],
                       FUNCTION_OPTIONS)


class InnovationGate:
    """The gate of one estimator, evaluated on numpy arrays (layout (9))."""

    def __init__(self, model: EstimationModel, n_landmarks: int) -> None:
        """Build the gate's CasADi Function once."""
        self._gate = BufferedFunction(gate_function(model, n_landmarks))
        self.gate2 = -1.0

    def configure(self, shared: SharedConfig, innovation_gate: float) -> None:
        """Take the noise, the landmarks and the gate (0: none)."""
        self._gate.args[4][:] = landmark_positions(shared)
        self._gate.args[5][:] = noise_parameters(shared, 1.0)
        self.gate2 = innovation_gate * innovation_gate if innovation_gate > 0.0 else -1.0

    def distances(self, x: np.ndarray, sigma: np.ndarray, values: np.ndarray,
                  mask: np.ndarray) -> np.ndarray:
        """Return the squared Mahalanobis distance of each group (0: not measured)."""
        fn = self._gate
        fn.args[0][:] = x
        fn.args[1][:] = sigma.reshape(-1)
        fn.args[2][:] = values
        fn.args[3][:] = mask
        fn.run()
        return fn.res[0].copy()

    def beyond(self, d2: np.ndarray) -> np.ndarray:
        """Return which groups the distances^2 ``d2`` put beyond the gate (NaN: beyond)."""
        return ~(d2 <= self.gate2) if self.gate2 >= 0.0 else np.zeros(len(d2), dtype=bool)

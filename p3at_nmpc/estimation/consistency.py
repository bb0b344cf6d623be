"""
The one rule by which the EKF and the MHE check themselves against their measurements.

Two checks, shared by both estimators (:class:`Consistency`), in the simulation and in the
nodes alike:

- **The innovation gate** (``innovation_gate``, a Mahalanobis distance, robot_localization's
  ``*_rejection_threshold``): the heading (one dof) and each landmark's range and bearing
  (two dof) are tested against the predicted estimate, ``d^2 = y^T (H P H^T + Q)^-1 y``.  A
  group beyond the gate is not fused and is counted (``elements_gated``,
  ``measurements_gated``).  An absurd but finite range (1e9 m) is refused this way.
- **The measured pose and the re-initialisation rule** (``reinit_gate``, chi-square with
  three dof).  One sample fixes the pose by itself when it holds the heading and a landmark,
  or two landmarks: theta = phi, and per landmark ``l`` the position
  ``p = l - R [cos(phi + beta), sin(phi + beta)]``.  Those candidates are clustered (an
  outlier landmark is left out), then refined by Gauss-Newton on the measurement model (9)
  itself: the maximum-likelihood pose of that sample alone, with covariance
  ``(H^T Q^-1 H)^-1`` -- the Cramer-Rao bound of the sensor noise, not the prior's.  A fix
  whose residual fails the same chi-square probability is not self-consistent; its worst
  group is dropped and the fit repeated.  The estimate is tested against the fix,
  ``d^2 = e^T (P + P_fix)^-1 e``; beyond ``reinit_gate`` the estimator starts again from
  the fix (``reset``), and that sample is consumed by it.

When the rule runs: at the first sample that fixes a pose (the prior, say a restarted
node's ``initial_estimate`` 9 sigma from the robot, is checked once), and whenever the gate
refuses a group (the estimate is grossly inconsistent with the measurements, or the sample
holds an outlier: the fix tells which).  So the gate cannot lock a lost estimator out: a
sample that fixes a pose re-initialises it.  Samples that fix none (the heading alone, one
landmark without the heading) cannot; if every element of :data:`LOCKOUT_SAMPLES` samples in
a row was refused, the estimator keeps its mean but adds the prior covariance Sigma_0
(``initial_covariance``) to its covariance: it admits that it is lost, and the gate opens
to anything within ~10 sigma of the prior's uncertainty.  It is not ``localised`` (the
nodes publish no odometry) until a sample has fixed the pose or confirmed the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

import casadi as ca
import numpy as np
from scipy.special import chdtrc, chdtri

from .common import EstimatorStats
from .kalman import innovations
from .models import (EstimationModel, landmark_positions, measurement_function,
                     measurement_variances, N_NOISE, noise_parameters)
from ..config import param, SharedConfig
from ..model import NX
from ..numerics.fastcall import BufferedFunction, FUNCTION_OPTIONS

__all__ = ['ConsistencyConfig', 'Consistency', 'Localisable',
           'PoseFix', 'Screening', 'LOCKOUT_SAMPLES',
           'gate_distances', 'gated_mask', 'gate_function']

#: Samples in a row with every element refused by the gate, and no pose fixed, after which
#: the covariance is reopened by Sigma_0 (1 s at the paper's dt).
LOCKOUT_SAMPLES = 10
_GN_ITERATIONS = 20
_GN_TOLERANCE = 1e-10  # [m, rad] Gauss-Newton step at which the fix has converged
_CONDITION = 1e12  # an information matrix worse conditioned than this fixes no pose


@dataclass(frozen=True)
class ConsistencyConfig:
    """The gate and the re-initialisation rule (both estimators, EkfConfig and MheConfig)."""

    innovation_gate: float = param(
        10.0, 'innovation gate: a heading (1 dof) or a landmark (range and bearing, 2 dof) '
        'whose Mahalanobis distance from the prediction exceeds this is not fused and is '
        'counted in messages_rejected; 0: no gate', lo=0.0, hi=1e6)
    reinit_gate: float = param(
        16.27, 'chi-square (3 dof) gate of the estimate against the pose a sample fixes by '
        'itself, checked at the first sample and whenever the innovation gate refuses '
        'something; beyond it the estimator starts again from that pose, with the sensor '
        "noise's covariance (16.27: 99.9 %)", lo=0.0, lo_open=True, hi=1e6)


class PoseFix(NamedTuple):
    """The pose one sample fixes: maximum likelihood without a prior."""

    x: np.ndarray  # [x, y, theta], theta wrapped
    cov: np.ndarray  # (3, 3) (H^T Q^-1 H)^-1 at x
    chi2: float  # residual sum of squares, normalised
    rows: int  # measurement rows used


class Screening(NamedTuple):
    """What an estimator does with a sample the rule has looked at."""

    fuse: bool  # fuse the rows left in the mask
    reset: tuple[np.ndarray, np.ndarray] | None = None  # start again from this (x, P)
    used: bool = False  # the reset consumed the sample (it counts as used)


_FUSE = Screening(True)
_NOTHING = Screening(False)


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


def _rows_function(model: EstimationModel, n_landmarks: int) -> ca.Function:
    """``(x, landmarks) -> (h, H, valid)`` of (9), dense, for the Gauss-Newton fix."""
    x = ca.SX.sym('x', NX)
    lm = ca.SX.sym('landmarks', 2 * n_landmarks)
    h, H, valid = measurement_function(model, n_landmarks)(x, lm)
    return ca.Function('pose_rows', [x, lm], [ca.densify(h), ca.densify(H), ca.densify(valid)],
                       FUNCTION_OPTIONS)


class Consistency:
    """
    The innovation gate and the re-initialisation rule of one estimator.

    ``model`` must give :attr:`~p3at_nmpc.estimation.models.EstimationModel.locate` (the
    candidate position of one landmark) for a pose to be fixed; without it the gate still
    works and the rule never re-initialises.
    """

    def __init__(self, model: EstimationModel, n_landmarks: int) -> None:
        """Build the gate's and the fix's CasADi Functions once."""
        self.model = model
        self.n_landmarks = n_landmarks
        self._gate = BufferedFunction(gate_function(model, n_landmarks))
        self._rows = BufferedFunction(_rows_function(model, n_landmarks))
        self._wrapped = np.array(model.wrapped_rows(n_landmarks))
        self.checked = False  # the prior has been tested against a fix
        self.last_event = ''  # what the last re-initialisation was, for the node's log
        self.streak = 0  # samples in a row with every element refused

    def configure(self, shared: SharedConfig, config: ConsistencyConfig) -> None:
        """Take the noise, landmarks and gates (called by the estimator's ``configure``)."""
        self.config = config
        noise = noise_parameters(shared, 1.0)
        landmarks = landmark_positions(shared)
        self._landmarks = landmarks.reshape(-1, 2)
        self._gate.args[4][:] = landmarks
        self._gate.args[5][:] = noise
        self._rows.args[1][:] = landmarks
        self._r = np.concatenate([[shared.sigma_heading ** 2],
                                  [shared.sigma_range ** 2, shared.sigma_bearing ** 2]
                                  * self.n_landmarks])
        self._sigma_0 = np.diag(np.asarray(shared.initial_covariance, dtype=float))
        self._gate2 = self.gate2
        # the residual of a fix is tested at the probability of the pose gate
        self._alpha = float(np.clip(chdtrc(NX, config.reinit_gate), 1e-300, 1.0))
        self._residual_gate = [math.inf] + [float(chdtri(k, self._alpha))
                                            for k in range(1, 1 + 2 * self.n_landmarks + 1)]
        self._pair_gate = float(chdtri(2, self._alpha))

    def expect_prior(self) -> None:
        """Test the estimate against the next sample that fixes a pose (a new prior)."""
        self.checked = False
        self.streak = 0

    def first(self, x: np.ndarray, sigma: np.ndarray, values: np.ndarray, mask: np.ndarray,
              stats: EstimatorStats) -> Screening | None:
        """
        Test a prior not yet tested against the sample ``(values, mask)`` (layout (9)).

        Call it while :attr:`checked` is false, before fusing.  Returns the re-initialisation
        if the estimate ``(x, sigma)`` fails the pose gate, else None (go on and fuse); the
        prior counts as tested once a sample fixes a pose.
        """
        fix = self.measured_pose(values, mask)
        if fix is None:
            return None
        self.checked = True
        return self._test(x, sigma, fix, stats, 'the first sample that fixes it')

    def refused(self, x: np.ndarray, sigma: np.ndarray, values: np.ndarray,
                mask: np.ndarray, d2: np.ndarray, stats: EstimatorStats,
                can_reset: bool = True) -> Screening:
        """
        Apply the rule to a sample the gate cut (``d2``: its groups' distances^2).

        Zeroes the refused groups' rows of ``mask`` in place and counts them; with
        ``can_reset`` (the sample is the estimate's newest) the rule of the module decides
        whether the estimator starts again.  ``fuse``: whether rows are left to fuse.
        """
        refused = self.beyond(d2)
        stats.elements_gated += int(refused.sum())
        stats.measurements_gated += 1
        sample = mask.copy()
        if refused[0]:
            mask[0] = 0.0
        for i in np.flatnonzero(refused[1:]):
            mask[1 + 2 * i:3 + 2 * i] = 0.0
        if can_reset:
            fix = self.measured_pose(values, sample)
            if fix is not None:
                reset = self._test(x, sigma, fix, stats, 'a sample the gate refused '
                                   f'(innovation {math.sqrt(float(np.max(d2))):.3g} sigma)')
                if reset is not None:
                    return reset
        if mask.any():
            self.streak = 0
            return _FUSE
        self.streak += 1
        if not can_reset or self.streak < LOCKOUT_SAMPLES:
            return _NOTHING
        self.expect_prior()
        stats.reinitialisations += 1
        self.last_event = (f'covariance reopened by Sigma_0: every element of '
                           f'{LOCKOUT_SAMPLES} samples in a row was refused by the gate')
        cov = sigma + self._sigma_0
        return Screening(False, (x.copy(), 0.5 * (cov + cov.T)))

    def beyond(self, d2: np.ndarray) -> np.ndarray:
        """Return which groups the distances^2 ``d2`` put beyond the gate (NaN: beyond)."""
        return ~(d2 <= self._gate2) if self.gate2 >= 0.0 else np.zeros(len(d2), dtype=bool)

    @property
    def gate2(self) -> float:
        """Return the squared innovation gate, -1 without a gate (a Function parameter)."""
        gate = self.config.innovation_gate
        return gate * gate if gate > 0.0 else -1.0

    def _test(self, x: np.ndarray, sigma: np.ndarray, fix: PoseFix, stats: EstimatorStats,
              when: str) -> Screening | None:
        """Return the re-initialisation from ``fix`` if the estimate fails the pose gate."""
        e = x - fix.x
        e[2] = math.remainder(e[2], 2.0 * math.pi)
        try:
            d2 = float(e @ np.linalg.solve(sigma + fix.cov, e))
        except np.linalg.LinAlgError:
            d2 = math.inf
        if not d2 > self.config.reinit_gate:  # NaN: keep the estimate
            return None
        stats.reinitialisations += 1
        self.checked = True
        self.streak = 0
        self.last_event = (f're-initialised from the pose measured at {when}: the estimate '
                           f'was {np.hypot(*e[:2]):.3g} m / {abs(e[2]):.3g} rad from it '
                           f'(chi-square {d2:.3g} > {self.config.reinit_gate:g})')
        return Screening(False, (fix.x, fix.cov), used=True)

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

    def measured_pose(self, values: np.ndarray, mask: np.ndarray) -> PoseFix | None:
        """
        Return the pose the sample fixes by itself, or None (it fixes none).

        Outlier landmarks are left out: first those whose candidate position disagrees with
        the others, then, while the residual fails its chi-square gate, the worst group.
        """
        locate = self.model.locate
        if locate is None or mask.sum() < NX:
            return None
        with np.errstate(all='ignore'):
            keep = self._cluster(values, mask)
            while keep is not None:
                fix = self._fit(values, keep)
                if fix is None:
                    return None
                if fix.chi2 <= self._residual_gate[max(fix.rows - NX, 0)]:
                    return fix
                keep = self._without_worst(fix, values, keep)
        return None

    def _heading(self, values: np.ndarray, mask: np.ndarray, full: np.ndarray
                 ) -> float | None:
        """Return the measured heading, or the one the landmarks' bearings imply."""
        if mask[0] > 0:
            return float(values[0])
        if self.model.orient is None or len(full) < 2:
            return None
        pairs = np.column_stack([values[1 + 2 * full], values[2 + 2 * full]])
        return self.model.orient(self._landmarks[full], pairs)

    def _candidates(self, values: np.ndarray, keep: np.ndarray
                    ) -> tuple[np.ndarray, float, np.ndarray] | None:
        """Return the full landmarks, the heading and each landmark's candidate position."""
        full = np.flatnonzero((keep[1::2] > 0) & (keep[2::2] > 0))
        heading = self._heading(values, keep, full)
        if heading is None or not len(full) or not math.isfinite(heading):
            return None
        candidates = np.array([self.model.locate(heading, self._landmarks[i],
                                                 (values[1 + 2 * i], values[2 + 2 * i]))
                               for i in full])
        return full, heading, candidates

    def _cluster(self, values: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        """Return the mask of the heading and the largest group of agreeing landmarks."""
        found = self._candidates(values, mask)
        if found is None:
            return None
        full, heading, candidates = found
        rng = values[1 + 2 * full]
        spread = self._r[1] + rng ** 2 * (self._r[0] + self._r[2])  # per axis, per candidate
        d2 = (np.sum((candidates[:, None] - candidates[None]) ** 2, axis=2)
              / (spread[:, None] + spread[None]))
        agree = d2 <= self._pair_gate
        best = agree[np.argmax(agree.sum(axis=1))]
        keep = mask.copy()
        for i in full[~best]:
            keep[1 + 2 * i:3 + 2 * i] = 0.0
        self._guess = np.array([*candidates[best].mean(axis=0), heading])
        return keep

    def _fit(self, values: np.ndarray, keep: np.ndarray) -> PoseFix | None:
        """Gauss-Newton on (9) from the guess: the maximum-likelihood pose and its bound."""
        x = self._guess.copy()
        for _ in range(_GN_ITERATIONS):
            y, H, weight = self._residuals(x, values, keep)
            info = H.T @ (weight[:, None] * H)
            try:
                step = np.linalg.solve(info, H.T @ (weight * y))
            except np.linalg.LinAlgError:
                return None
            x = x + step
            x[2] = math.remainder(x[2], 2.0 * math.pi)
            if not np.all(np.isfinite(x)):
                return None
            if np.abs(step).max() < _GN_TOLERANCE:
                break
        y, H, weight = self._residuals(x, values, keep)
        info = H.T @ (weight[:, None] * H)
        eig = np.linalg.eigvalsh(info)
        if not (np.all(np.isfinite(eig)) and eig[0] > 0.0 and eig[-1] < _CONDITION * eig[0]):
            return None
        cov = np.linalg.inv(info)
        cov = 0.5 * (cov + cov.T)
        self._last = (y, weight)
        return PoseFix(x, cov, float(np.sum(weight * y * y)), int(np.count_nonzero(weight)))

    def _residuals(self, x: np.ndarray, values: np.ndarray, keep: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the residuals (angles wrapped), the dense Jacobian and the weights at x."""
        fn = self._rows
        fn.args[0][:] = x
        fn.run()
        ny = len(values)
        use = keep * fn.res[2]
        y = values - fn.res[0]
        y[self._wrapped] = np.remainder(y[self._wrapped] + math.pi, 2.0 * math.pi) - math.pi
        y = np.where(use > 0, y, 0.0)
        H = fn.res[1].reshape(NX, ny).T * (use > 0)[:, None]
        return y, H, use / self._r

    def _without_worst(self, fix: PoseFix, values: np.ndarray, keep: np.ndarray
                       ) -> np.ndarray | None:
        """Drop the group with the largest residual; None if the rest cannot fix a pose."""
        y, weight = self._last
        terms = weight * y * y
        groups = np.concatenate([[terms[0]], terms[1::2] + terms[2::2]])
        worst = int(np.argmax(groups))
        keep = keep.copy()
        if worst == 0:
            keep[0] = 0.0
        else:
            keep[2 * worst - 1:2 * worst + 1] = 0.0
        if keep.sum() < NX:
            return None
        found = self._candidates(values, keep)
        if found is None:
            return None
        self._guess = np.array([*found[2].mean(axis=0), found[1]])
        return keep


class Localisable:
    """The ``localised`` rule shared by the estimators that hold a :class:`Consistency`."""

    consistency: Consistency
    n_landmarks: int

    @property
    def localised(self) -> bool:
        """
        Whether a sample has fixed the pose or confirmed the estimate (see ``consistency``).

        Without landmarks no sample can: then always.
        """
        return self.consistency.checked or not self.n_landmarks

"""
The one rule by which the EKF and the MHE check themselves against their measurements.

It joins two checks, the same in both estimators, in the simulation and in the nodes alike:
the innovation gate (:mod:`.gate`, ``innovation_gate``) and the pose a sample fixes by itself
(:mod:`.pose_fix`).  A group beyond the gate is not fused and is counted
(``elements_gated``, ``measurements_gated``).  The estimate is tested against a sample's fix,
``d^2 = e^T (P + P_fix)^-1 e``; beyond ``reinit_gate`` (chi-square with three dof) the
estimator starts again from the fix (``reset``), and that sample is consumed by it.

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

import numpy as np
from scipy.special import chdtrc

from .common import EstimatorStats
from .gate import InnovationGate
from .models import EstimationModel
from .pose_fix import PoseFix, PoseFixer
from ..config import param, SharedConfig
from ..model import NX

__all__ = ['ConsistencyConfig', 'Consistency', 'Localisable', 'Screening', 'LOCKOUT_SAMPLES']

#: Samples in a row with every element refused by the gate, and no pose fixed, after which
#: the covariance is reopened by Sigma_0 (1 s at the paper's dt).
LOCKOUT_SAMPLES = 10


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


class Screening(NamedTuple):
    """What an estimator does with a sample the rule has looked at."""

    fuse: bool  # fuse the rows left in the mask
    reset: tuple[np.ndarray, np.ndarray] | None = None  # start again from this (x, P)
    used: bool = False  # the reset consumed the sample (it counts as used)


_FUSE = Screening(True)
_NOTHING = Screening(False)


class Consistency:
    """
    The innovation gate and the re-initialisation rule of one estimator.

    ``model`` must give :attr:`~p3at_nmpc.estimation.models.EstimationModel.locate` (the
    candidate position of one landmark) for a pose to be fixed; without it the gate still
    works and the rule never re-initialises.
    """

    def __init__(self, model: EstimationModel, n_landmarks: int) -> None:
        """Build the gate's and the fix's CasADi Functions once."""
        self.gate = InnovationGate(model, n_landmarks)
        self.fixer = PoseFixer(model, n_landmarks)
        self.checked = False  # the prior has been tested against a fix
        self.last_event = ''  # what the last re-initialisation was, for the node's log
        self.streak = 0  # samples in a row with every element refused

    def configure(self, shared: SharedConfig, config: ConsistencyConfig) -> None:
        """Take the noise, landmarks and gates (called by the estimator's ``configure``)."""
        self.config = config
        self.gate.configure(shared, config.innovation_gate)
        # the residual of a fix is tested at the probability of the pose gate
        self.fixer.configure(shared, float(np.clip(chdtrc(NX, config.reinit_gate), 1e-300,
                                                   1.0)))
        self._sigma_0 = np.diag(np.asarray(shared.initial_covariance, dtype=float))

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
        return self.gate.beyond(d2)

    @property
    def gate2(self) -> float:
        """Return the squared innovation gate, -1 without a gate (a Function parameter)."""
        return self.gate.gate2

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
        return self.gate.distances(x, sigma, values, mask)

    def measured_pose(self, values: np.ndarray, mask: np.ndarray) -> PoseFix | None:
        """Return the pose the sample ``(values, mask)`` fixes by itself, or None."""
        return self.fixer.measured_pose(values, mask)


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

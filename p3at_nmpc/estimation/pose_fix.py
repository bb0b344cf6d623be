"""
The pose one sample fixes by itself: the maximum-likelihood pose without a prior.

One sample fixes the pose when it holds the heading and a landmark, or two landmarks:
theta = phi (or the rotation the landmarks' bearings imply), and per landmark ``l`` the
position ``p = l - R [cos(phi + beta), sin(phi + beta)]``.  Those candidates are clustered
(an outlier landmark is left out; an outlier heading too, when the landmarks agree better
without it), then refined by Gauss-Newton on the measurement model (9)
itself: the maximum-likelihood pose of that sample alone, with covariance
``(H^T Q^-1 H)^-1`` -- the Cramer-Rao bound of the sensor noise, not the prior's.  A fix whose
residual fails its chi-square gate is not self-consistent: its worst group is dropped and the
fit repeated.  :mod:`.consistency` tests an estimate against the fix.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import casadi as ca
import numpy as np
from scipy.special import chdtri

from .models import EstimationModel, landmark_positions, measurement_function
from ..config import SharedConfig
from ..model import NX
from ..numerics.fastcall import BufferedFunction, FUNCTION_OPTIONS

__all__ = ['PoseFix', 'PoseFixer']

_GN_ITERATIONS = 20
_GN_TOLERANCE = 1e-10  # [m, rad] Gauss-Newton step at which the fix has converged
_CONDITION = 1e12  # an information matrix worse conditioned than this fixes no pose


class PoseFix(NamedTuple):
    """The pose one sample fixes: maximum likelihood without a prior."""

    x: np.ndarray  # [x, y, theta], theta wrapped
    cov: np.ndarray  # (3, 3) (H^T Q^-1 H)^-1 at x
    chi2: float  # residual sum of squares, normalised
    rows: int  # measurement rows used


def _rows_function(model: EstimationModel, n_landmarks: int) -> ca.Function:
    """``(x, landmarks) -> (h, H, valid)`` of (9), dense, for the Gauss-Newton fix."""
    x = ca.SX.sym('x', NX)
    lm = ca.SX.sym('landmarks', 2 * n_landmarks)
    h, H, valid = measurement_function(model, n_landmarks)(x, lm)
    return ca.Function('pose_rows', [x, lm], [ca.densify(h), ca.densify(H), ca.densify(valid)],
                       FUNCTION_OPTIONS)


class PoseFixer:
    """
    Fix a pose from one sample (see the module text).

    ``model`` must give :attr:`~p3at_nmpc.estimation.models.EstimationModel.locate` (the
    candidate position of one landmark) for a pose to be fixed; without it no sample does.
    """

    def __init__(self, model: EstimationModel, n_landmarks: int) -> None:
        """Build the measurement rows' CasADi Function once."""
        self.model = model
        self.n_landmarks = n_landmarks
        self._rows = BufferedFunction(_rows_function(model, n_landmarks))
        self._wrapped = np.array(model.wrapped_rows(n_landmarks))

    def configure(self, shared: SharedConfig, alpha: float) -> None:
        """Take the noise and the landmarks; ``alpha``: the residual's gate probability."""
        landmarks = landmark_positions(shared)
        self._landmarks = landmarks.reshape(-1, 2)
        self._rows.args[1][:] = landmarks
        self._r = np.concatenate([[shared.sigma_heading ** 2],
                                  [shared.sigma_range ** 2, shared.sigma_bearing ** 2]
                                  * self.n_landmarks])
        self._residual_gate = [math.inf] + [float(chdtri(k, alpha))
                                            for k in range(1, 1 + 2 * self.n_landmarks + 1)]
        self._pair_gate = float(chdtri(2, alpha))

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
        """
        Return the mask of the largest self-consistent set: the heading and agreeing landmarks.

        The candidates are placed with the measured heading, and again with the heading the
        landmarks' bearings imply: an outlier heading misplaces every candidate, so that with
        it only one landmark would agree -- and a heading with one landmark (three rows, no
        redundancy) always passes the residual gate.  The set that keeps more measurement
        groups wins; on a tie, the one with the heading.
        """
        best = self._agreeing(values, mask)
        if mask[0] > 0 and self.model.orient is not None:
            without = mask.copy()
            without[0] = 0.0
            other = self._agreeing(values, without)
            if other is not None and (best is None or other[1] > best[1]):
                best = other
        if best is None:
            return None
        keep, _, self._guess = best
        return keep

    def _agreeing(self, values: np.ndarray, mask: np.ndarray
                  ) -> tuple[np.ndarray, int, np.ndarray] | None:
        """Return the mask of the largest group of agreeing landmarks, its group count, a guess."""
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
        if keep.sum() < NX:
            return None
        groups = int(keep[0] > 0) + int(best.sum())
        return keep, groups, np.array([*candidates[best].mean(axis=0), heading])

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

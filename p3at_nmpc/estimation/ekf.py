"""
The EKF of paper section IV.A: the comparison estimator, and the MHE's arrival-cost model.

The input is the commanded control; the process noise is the motion-noise model (11)-(14)
mapped through V = dF/du of the held sample, exactly as the plant applies it (one draw held
over each sample), so the prediction is the first half of the Riccati recursion (22).  The
correction fuses the heading and the range and bearing of any subset of landmarks, with the
angle innovations wrapped, in Joseph form (:mod:`p3at_nmpc.estimation.kalman`).

Predict and correct are one CasADi Function each, evaluated in place on numpy buffers
(:mod:`p3at_nmpc.numerics.fastcall`): a few microseconds per step.

Time: the estimate refers to :attr:`Ekf.t` (``t0`` at start, advanced by :meth:`predict`).
A measurement of that time is fused; a later one is first predicted to, holding the last
command; an earlier one cannot be placed by a filter and is dropped and counted.

Before a sample is fused it passes :class:`~p3at_nmpc.estimation.consistency.Consistency`:
the innovation gate, and the rule that starts the filter again from the pose the sample
fixes when the estimate (at the first sample, the prior) is grossly inconsistent with it
(:meth:`Ekf.reset`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import casadi as ca
import numpy as np

from .common import (checked_command, checked_prior, EstimatorStats, initial_state,
                     pack_measurement, stamp_tolerance)
from .consistency import Consistency, ConsistencyConfig, Localisable, Screening
from .gate import gate_distances, gated_mask
from .kalman import measurement_update, time_update
from .models import (control_variances, dynamics_function, EstimationModel, landmark_positions,
                     measurement_function, measurement_variances, N_NOISE, noise_parameters,
                     UNICYCLE)
from ..config import param, SharedConfig
from ..interfaces import Measurement
from ..model import ca_wrap_angle, NX
from ..numerics.fastcall import BufferedFunction, FUNCTION_OPTIONS

__all__ = ['EkfConfig', 'Ekf']

_NS = NX + NX * NX  # the state buffer [x, vec(P)]


@dataclass(frozen=True)
class EkfConfig(ConsistencyConfig):
    """Parameters of the EKF (node ``ekf_estimator``): the gates, and the noise floor."""

    control_variance_floor: float = param(
        1e-8, 'floor of the motion-noise variances (14) [(m/s)^2, (rad/s)^2]: P vanishes '
        'with the command, the floor keeps the covariance of a standing robot definite',
        lo=0.0, lo_open=True, hi=1.0)


def _split(s: ca.SX) -> tuple[ca.SX, ca.SX]:
    return s[:NX], ca.reshape(s[NX:], NX, NX)


def _join(x: ca.SX, sigma: ca.SX) -> ca.SX:
    return ca.vertcat(x[0], x[1], ca_wrap_angle(x[2]), ca.vec(sigma))


def predict_function(model: EstimationModel) -> ca.Function:
    """
    ``(s, u, dt, noise) -> s+``: the EKF prediction, the time update of (22).

    ``s = [x, vec(P)]``; ``u`` the (clipped) command held over ``dt``.
    """
    s = ca.SX.sym('s', _NS)
    u = ca.SX.sym('u', 2)
    dt = ca.SX.sym('dt')
    noise = ca.SX.sym('noise', N_NOISE)
    x, sigma = _split(s)
    f, G, V = dynamics_function(model)(x, u, dt)
    mean, cov = time_update(f, G, V, ca.SX.zeros(NX), ca.SX.zeros(2), sigma,
                            control_variances(noise, u))
    return ca.Function('ekf_predict', [s, u, dt, noise], [_join(mean, cov)],
                       FUNCTION_OPTIONS)


def correct_function(model: EstimationModel, n_landmarks: int) -> ca.Function:
    """
    ``(s, z, mask, landmarks, noise, gate2) -> (s+, refused, d2)``: the gated correction.

    The gain term of (22), fusing the groups within the innovation gate (``gate2`` its
    square, negative: none); ``refused`` counts the others, ``d2`` holds every group's
    squared Mahalanobis distance (:func:`~p3at_nmpc.estimation.gate.gate_distances`).
    """
    ny = 1 + 2 * n_landmarks
    s = ca.SX.sym('s', _NS)
    z = ca.SX.sym('z', ny)
    mask = ca.SX.sym('mask', ny)
    lm = ca.SX.sym('landmarks', 2 * n_landmarks)
    noise = ca.SX.sym('noise', N_NOISE)
    gate2 = ca.SX.sym('gate2')
    x, sigma = _split(s)
    h, H, valid = measurement_function(model, n_landmarks)(x, lm)
    r = measurement_variances(noise, n_landmarks)
    wrapped = model.wrapped_rows(n_landmarks)
    zero = ca.SX.zeros(NX)
    d2 = gate_distances(h, H, valid, zero, sigma, z, mask, r, wrapped)
    used, refused = gated_mask(d2, mask, gate2)
    dx, cov = measurement_update(h, H, valid, zero, sigma, z, used, r, wrapped)
    return ca.Function('ekf_correct', [s, z, mask, lm, noise, gate2],
                       [_join(x + dx, cov), refused, d2], FUNCTION_OPTIONS)


class Ekf(Localisable):
    """
    The extended Kalman filter of the P3-AT (an :class:`~p3at_nmpc.interfaces.Estimator`).

    ``model`` defaults to the paper's unicycle; the prior is ``shared.initial_estimate``
    with covariance ``diag(shared.initial_covariance)`` at time ``t0`` [s].
    """

    def __init__(self, shared: SharedConfig, config: EkfConfig = EkfConfig(),
                 model: EstimationModel = UNICYCLE, t0: float = 0.0) -> None:
        """Build the two CasADi Functions once and set the prior."""
        self.config = config
        self.n_landmarks = len(shared.landmarks_x)
        self._predict = BufferedFunction(predict_function(model))
        self._correct = BufferedFunction(correct_function(model, self.n_landmarks))
        self.consistency = Consistency(model, self.n_landmarks)
        x0, p0 = initial_state(shared)
        self._state = np.concatenate([x0, p0.reshape(-1)])
        self._last_u = np.zeros(2)
        self.t = float(t0)
        self.stats = EstimatorStats()
        self.configure(shared)

    def configure(self, shared: SharedConfig, config: EkfConfig | None = None) -> None:
        """Take new noise values or landmark positions (same number of landmarks)."""
        if len(shared.landmarks_x) != self.n_landmarks:
            raise ValueError(f'the EKF was built for {self.n_landmarks} landmarks, not '
                             f'{len(shared.landmarks_x)}')
        self.shared = shared
        self.config = config or self.config
        self._tolerance = stamp_tolerance(shared)
        noise = noise_parameters(shared, self.config.control_variance_floor)
        self._predict.args[3][:] = noise
        self._correct.args[3][:] = landmark_positions(shared)
        self._correct.args[4][:] = noise
        self.consistency.configure(shared, self.config)
        self._correct.args[5][0] = self.consistency.gate2

    def reset(self, x0: np.ndarray, cov0: np.ndarray) -> None:
        """
        Start again from the prior ``(x0, cov0)`` at the current time :attr:`t`.

        The next sample that fixes a pose tests the prior, as at the start.
        """
        self._restart(*checked_prior(x0, cov0))
        self.consistency.expect_prior()

    def _restart(self, x0: np.ndarray, cov0: np.ndarray) -> None:
        self._state[:NX] = x0
        self._state[NX:] = cov0.reshape(-1)

    def predict(self, u_cmd: np.ndarray, dt: float) -> None:
        """Propagate over ``dt`` [s] under the command (clipped to (15)) held meanwhile."""
        u = checked_command(u_cmd, dt, self.shared)
        self._last_u = u
        fn = self._predict
        fn.args[0][:] = self._state
        fn.args[1][:] = u
        fn.args[2][0] = dt
        fn.run()
        self._commit(fn.res[0])
        self.t += dt

    def correct(self, z: Measurement) -> None:
        """Fuse the usable elements of ``z`` (none: nothing happens)."""
        if z.t < self.t - self._tolerance:
            self.stats.measurements_dropped += 1
            return
        if z.t > self.t + self._tolerance:
            self.predict(self._last_u, z.t - self.t)
        fn = self._correct
        values, mask = fn.args[1], fn.args[2]
        values[:] = 0.0
        mask[:] = 0.0
        added, skipped = pack_measurement(z, self.n_landmarks, values, mask)
        self.stats.elements_skipped += skipped
        if not added:
            return
        check = self.consistency
        if not check.checked:
            first = check.first(*self._mean_cov(), values, mask, self.stats)
            if first is not None:
                self._start_from(first)
                return
        fn.args[0][:] = self._state
        fn.run()
        if fn.res[1][0] > 0.0:  # the gate refused something: is the estimate lost?
            screening = check.refused(*self._mean_cov(), values, mask, fn.res[2], self.stats)
            if not screening.fuse:
                self._start_from(screening)
                return
        elif check.streak:
            check.streak = 0
        if self._commit(fn.res[0]):
            self.stats.measurements_used += 1

    def _mean_cov(self) -> tuple[np.ndarray, np.ndarray]:
        """Return views of the mean and the covariance (3, 3) in the state buffer."""
        return self._state[:NX], self._state[NX:].reshape(NX, NX)

    def _start_from(self, screening: Screening) -> None:
        """Start again where the rule says (if it says so); the sample is consumed."""
        if screening.reset is not None:
            self._restart(*screening.reset)
        self.stats.measurements_used += screening.used

    def _commit(self, state: np.ndarray) -> bool:
        """Accept a new ``[x, vec(P)]`` unless it is not finite (a huge input overflowed)."""
        if not math.isfinite(state.sum()):
            return False
        self._state[:] = state
        return True

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the pose [x, y, theta] at the time :attr:`t` and its covariance (3, 3)."""
        return self._state[:NX].copy(), self._state[NX:].reshape(NX, NX).copy()

    @property
    def warning(self) -> str:
        """Return what the node reports as WARN ('' for nothing): nothing for the filter."""
        return ''

    def diagnostics(self) -> dict[str, object]:
        """Figures for ``/diagnostics`` beyond :attr:`stats`: none for a filter."""
        return {}

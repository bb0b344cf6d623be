"""
The moving-horizon estimator of paper section III.A, (20)-(22).

Over a window of ``T_E`` (default 1.0 s = 10 samples) the MHE estimates the states and the
real controls from the commands, the measurements and an arrival cost.  The problem is built
once (:mod:`p3at_nmpc.estimation.mhe_problem`) and solved at each sample by a real-time
iteration: one Gauss-Newton step, a Kalman smoother pass, warm-started from the previous
solution shifted by one sample (the new node starts from the EKF prediction of the newest
state).  ``solver: ipopt`` or ``fatrop`` instead solves every window to convergence, as a
reference.

Until ``N + 1`` samples have been seen the same problem serves as the shorter window of the
samples so far (zero-length intervals in front, :mod:`p3at_nmpc.estimation.mhe_window`), so
there is no EKF start-up phase.  When the window is full, the oldest sample leaves through
the arrival-cost update (22), linearised at the MHE's own estimate of it.

The real controls are softly bounded: beyond the noise's reach ``u_cmd -+ c sigma`` (14)
their cost grows linearly, not quadratically, so that real controls far from the commands
(an actuator fault) pull the estimate off the measurements by a bounded amount only.  When
at least half of the window's intervals lie beyond the reach, the actuators persistently
disagree with the commands: :attr:`Mhe.warning` reports a possible actuator fault (the
node's WARN), and the control-noise variances (14) are scaled by the median squared
deviation over the window (at least 1), so that the estimate follows the measurements with
a covariance that says how little the commands are now worth; a new interval's real control
is then warm-started from the last one estimated, not from the command.  When the
deviations return within the reach, the scale returns to 1.

Before a sample is fused it passes :class:`~p3at_nmpc.estimation.consistency.Consistency`
against the newest node's prediction: the innovation gate, and the rule that starts the
window again from the pose a sample fixes (:meth:`Mhe.reset`) when the estimate (at the
first sample, the prior) is grossly inconsistent with it.  A sample placed inside the
window (out of order) is gated with the newest covariance and never re-initialises.

Time: nodes carry the times of their samples.  :meth:`Mhe.predict` adds a node ``dt`` after
the newest; :meth:`Mhe.correct` places a measurement by its time: on its node, on a new node
between two (a sample that arrived out of order), or after the newest (predicted to, holding
the last command).  A measurement older than the window is dropped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time

import casadi as ca
import numpy as np

from .common import (checked_command, checked_prior, EstimatorStats, has_elements,
                     initial_state, stamp_tolerance)
from .consistency import Consistency, ConsistencyConfig, Localisable, Screening
from .ekf import predict_function
from .mhe_problem import marginalise_function, MheLayout, nlp, rti_function
from .mhe_window import MheWindow
from .models import EstimationModel, landmark_positions, noise_parameters, UNICYCLE
from ..config import param, SharedConfig
from ..interfaces import Measurement
from ..model import NU, NX
from ..numerics.fastcall import BufferedFunction

__all__ = ['MheConfig', 'Mhe', 'ACTUATOR_FAULT']

#: The warning of a window whose real controls persistently disagree with the commands.
ACTUATOR_FAULT = 'actuators disagree with the commands: possible actuator fault'

#: The largest adaptation of the control variances (14) to a fault (a deviation of 100 sigma).
MAX_CONTROL_SCALE = 1e4

#: The converged references: warm-started (interior point from mu 1e-4), tight tolerances.
_SOLVER_OPTIONS = {
    'ipopt': {'print_time': False, 'ipopt': {'print_level': 0, 'sb': 'yes', 'tol': 1e-10,
                                             'mu_init': 1e-4, 'max_iter': 200}},
    'fatrop': {'print_time': False, 'structure_detection': 'auto',
               'fatrop': {'print_level': 0, 'tol': 1e-8, 'max_iter': 200}},
}


@dataclass(frozen=True)
class MheConfig(ConsistencyConfig):
    """Parameters of the MHE (node ``mhe_estimator``): the gates, the window, the solver."""

    innovation_gate: float = param(
        20.0, 'innovation gate, as for the EKF, but wider: the soft control bounds explain '
        'an actuator fault (a stuck drive reaches 13 sigma before it is detected) that the '
        'EKF can only refuse; 0: no gate', lo=0.0, hi=1e6)

    window: float = param(1.0, 'estimation window T_E [s] (Table I: 1.0); N = T_E / dt '
                          'intervals', lo=0.0, lo_open=True, hi=30.0, runtime=False)
    solver: str = param('rti', 'rti: one Gauss-Newton step per sample (real-time iteration, a '
                        'Kalman smoother pass); ipopt / fatrop: every window solved to '
                        'convergence (reference)',
                        choices=('rti', 'ipopt', 'fatrop'), runtime=False)
    control_bound_sigmas: float = param(
        5.0, "the noise's reach c: beyond u_cmd -+ c sigma (14) a real control's cost grows "
        'linearly (a soft bound; not the command bounds (15), which noise may exceed); a '
        'window with half its intervals beyond it reports a possible actuator fault',
        lo=1.0, hi=100.0)
    control_variance_floor: float = param(
        1e-8, 'floor of the motion-noise variances (14) [(m/s)^2, (rad/s)^2]: P vanishes '
        'with the command, the floor keeps P^-1 in the cost (20) finite',
        lo=0.0, lo_open=True, hi=1.0)


class Mhe(Localisable):
    """The moving-horizon estimator (an :class:`~p3at_nmpc.interfaces.Estimator`)."""

    def __init__(self, shared: SharedConfig, config: MheConfig = MheConfig(),
                 model: EstimationModel = UNICYCLE, t0: float = 0.0) -> None:
        """Build the window's problem once and set the prior at time ``t0`` [s]."""
        self.config = config
        self.n_landmarks = len(shared.landmarks_x)
        self.layout = MheLayout(max(1, int(round(config.window / shared.dt))),
                                self.n_landmarks)
        self._rti = BufferedFunction(rti_function(model, self.layout))
        self._marginalise = BufferedFunction(marginalise_function(model, self.n_landmarks))
        self._predict = BufferedFunction(predict_function(model))
        self.consistency = Consistency(model, self.n_landmarks)
        self._nlpsol = None
        if config.solver != 'rti':
            problem = nlp(model, self.layout)
            options = dict(_SOLVER_OPTIONS[config.solver])
            if config.solver == 'fatrop':
                options['equality'] = [True] * problem['g'].numel()
            self._nlpsol = ca.nlpsol('mhe_nlp', config.solver, problem, options)
        x0, sigma0 = initial_state(shared)
        self.window = MheWindow(self.layout, x0, sigma0, t0, self._fold_oldest)
        self._sigma = sigma0.reshape(-1).copy()
        self._last_u = np.zeros(2)
        self.control_scale = np.ones(NU)  # of the variances (14); > 1: adapted to a fault
        self.beyond_reach = 0  # intervals of the window with a control beyond the reach
        self.soft_steps = 0  # solves in which some control lay beyond the reach
        self.stats = EstimatorStats()
        self.status = 'prior'
        self.solve_time = 0.0  # [s] of the last solve
        self.configure(shared)

    def configure(self, shared: SharedConfig, config: MheConfig | None = None) -> None:
        """
        Take new noise values, landmark positions, reach or gates (same landmark count).

        ``config`` must keep the window and the solver the MHE was built with.
        """
        if len(shared.landmarks_x) != self.n_landmarks:
            raise ValueError(f'the MHE was built for {self.n_landmarks} landmarks, not '
                             f'{len(shared.landmarks_x)}')
        self.config = config or self.config
        self.shared = shared
        self._tolerance = stamp_tolerance(shared)
        self._noise = noise_parameters(shared, self.config.control_variance_floor)
        self._marginalise.args[4][:] = landmark_positions(shared)
        self._marginalise.args[5][:] = self._noise
        self.consistency.configure(shared, self.config)
        c = self.config.control_bound_sigmas
        self.window.header[:] = np.concatenate([landmark_positions(shared), self._noise, [c],
                                                self.control_scale, [self.consistency.gate2]])
        self._marginalise.args[6][0] = c
        self._set_scale(self.control_scale)

    def _set_scale(self, scale: np.ndarray) -> None:
        """Scale the control-noise variances (14) of the problem and of the predictions."""
        self.control_scale = np.asarray(scale, dtype=float).copy()
        self.scaled = bool(np.any(self.control_scale != 1.0))  # adapted to a fault
        self.window.header[-1 - NU:-1] = self.control_scale  # [..., c, s_v, s_w, gate^2]
        self._marginalise.args[6][1:] = self.control_scale
        noise = self._predict.args[3]
        noise[:] = self._noise
        noise[3:5] *= self.control_scale[0]  # a1, a2: the variance of v
        noise[5:7] *= self.control_scale[1]  # a3, a4: the variance of w

    @property
    def t(self) -> float:
        """Time [s] of the newest node, the time of :meth:`estimate`."""
        return float(self.window.t[self.window.newest])

    @property
    def qp_steps(self) -> int:
        """Solves with a control beyond the reach (the column of ``p3at bench``; no QP now)."""
        return self.soft_steps

    @property
    def actuator_fault(self) -> bool:
        """Whether at least half of the window's intervals lie beyond the noise's reach."""
        return 2 * self.beyond_reach >= self.layout.n_intervals

    @property
    def warning(self) -> str:
        """Return what the node reports as WARN ('' for nothing): an actuator fault."""
        return ACTUATOR_FAULT if self.actuator_fault else ''

    def reset(self, x0: np.ndarray, cov0: np.ndarray) -> None:
        """
        Start again from the prior ``(x0, cov0)`` at the newest node's time :attr:`t`.

        The window is emptied to that one node; the next sample that fixes a pose tests the
        prior, as at the start.
        """
        self._restart(*checked_prior(x0, cov0))
        self.consistency.expect_prior()

    def _restart(self, x0: np.ndarray, cov0: np.ndarray) -> None:
        self.window.reset(x0, cov0, self.t)
        self._sigma[:] = cov0.reshape(-1)
        self.beyond_reach = 0
        self._set_scale(np.ones(NU))
        self.status = 'reset'

    def predict(self, u_cmd: np.ndarray, dt: float) -> None:
        """Add a node ``dt`` [s] after the newest, reached under the command (clipped to (15))."""
        u = checked_command(u_cmd, dt, self.shared)
        self._last_u = u
        if dt <= self._tolerance:
            return
        win = self.window
        x = win.rows[win.newest, :NX]
        mean = self._propagate(x, self._sigma, u, dt)
        if self.scaled and win.count > 1:
            # Adapted to a fault: the new interval starts from the last real control
            # estimated (the actuators keep doing what they did), a linearisation point
            # near the truth; the cost still centres on the command.
            guess = win.rows[win.newest - 1, NX:].copy()
            win.append(self.t + dt, u, self._propagate(x, self._sigma, guess, dt)[:NX], guess)
        else:
            win.append(self.t + dt, u, mean[:NX])
        self._sigma = mean[NX:].copy()

    def correct(self, z: Measurement) -> None:
        """Place ``z`` by its time in the window, screen it and, if it adds anything, solve."""
        if z.t > self.t + self._tolerance:
            self.predict(self._last_u, z.t - self.t)
        win = self.window
        row = win.find(z.t, self._tolerance)
        if row is None:
            row = self._split(z)
            if row is None:
                return
        added, skipped = win.merge(row, z)
        self.stats.elements_skipped += skipped
        if not added:
            return
        check, newest = self.consistency, row == win.newest
        if newest and not check.checked:
            first = check.first(win.rows[row, :NX], self._sigma.reshape(NX, NX), win.z[row],
                                win.mask[row], self.stats)
            if first is not None:
                self._start_from(first)
                return
        if not newest or self._nlpsol is not None:  # the RTI gates its newest node itself
            x, sigma = win.rows[row, :NX], self._sigma.reshape(NX, NX)
            d2 = check.distances(x, sigma, win.z[row], win.mask[row])
            if check.beyond(d2).any():
                screening = check.refused(x, sigma, win.z[row], win.mask[row], d2,
                                          self.stats, can_reset=newest)
                if not screening.fuse:
                    self._start_from(screening)
                    return
        if self._solve():
            self.stats.measurements_used += 1

    def _start_from(self, screening: Screening) -> None:
        """Start again where the rule says (if it says so); the sample is consumed."""
        if screening.reset is not None:
            self._restart(*screening.reset)
        self.stats.measurements_used += screening.used

    def _split(self, z: Measurement) -> int | None:
        """Add a node at ``z.t`` between two and return its row; None: too old or empty."""
        win = self.window
        later = np.flatnonzero(win.t[win.oldest:] > z.t)
        if z.t < win.t[win.oldest] or not later.size:
            self.stats.measurements_dropped += 1
            return None
        if not has_elements(z):
            return None
        row = win.oldest + int(later[0])
        guess = self._propagate(win.rows[row - 1, :NX], self._sigma, win.rows[row - 1, NX:],
                                z.t - win.t[row - 1])
        return win.split(row, z.t, guess[:NX])

    def iterate(self) -> None:
        """One more iteration on the current window (spare time before the next sample)."""
        self._solve()

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the estimate of the newest state (heading wrapped) and its covariance."""
        x = self.window.rows[self.window.newest, :NX].copy()
        x[2] = math.remainder(x[2], 2.0 * math.pi)
        return x, self._sigma.reshape(NX, NX).copy()

    def trajectory(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the window's node times (M,), states (M, 3) and real controls (M - 1, 2)."""
        win = self.window
        rows = slice(win.oldest, None)
        return win.t[rows].copy(), win.rows[rows, :NX].copy(), win.rows[rows, NX:][:-1].copy()

    def diagnostics(self) -> dict[str, object]:
        """Solver and actuator figures for ``/diagnostics``."""
        return {'solver': self.config.solver, 'status': self.status,
                'window_nodes': self.window.count, 'controls_beyond_reach': self.beyond_reach,
                'soft_bound_steps': self.soft_steps,
                'control_scale_v': round(float(self.control_scale[0]), 3),
                'control_scale_w': round(float(self.control_scale[1]), 3)}

    def _propagate(self, x: np.ndarray, sigma: np.ndarray, u: np.ndarray, dt: float
                   ) -> np.ndarray:
        """``[x+, vec(P+)]``: the EKF prediction (22) from ``(x, sigma)``, heading unwrapped."""
        fn = self._predict
        fn.args[0][:NX] = x
        fn.args[0][NX:] = sigma
        fn.args[1][:] = u
        fn.args[2][0] = dt
        fn.run()
        out = fn.res[0].copy()
        out[2] = x[2] + math.remainder(out[2] - x[2], 2.0 * math.pi)
        return out

    def _fold_oldest(self, row: np.ndarray, prior: np.ndarray, node: np.ndarray
                     ) -> np.ndarray:
        """Return the arrival cost (22) of the second node, as the oldest leaves the window."""
        fn = self._marginalise
        fn.args[0][:] = row[:NX]
        fn.args[1][:] = row[NX:]
        fn.args[2][:] = prior
        fn.args[3][:] = node
        fn.run()
        return fn.res[0] if math.isfinite(fn.res[0].sum()) else prior

    def _solve(self) -> bool:
        """
        One real-time iteration, or a converged solve; keep the iterate if it fails.

        Return whether the newest node's measurement was fused: not if the RTI's gate
        refused all of it, or the estimator started again from the pose it fixes.
        """
        start = time.perf_counter()
        win, rti = self.window, self._rti
        fused = True
        if self._nlpsol is None:
            rti.args[0][:] = win.w
            rti.args[1][:] = win.p
            rti.run()
            w_next, self.status = rti.res[0], 'rti'
            if rti.res[4][0] > 0.0:  # the gate refused part of the newest sample
                fused = self._refused(rti.res[5])
                if fused is None:
                    self.solve_time = time.perf_counter() - start
                    return False
            elif self.consistency.streak:
                self.consistency.streak = 0
        else:
            sol = self._nlpsol(x0=win.w, p=win.p, lbg=0.0, ubg=0.0)
            w_next = sol['x'].full().reshape(-1)
            stats = self._nlpsol.stats()
            self.status = ('converged' if stats['success'] else
                           f"not_converged ({stats['return_status']})")
            rti.args[0][:] = w_next
            rti.args[1][:] = win.p
            rti.run()
        if math.isfinite(w_next.sum() + rti.res[1].sum()) and rti.res[6][0] > 0.0:
            win.w[:] = w_next
            self._sigma[:] = rti.res[1]
            if rti.res[3][0] > 0.0 or self.scaled:
                self._watch_actuators(rti.res[2].reshape(-1, NU), int(rti.res[3][0]))
            elif self.beyond_reach:
                self.beyond_reach = 0
        else:
            self.status = 'failed'
        self.solve_time = time.perf_counter() - start
        return fused

    def _refused(self, d2: np.ndarray) -> bool | None:
        """
        Apply the rule to the newest node, part of whose sample the RTI's gate refused.

        The refused groups leave the node for good.  Returns whether something of it was
        fused, or None if the estimator started again (the solve is then discarded).
        """
        win = self.window
        row = win.newest
        screening = self.consistency.refused(win.rows[row, :NX], self._sigma.reshape(NX, NX),
                                             win.z[row], win.mask[row], d2, self.stats)
        if screening.reset is not None:
            self._start_from(screening)
            return None
        return screening.fuse

    def _watch_actuators(self, deviation: np.ndarray, beyond: int) -> None:
        """
        Count the intervals beyond the reach and adapt the control noise to a fault.

        ``deviation`` holds each interval's ``(u - u_cmd)^2 / P`` (nominal (14)); padding
        intervals give zero.  ``beyond`` counts the intervals with a control beyond the
        reach.  The adapted variance scale is the window's median deviation, within
        ``[1, MAX_CONTROL_SCALE]``.
        """
        self.beyond_reach = beyond
        if beyond:
            self.soft_steps += 1
            if self._nlpsol is None:
                self.status = 'rti_soft'
        if self.actuator_fault:
            # Bounded: a degenerate window (landmarks on top of each other) gives 1e300 or inf.
            median = np.median(deviation[self.window.oldest:], axis=0)
            scale = np.clip(np.nan_to_num(median, nan=1.0, posinf=MAX_CONTROL_SCALE), 1.0,
                            MAX_CONTROL_SCALE)
        else:
            scale = np.ones(NU)
        if not np.array_equal(scale, self.control_scale):
            self._set_scale(scale)

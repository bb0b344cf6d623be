"""
The moving-horizon estimator of paper section III.A, (20)-(22).

Over a window of ``T_E`` (default 1.0 s = 10 samples) the MHE estimates the states and the
real controls from the commands, the measurements and an arrival cost.  The problem is built
once (:mod:`p3at_nmpc.estimation.mhe_problem`) and solved at each sample by a real-time
iteration: one Gauss-Newton QP, warm-started from the previous solution shifted by one
sample (the new node starts from the EKF prediction of the newest state).  ``solver: ipopt``
or ``fatrop`` instead solves every window to convergence, as a reference.

Until ``N + 1`` samples have been seen the same problem serves as the shorter window of the
samples so far (zero-length intervals in front, :mod:`p3at_nmpc.estimation.mhe_window`), so
there is no EKF start-up phase.  When the window is full, the oldest sample leaves through
the arrival-cost update (22), linearised at the MHE's own estimate of it.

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

from .common import (checked_command, EstimatorStats, has_elements, initial_state,
                     stamp_tolerance)
from .ekf import predict_function
from .mhe_problem import (bounds_function, marginalise_function, MheLayout, nlp, qp_function,
                          rti_function)
from .mhe_window import MheWindow
from .models import EstimationModel, landmark_positions, noise_parameters, UNICYCLE
from ..config import param, SharedConfig
from ..fastcall import BufferedFunction
from ..interfaces import Measurement
from ..model import NX

__all__ = ['MheConfig', 'Mhe']

#: The converged references: warm-started (interior point from mu 1e-4), tight tolerances.
_SOLVER_OPTIONS = {
    'ipopt': {'print_time': False, 'ipopt': {'print_level': 0, 'sb': 'yes', 'tol': 1e-10,
                                             'mu_init': 1e-4, 'max_iter': 200}},
    'fatrop': {'print_time': False, 'structure_detection': 'auto',
               'fatrop': {'print_level': 0, 'tol': 1e-8, 'max_iter': 200}},
}


@dataclass(frozen=True)
class MheConfig:
    """Parameters of the MHE (node ``mhe_estimator``)."""

    window: float = param(1.0, 'estimation window T_E [s] (Table I: 1.0); N = T_E / dt '
                          'intervals', lo=0.0, lo_open=True, hi=30.0, runtime=False)
    solver: str = param('rti', 'rti: one Gauss-Newton QP per sample (real-time iteration); '
                        'ipopt / fatrop: every window solved to convergence (reference)',
                        choices=('rti', 'ipopt', 'fatrop'), runtime=False)
    control_bound_sigmas: float = param(
        5.0, "the real controls are bounded to u_cmd -+ c sigma (14), the noise's reach "
        '(not the command bounds (15), which noise may exceed): c', lo=1.0, hi=100.0)
    control_variance_floor: float = param(
        1e-8, 'floor of the motion-noise variances (14) [(m/s)^2, (rad/s)^2]: P vanishes '
        'with the command, the floor keeps P^-1 in the cost (20) finite',
        lo=0.0, lo_open=True, hi=1.0)


class Mhe:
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
        self._nlpsol = None
        if config.solver == 'rti':
            self._qp = BufferedFunction(qp_function(model, self.layout))
        else:
            problem = nlp(model, self.layout)
            options = dict(_SOLVER_OPTIONS[config.solver])
            if config.solver == 'fatrop':
                options['equality'] = [True] * problem['g'].numel()
            self._nlpsol = ca.nlpsol('mhe_nlp', config.solver, problem, options)
            self._bounds = bounds_function(model, self.layout)
        x0, sigma0 = initial_state(shared)
        self.window = MheWindow(self.layout, x0, sigma0, t0, self._fold_oldest)
        self._sigma = sigma0.reshape(-1).copy()
        self._last_u = np.zeros(2)
        self.stats = EstimatorStats()
        self.qp_steps = 0  # RTI steps that needed the bounded QP
        self.status = 'prior'
        self.solve_time = 0.0  # [s] of the last solve
        self.configure(shared)

    def configure(self, shared: SharedConfig, config: MheConfig | None = None) -> None:
        """
        Take new noise values, landmark positions or bound width (same landmark count).

        ``config`` must keep the window and the solver the MHE was built with.
        """
        if len(shared.landmarks_x) != self.n_landmarks:
            raise ValueError(f'the MHE was built for {self.n_landmarks} landmarks, not '
                             f'{len(shared.landmarks_x)}')
        self.config = config or self.config
        self.shared = shared
        self._tolerance = stamp_tolerance(shared)
        noise = noise_parameters(shared, self.config.control_variance_floor)
        self.window.header[:] = np.concatenate([landmark_positions(shared), noise,
                                                [self.config.control_bound_sigmas]])
        self._predict.args[3][:] = noise
        self._marginalise.args[4][:] = landmark_positions(shared)
        self._marginalise.args[5][:] = noise

    @property
    def t(self) -> float:
        """Time [s] of the newest node, the time of :meth:`estimate`."""
        return float(self.window.t[self.window.newest])

    def predict(self, u_cmd: np.ndarray, dt: float) -> None:
        """Add a node ``dt`` [s] after the newest, reached under the command (clipped to (15))."""
        u = checked_command(u_cmd, dt, self.shared)
        self._last_u = u
        if dt <= self._tolerance:
            return
        win = self.window
        mean = self._propagate(win.rows[win.newest, :NX], self._sigma, u, dt)
        win.append(self.t + dt, u, mean[:NX])
        self._sigma = mean[NX:].copy()

    def correct(self, z: Measurement) -> None:
        """Place ``z`` by its time in the window and, if it adds anything, solve."""
        if z.t > self.t + self._tolerance:
            self.predict(self._last_u, z.t - self.t)
        row = self.window.find(z.t, self._tolerance)
        if row is None:
            row = self._split(z)
            if row is None:
                return
        added, skipped = self.window.merge(row, z)
        self.stats.elements_skipped += skipped
        if added:
            self._solve()
            self.stats.measurements_used += 1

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
        """Solver figures for ``/diagnostics``."""
        return {'solver': self.config.solver, 'status': self.status,
                'window_nodes': self.window.count, 'qp_steps': self.qp_steps}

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

    def _solve(self) -> None:
        """One real-time iteration, or a converged solve; keep the iterate if it fails."""
        start = time.perf_counter()
        win, rti = self.window, self._rti
        if self._nlpsol is None:
            rti.args[0][:] = win.w
            rti.args[1][:] = win.p
            rti.run()
            w_next, self.status = rti.res[0], 'rti'
            if rti.res[2][0] > 0.0:
                self._qp.args[0][:] = win.w
                self._qp.args[1][:] = win.p
                self._qp.run()
                w_next, self.status = self._qp.res[0], 'rti_bounded'
                self.qp_steps += 1
        else:
            lbw, ubw = self._bounds(win.p)
            sol = self._nlpsol(x0=win.w, p=win.p, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
            w_next = sol['x'].full().reshape(-1)
            stats = self._nlpsol.stats()
            self.status = ('converged' if stats['success'] else
                           f"not_converged ({stats['return_status']})")
            rti.args[0][:] = w_next
            rti.args[1][:] = win.p
            rti.run()
        if math.isfinite(w_next.sum() + rti.res[1].sum()):
            win.w[:] = w_next
            self._sigma[:] = rti.res[1]
        else:
            self.status = 'failed'
        self.solve_time = time.perf_counter() - start

"""
The OCP (23) solved to convergence at every sample: the reference the RTI is measured by.

Same problem as the RTI (:class:`~.ocp.TrackingOcp`, stated once), solved by ipopt or by
fatrop (a structure-exploiting interior-point method for OCPs: it needs the stage-wise
layout of :meth:`TrackingOcp.nlp` and the equality flags of the constraints).  The primal
warm start is the same shifted plan the RTI starts from; the multipliers of the previous
solve are reused as they are (ipopt's ``warm_start_init_point``).
"""

from __future__ import annotations

from typing import Any, Mapping

import casadi as ca
import numpy as np

from .ocp import TrackingOcp

__all__ = ['ConvergedSolver', 'SOLVERS']

#: Options per solver (quiet); the tolerance is set by :class:`ConvergedSolver`.
SOLVERS = {
    'ipopt': {'ipopt.print_level': 0, 'print_time': False, 'ipopt.sb': 'yes',
              'ipopt.max_iter': 500, 'ipopt.warm_start_init_point': 'yes',
              'ipopt.mu_init': 1e-3, 'ipopt.warm_start_bound_push': 1e-9,
              'ipopt.warm_start_mult_bound_push': 1e-9},
    'fatrop': {'print_time': False, 'structure_detection': 'auto', 'expand': True,
               'fatrop.print_level': 0, 'fatrop.max_iter': 500},
}


class ConvergedSolver:
    """An nlpsol of the OCP; :meth:`solve` maps ``[X, U, S]`` guesses to solutions."""

    def __init__(self, ocp: TrackingOcp, solver: str = 'ipopt', tol: float = 1e-8,
                 options: Mapping[str, Any] | None = None) -> None:
        """
        Build the NLP solver ``solver`` ('ipopt' or 'fatrop') once, to tolerance ``tol``.

        ``options`` override the nlpsol options of :data:`SOLVERS`; the multipliers are
        reused only while ipopt's ``warm_start_init_point`` is on.
        """
        self.ocp = ocp
        self.name = solver
        nlp = ocp.nlp()
        opts = {**SOLVERS[solver], f'{solver}.tol': tol, **(options or {})}
        self._reuse_duals = opts.get('ipopt.warm_start_init_point') == 'yes'
        if solver == 'fatrop':
            opts['equality'] = nlp['equality']
        self._solver = ca.nlpsol(f'nmpc_{solver}', solver, nlp['nlp'], opts)
        self._lbg = nlp['lbg']
        self._ubg = nlp['ubg']
        self._lbx = nlp['lbx']
        self._ubx = nlp['ubx']
        self._lam_g = None
        self._lam_x = None

    def reset(self) -> None:
        """Forget the multipliers of the last solve."""
        self._lam_g = None
        self._lam_x = None

    def solve(self, p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, str, int]:
        """
        Solve from the guess ``w`` = [X, U, S]; return the solution, status and iterations.

        The status is ``'ok'`` on success, else the solver's return status word.
        """
        p = p.copy()
        p[2] = w[2] + np.arctan2(np.sin(p[2] - w[2]), np.cos(p[2] - w[2]))
        args = {'x0': self.ocp.to_staged(w), 'p': p, 'lbg': self._lbg(p), 'ubg': self._ubg,
                'lbx': self._lbx, 'ubx': self._ubx}
        if self._lam_g is not None and self._reuse_duals:
            args['lam_g0'] = self._lam_g
            args['lam_x0'] = self._lam_x
        sol = self._solver(**args)
        stats = self._solver.stats()
        ok = bool(stats.get('success', False))
        if ok:
            self._lam_g = sol['lam_g']
            self._lam_x = sol['lam_x']
        else:
            self.reset()
        status = 'ok' if ok else str(stats.get('return_status', 'failed'))
        return (self.ocp.from_staged(np.asarray(sol['x']).ravel()), status,
                int(stats.get('iter_count', 0)))

"""
``p3at bench`` control: the NMPC step on the paper's real-robot problem, beside baselines.

The problem (paper section IV.C): N = 20 intervals of dt = 0.25 s (T_H = 5 s), RK4, M =
diag(10, 10, 0.01), L = diag(10, 10), W = 2e5, bounds 0 <= v <= 2, |w| <= 2; the reference
circle of radius 2 m at vr = 0.5 m/s with one obstacle on it at (-2, 0), r_o = 0.3 m,
eps = 0.1; control period 0.25 s; 400 closed-loop steps (100 s, four passes of the
obstacle) of the in-process simulation on the true state, with Table I actuator noise and
seed 1 for every setup (common random numbers), from the default 0.3 m / 0.2 rad offset.

Setups, all measured in the same run: the RTI compiled to C and on the CasADi VM (with one
obstacle slot, as the problem has, and with the default four), the same OCP solved to
convergence at every step by ipopt (tuned: the previous multipliers and a small initial
barrier parameter, the ratio's reference; and with its default options) and by fatrop
(:mod:`p3at_nmpc.control.converged`), and
do-mpc 5 (its default collocation and ipopt; a benchmark-only extra, measured only when
``do_mpc`` imports), and the hybrid of :mod:`p3at_nmpc.control.hybrid` (DFL in free space,
this NMPC -- the RTI compiled, four slots -- near the obstacle: its mean is what the switch
saves).  A step is the whole ``compute()`` call, Python included, timed with
``time.perf_counter``; one untimed call warms each setup up, and the garbage collector runs
as it does in a node: on, after the heap built at the start is collected and frozen
(pausing it hid its collections from the figures).

Two ways of running a setup: *back to back* (every setup above: the steps follow each other
at once, the caches hot) and *paced* (:data:`PACED`: one step per :data:`PACE` = 0.1 s, the
node's control period, the process asleep between, as in ``nmpc_node``; the sleep is outside
the timed call).  The paced row's ``x_back_to_back`` is its mean over its back-to-back
setup's, measured in the same run.  Figures per setup: ``mean_ms, p50_ms, p99_ms, max_ms``,
``speedup_vs_ipopt`` (ipopt's mean over this mean), ``rms_m`` (tracking RMS for t >= 10 s)
and ``rms_vs_ipopt`` (this RMS over ipopt's).
"""

from __future__ import annotations

import gc
import time
from typing import Any

import numpy as np

from ..config import SharedConfig
from ..control.dfl import DflConfig
from ..control.hybrid import HybridConfig, HybridController
from ..control.nmpc import NmpcConfig, NmpcController
from ..evaluation.timing import timing_stats
from ..interfaces import ControlInfo
from ..loop.perception_loop import PerceptionLoop
from ..loop.simulation import Simulation
from ..perception.config import PerceptionConfig
from ..perception.laser import LaserConfig
from ..trajectory import make_trajectory

__all__ = ['run', 'paper_problem', 'SETUPS', 'PERCEIVED']

#: ipopt as it comes: no multiplier warm start, the default barrier start.
IPOPT_DEFAULTS = {'ipopt.warm_start_init_point': 'no', 'ipopt.mu_init': 0.1}

#: Setup name -> (NmpcConfig overrides on the paper's real-robot settings, solver options).
SETUPS = {
    'rti codegen (1 slot)': ({'max_obstacles': 1}, None),
    'rti codegen (4 slots)': ({'max_obstacles': 4}, None),
    'rti vm (1 slot)': ({'max_obstacles': 1, 'codegen': False}, None),
    'ipopt converged': ({'max_obstacles': 1, 'solver': 'ipopt'}, None),
    'ipopt converged, default options': ({'max_obstacles': 1, 'solver': 'ipopt'},
                                         IPOPT_DEFAULTS),
    'fatrop converged': ({'max_obstacles': 1, 'solver': 'fatrop'}, None),
}
#: The RTI that knows no obstacle and avoids the one the plant's laser shows it.
PERCEIVED = 'rti codegen, perceived (4 slots)'

#: The hybrid's row: its NMPC is the RTI of this setup.
HYBRID = 'hybrid (rti codegen, 4 slots)'

#: Samples before this time [s] are the transient from the initial offset.
TRANSIENT = 10.0

#: The paced setups: name -> the back-to-back setup they run one step per PACE.
PACED = {'rti codegen (4 slots), paced 10 Hz': 'rti codegen (4 slots)'}
#: The paced setups' period [s]: the node's control period.
PACE = 0.1


class Paced:
    """A controller whose ``compute`` waits for the next period of the wall clock first."""

    def __init__(self, controller: Any, period: float) -> None:
        """Run ``controller`` (every other attribute is its own) once per ``period`` [s]."""
        self.controller = controller
        self.period = period
        self._next: float | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.controller, name)

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Sleep until the next period starts, then run the step; the sleep is not timed."""
        now = time.perf_counter()
        if self._next is not None and self._next > now:
            time.sleep(self._next - now)
        self._next = max(now, self._next or now) + self.period
        return self.controller.compute(x_hat, t)


def paper_problem() -> tuple[SharedConfig, NmpcConfig]:
    """Return the shared world and the NMPC settings of the paper's real-robot experiment."""
    shared = SharedConfig(dt=0.25)
    config = NmpcConfig(horizon_steps=20, horizon_dt=0.25, integrator_steps=2,
                        state_weight=(10.0, 10.0, 0.01), control_weight=(10.0, 10.0),
                        slack_weight=2e5)
    return shared, config


def _measure(shared: SharedConfig, controller, steps: int,
             perception: PerceptionLoop | None = None) -> dict[str, float]:
    """
    Warm up, then run the closed loop; timing figures and the tracking RMS.

    With ``perception`` the plant's laser scans the world and the controller avoids what
    the scans show; a step is then the NMPC's step plus the extraction and tracking of the
    scans that arrived since the previous one.
    """
    controller.compute(np.array(shared.initial_pose), 0.0)
    controller.reset()
    gc.collect()
    gc.freeze()  # as a node settles its heap before its first step (ros/node_base.py)
    laser = LaserConfig() if perception is not None else None
    simulation = Simulation(shared, controller, duration=steps * shared.dt, laser=laser,
                            perception=perception)
    try:
        result = simulation.run()
    finally:
        gc.unfreeze()
    figures = timing_stats(result.step_time)
    error = result.tracking_error()[result.after(TRANSIENT)]
    figures['rms_m'] = float(np.sqrt(np.mean(error ** 2)))
    figures['collisions'] = result.collisions
    figures['failed_steps'] = int(sum(s != 'ok' for s in result.status))
    if perception is not None:
        used = max(perception.scans_used, 1)
        figures['extraction_mean_ms'] = 1e3 * perception.extraction_time_total / used
        figures['extraction_max_ms'] = 1e3 * perception.extraction_time_max
        figures['min_clearance_m'] = float(np.min(result.clearance))
    return figures


def _perceived(shared: SharedConfig, base: NmpcConfig, steps: int) -> dict[str, float]:
    """Measure the RTI with four slots knowing no obstacle: it finds the paper's in the scans."""
    config = NmpcConfig(**{**base.__dict__, 'max_obstacles': 4})
    controller = NmpcController.from_shared(config, shared)
    perception = PerceptionLoop(PerceptionConfig(from_scan=True), (), shared.laser_mount,
                                shared.obstacle_epsilon)
    figures = _measure(shared, controller, steps, perception)
    extraction_per_step = figures['extraction_mean_ms'] * LaserConfig().rate * shared.dt
    figures['step_with_extraction_mean_ms'] = figures['mean_ms'] + extraction_per_step
    return figures


def run(quick: bool = False) -> dict[str, dict[str, float]]:
    """Measure every setup; ``quick`` runs 60 steps instead of 400 (a smoke run)."""
    steps = 60 if quick else 400
    shared, base = paper_problem()
    results: dict[str, dict[str, float]] = {}
    row: dict[str, str] = {}  # setup -> its row (renamed where no compiler is found)
    for name, (overrides, options) in SETUPS.items():
        config = NmpcConfig(**{**base.__dict__, **overrides})
        controller = NmpcController.from_shared(config, shared, solver_options=options)
        row[name] = name
        if overrides.get('solver', 'rti') == 'rti' and config.codegen and \
                controller.backend != 'codegen':
            row[name] = name.replace('codegen', 'vm (no compiler)')
        results[row[name]] = _measure(shared, controller, steps)
    for name, back_to_back in PACED.items():
        config = NmpcConfig(**{**base.__dict__, **SETUPS[back_to_back][0]})
        controller = Paced(NmpcController.from_shared(config, shared), PACE)
        figures = results[name] = _measure(shared, controller, steps)
        figures['x_back_to_back'] = figures['mean_ms'] / results[row[back_to_back]]['mean_ms']
    results[PERCEIVED] = _perceived(shared, base, steps)
    hybrid = HybridController.from_shared(HybridConfig(), shared, base, DflConfig())
    results[HYBRID if hybrid.nmpc.backend == 'codegen' else
            HYBRID.replace('codegen', 'vm (no compiler)')] = _measure(shared, hybrid, steps)
    dompc = _dompc_controller(shared, base)
    if dompc is not None:
        results['do-mpc default (collocation, ipopt)'] = _measure(shared, dompc, steps)
    ipopt = results['ipopt converged']
    for figures in results.values():
        figures['speedup_vs_ipopt'] = ipopt['mean_ms'] / figures['mean_ms']
        figures['rms_vs_ipopt'] = figures['rms_m'] / ipopt['rms_m']
    return results


class _DompcController:
    """do-mpc's MPC on the same cost, bounds and soft obstacle constraint (a baseline)."""

    def __init__(self, do_mpc, shared: SharedConfig, config: NmpcConfig) -> None:
        import casadi as ca
        from ..model import error_state
        self.trajectory = make_trajectory(shared)
        model = do_mpc.model.Model('continuous')
        pos = model.set_variable('_x', 'pose', (3, 1))
        u = model.set_variable('_u', 'u', (2, 1))
        ref = model.set_variable('_tvp', 'ref', (5, 1))
        model.set_rhs('pose', ca.vertcat(u[0] * ca.cos(pos[2]), u[0] * ca.sin(pos[2]), u[1]))
        xe = error_state(pos, ref[:3])
        ue = ca.vertcat(ref[3] * ca.cos(xe[2]) - u[0], ref[4] - u[1])
        m, w = np.asarray(config.state_weight), np.asarray(config.control_weight)
        model.set_expression('stage', ca.sum1(m * xe ** 2) + ca.sum1(w * ue ** 2))
        model.set_expression('terminal', ca.sum1(m * xe ** 2))
        model.set_expression('margin', -(ca.sumsqr(pos[:2] - ca.DM([-2.0, 0.0])) /
                                         (0.3 * 1.1) ** 2 - 1.0))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = config.horizon_steps
        mpc.settings.t_step = config.horizon_dt
        mpc.settings.store_full_solution = False
        mpc.settings.supress_ipopt_output()
        mpc.set_objective(lterm=model.aux['stage'], mterm=model.aux['terminal'])
        mpc.set_rterm(u=np.zeros((2, 1)))
        mpc.bounds['lower', '_u', 'u'] = np.array([[shared.v_min], [-shared.w_max]])
        mpc.bounds['upper', '_u', 'u'] = np.array([[shared.v_max], [shared.w_max]])
        mpc.set_nl_cons('obstacle', model.aux['margin'], ub=0.0, soft_constraint=True,
                        penalty_term_cons=config.slack_weight)
        template = mpc.get_tvp_template()
        offsets = config.horizon_dt * np.arange(config.horizon_steps + 1)

        def tvp(t_now):
            r = self.trajectory(float(np.ravel(t_now)[0]) + offsets)
            for k in range(len(offsets)):
                template['_tvp', k, 'ref'] = np.array([r.x[k], r.y[k], r.theta[k], r.v[k],
                                                       r.w[k]])
            return template

        mpc.set_tvp_fun(tvp)
        mpc.setup()
        self.mpc = mpc
        self._started = False

    def reset(self) -> None:
        self._started = False

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        import time
        start = time.perf_counter()
        x = np.asarray(x_hat, dtype=float).reshape(3, 1)
        if not self._started:
            self.mpc.x0 = x
            self.mpc.set_initial_guess()
            self._started = True
        self.mpc.t0 = float(t)
        u = np.asarray(self.mpc.make_step(x)).ravel()
        r = self.trajectory(t)
        info = ControlInfo(status='ok' if self.mpc.solver_stats['success'] else 'failed',
                           reference=np.array([r.x, r.y, r.theta, r.v, r.w], dtype=float))
        info.solve_time = time.perf_counter() - start
        return u, info


def _dompc_controller(shared: SharedConfig, config: NmpcConfig):
    """do-mpc on the problem, or None where it is not installed (it is no dependency)."""
    try:
        import do_mpc
    except ImportError:
        return None
    return _DompcController(do_mpc, shared, config)

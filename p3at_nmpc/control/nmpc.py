"""
The NMPC tracking controller with obstacle avoidance (paper section III.B, (23)).

At every sample the controller solves the OCP (23) of :mod:`.ocp` (multiple shooting, RK4,
weights ``L`` and ``M``, bounds (15)-(16), each obstacle as the slack-relaxed (19) with
weight ``W``) from a warm start and applies the first control:

- ``solver: rti`` (default) -- one Gauss-Newton real-time iteration (:mod:`.rti`): the
  linearisation, a dense condensed QP solved exactly by DAQP and the expansion, fused into
  one Function, compiled to C once and cached (:mod:`.codegen`; the CasADi VM where no
  compiler exists);
- ``solver: ipopt | fatrop`` -- the same OCP solved to convergence every sample
  (:mod:`.converged`), the reference for the RTI's accuracy and speed.

Horizon.  The shooting grid (``horizon_steps`` N intervals of ``horizon_dt`` h) is separate
from the control period: the warm start is the previous plan shifted by the time that
really passed, by interpolation (:class:`.warmstart.PlanShift`).  The default is the
paper's real-robot horizon, T_H = 5 s at h = 0.25 s (N = 20), whatever the control period:
with it the NMPC passes an obstacle on its path with zero slack, whereas with the paper's
simulation horizon (T_H = 1 s at 0.1 s) a converged NMPC stops in front of it for good
(``docs/background.md``) and so, without help, does the RTI.  The warm start is committed to
one side of an obstacle it runs into (``commit_margin``, :class:`.warmstart.SideCommitment`),
which lets the short horizons pass too.  It acts with the default horizon as well, at every
pass of an obstacle: in the shipped scenario (140 s, five passes) it moved warm-start nodes
on 94 of 1,400 steps (111 nodes), a few steps before each pass.

Failures.  A QP that fails, or any non-finite number in the result, makes the controller
follow the previous plan, shifted, for at most ``max_fallback_steps`` samples and then
command zero velocity; :class:`~p3at_nmpc.interfaces.ControlInfo` reports the status word
(``ok``, ``qp_failed``, ``nonfinite``, or the converged solver's return status) and the
number of consecutive fallback samples.  A non-finite pose or time, or one out of range
(:func:`.guards.valid_input`), is answered with zero velocity and the status
``invalid_input``.  :meth:`NmpcController.inject_failure` is the test hook: it poisons the
next solver inputs with a NaN, so the real detection runs.

Infeasible avoidance.  A solution whose slack of (19) exceeds what an obstacle's back-off
absorbs (``1 - 1/(1 + eps)^2``, 0.174 for eps = 0.1) runs the plan into the real obstacle.
When that plan would take the robot into an inflated obstacle (or deeper into one it is
already in) within ``avoidance_lookahead`` seconds, the controller commands zero velocity
with the status ``infeasible`` and says why in :attr:`NmpcController.blocked`
(:mod:`.avoidance`: why a far infeasibility does not stop the robot, and why an obstacle
that appears on the robot still lets it drive out).  The plan is kept as the next warm start,
so that the robot drives on as soon as a solution needs no more slack (the obstacles moved);
boxed in, it stands.  With avoidance feasible the slack is 0 and the check costs one look
at the slacks (about 1 us).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Any, Mapping, Sequence

import numpy as np

from .avoidance import AvoidanceCheck, Blocked, RELEASE_SAMPLES
from .converged import ConvergedSolver
from .guards import MAX_TIME, valid_input
from .ocp import obstacle_slots, OcpSpec, TrackingOcp
from .rti import build_rti
from .warmstart import PlanShift, SideCommitment
from ..config import param, SharedConfig
from ..interfaces import ControlInfo
from ..numerics.codegen import Compiled, compiled
from ..numerics.fastcall import BufferedFunction
from ..obstacles import Obstacle, obstacles_from_config, same_obstacles
from ..trajectory import make_trajectory, Trajectory

__all__ = ['NmpcConfig', 'NmpcController']

_TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class NmpcConfig:
    """Parameters of the NMPC (23); the defaults are the paper's real-robot settings."""

    horizon_steps: int = param(
        20, 'shooting intervals N of the horizon T_H = N horizon_dt (paper, real robot: 20)',
        lo=1, hi=200, runtime=False)
    horizon_dt: float = param(
        0.25, 'shooting interval h [s]; need not equal dt (real robot: 0.25; the paper '
        'simulation used 0.1 with N = 10, which needs commit_margin to pass obstacles)',
        lo=0.0, lo_open=True, hi=10.0, runtime=False)
    integrator_steps: int = param(2, 'RK4 steps per shooting interval', lo=1, hi=100,
                                  runtime=False)
    state_weight: tuple[float, ...] = param(
        (10.0, 10.0, 0.01), 'M = diag(m_x, m_y, m_theta) on the error state xe (3) in (23)',
        length=3, lo=0.0, hi=1e8, runtime=False)
    control_weight: tuple[float, ...] = param(
        (10.0, 10.0), 'L = diag(l_v, l_w) on the error controls ue (5) in (23); positive',
        length=2, lo=0.0, lo_open=True, hi=1e8, runtime=False)
    slack_weight: float = param(2e5, 'W of (23) on each obstacle slack S_i of (19)', lo=0.0,
                                lo_open=True, hi=1e12, runtime=False)
    max_obstacles: int = param(
        4, 'obstacle slots in the OCP: up to this many obstacles without rebuilding', lo=1,
        hi=64, runtime=False)
    solver: str = param('rti', 'rti: one Gauss-Newton real-time iteration per sample; '
                        'ipopt | fatrop: the same OCP solved to convergence (reference)',
                        choices=('rti', 'ipopt', 'fatrop'), runtime=False)
    codegen: bool = param(True, 'compile the RTI to C once (cached); false: CasADi VM',
                          runtime=False)
    max_fallback_steps: int = param(
        5, 'after a failed solve, follow the shifted previous plan for at most this many '
        'samples, then command zero velocity', lo=0, hi=100000)
    commit_margin: float = param(
        0.2, 'commit warm-start nodes heading into an obstacle to one side within this '
        'distance beyond r_o (1 + eps) [m]; 0: off', lo=0.0, hi=10.0)
    avoidance_lookahead: float = param(
        0.5, 'a plan whose slack of (19) exceeds what the back-off absorbs stops the robot '
        '(status infeasible) if within this time it takes the robot into an inflated '
        'obstacle, or deeper into one [s]; the first shooting interval is always checked',
        lo=0.0, hi=1000.0)


class NmpcController:
    """The NMPC of (23): ``compute(x_hat, t) -> (u, info)`` (docs/design.md, section 1)."""

    def __init__(self, config: NmpcConfig, trajectory: Trajectory,
                 obstacles: Sequence[Obstacle] = (),
                 limits: tuple[float, float, float] = (0.0, 2.0, 2.0),
                 solver_options: Mapping[str, Any] | None = None) -> None:
        """
        Build the OCP and its solver once; ``limits`` = (v_min, v_max, w_max) of (15).

        ``solver_options`` override the converged solver's nlpsol options (benchmarks).
        """
        self.config = config
        self.trajectory = trajectory
        self.limits = tuple(float(v) for v in limits)
        spec = OcpSpec(config.horizon_steps, config.horizon_dt, config.integrator_steps,
                       tuple(config.state_weight), tuple(config.control_weight),
                       config.slack_weight, config.max_obstacles, *self.limits)
        self.ocp = TrackingOcp(spec)
        n, m = spec.horizon_steps, spec.max_obstacles
        if config.solver == 'rti':
            function = build_rti(self.ocp)
            result = compiled(function, ('daqp',)) if config.codegen else \
                Compiled(function, 'vm', 'codegen disabled')
            self.backend = result.backend
            self._rti: BufferedFunction | None = BufferedFunction(result.function)
            self._converged: ConvergedSolver | None = None
            arg = self._rti.args[0]
        else:
            self.backend = config.solver
            self._rti = None
            self._converged = ConvergedSolver(self.ocp, config.solver, options=solver_options)
            arg = np.zeros(self.ocp.n_p + self.ocp.n_w)
        self._arg = arg
        n_p = self.ocp.n_p
        self._x0 = arg[0:3]
        self._ref = arg[3:3 + 5 * (n + 1)].reshape(n + 1, 5)
        self._slots = arg[3 + 5 * (n + 1):n_p].reshape(m, self.ocp.slot)
        self._X = arg[n_p:n_p + 3 * (n + 1)].reshape(n + 1, 3)
        self._U = arg[n_p + 3 * (n + 1):n_p + 3 * (n + 1) + 2 * n].reshape(n, 2)
        self._S = arg[n_p + 3 * (n + 1) + 2 * n:]
        self._plan = np.zeros(self.ocp.n_w)  # the last solved [X, U, S], made at _plan_t
        self._plan_t = 0.0
        self._offsets = spec.horizon_dt * np.arange(n + 1)
        self._shift = PlanShift(n, spec.horizon_dt)
        self._commit = SideCommitment(config.commit_margin)
        self._avoidance = AvoidanceCheck(spec.horizon_dt, config.avoidance_lookahead)
        #: Why the last sample stopped the robot (status ``infeasible``), or None.
        self.blocked: Blocked | None = None
        self._last_block: Blocked | None = None
        self._feasible_run = 0
        self._inject = 0
        self.obstacles: tuple[Obstacle, ...] = ()
        self.set_obstacles(obstacles)
        self.reset()

    @classmethod
    def from_shared(cls, config: NmpcConfig, shared: SharedConfig,
                    **kwargs: Any) -> 'NmpcController':
        """Build from the shared configuration: its trajectory, obstacles and limits."""
        return cls(config, make_trajectory(shared), obstacles_from_config(shared),
                   (shared.v_min, shared.v_max, shared.w_max), **kwargs)

    @property
    def horizon(self) -> float:
        """Return the prediction horizon T_H [s]."""
        return self.ocp.spec.horizon

    @property
    def max_obstacles(self) -> int:
        """Return how many obstacles the built OCP takes (``max_obstacles``)."""
        return self.config.max_obstacles

    @property
    def max_fallback_steps(self) -> int:
        """Return how many failed samples follow the previous plan before a stop."""
        return self.config.max_fallback_steps

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """
        Replace the obstacles (ValueError beyond ``max_obstacles``); nothing is rebuilt.

        The same obstacles moved a little (:func:`~p3at_nmpc.obstacles.same_obstacles`: a
        perceived obstacle refined, a moving one on its way) keep the sides committed to
        and the avoidance judgement; others start both afresh.
        """
        obstacles = tuple(obstacles)
        same = same_obstacles(self.obstacles, obstacles)
        self._slots[:] = obstacle_slots(obstacles, self.ocp.spec)
        self.obstacles = obstacles
        sides = dict(self._commit.sides)
        self._commit.set_obstacles(self._slots)
        self._avoidance.set_obstacles(self.obstacles)
        if same:
            self._commit.sides.update(sides)
        else:
            self._last_block = None  # new obstacles: judge avoidance afresh

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Track ``trajectory`` from the next sample on; the plan stays the warm start."""
        self.trajectory = trajectory

    def update_config(self, config: NmpcConfig) -> None:
        """
        Apply a runtime change (``max_fallback_steps``, ``commit_margin``, ...).

        Fields that shape the OCP are fixed once built: changing them raises ValueError.
        """
        fixed = ('horizon_steps', 'horizon_dt', 'integrator_steps', 'state_weight',
                 'control_weight', 'slack_weight', 'max_obstacles', 'solver', 'codegen')
        changed = [f for f in fixed if getattr(config, f) != getattr(self.config, f)]
        if changed:
            raise ValueError(f'{", ".join(changed)} cannot change without rebuilding')
        self.config = config
        self._commit.margin = config.commit_margin
        self._avoidance.lookahead = config.avoidance_lookahead

    def summary(self) -> str:
        """One line for the log: solver, backend, horizon."""
        spec = self.ocp.spec
        return (f'NMPC {self.config.solver} ({self.backend}), T_H = {spec.horizon:g} s '
                f'(N = {spec.horizon_steps}, h = {spec.horizon_dt:g} s), '
                f'{len(self.obstacles)} of {spec.max_obstacles} obstacle slots')

    def reset(self) -> None:
        """Forget the plan: the next sample starts cold, from the reference."""
        self._has_plan = False
        self._fallback = 0
        self.blocked = None
        self._last_block = None
        self._commit.reset()
        if self._converged is not None:
            self._converged.reset()

    def warm_start(self, X: np.ndarray, U: np.ndarray, t: float) -> None:
        """
        Take ``X`` (N + 1, 3) and ``U`` (N, 2) as the plan made at ``t``, with zero slacks.

        The next :meth:`compute` starts its iteration from it (shifted to its time) instead
        of from the reference: the hybrid's bumpless transfer hands over the DFL's prediction
        (:mod:`.hybrid`).  Sides committed to are forgotten.
        """
        n = self.ocp.spec.horizon_steps
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        if X.shape != (n + 1, 3) or U.shape != (n, 2):
            raise ValueError(f'a warm start needs X ({n + 1}, 3) and U ({n}, 2), got '
                             f'{X.shape} and {U.shape}')
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
            raise ValueError('a warm start must be finite')
        v_min, v_max, w_max = self.limits
        self._plan[:3 * (n + 1)] = X.reshape(-1)
        self._plan[3 * (n + 1):3 * (n + 1) + 2 * n] = np.column_stack(
            [np.clip(U[:, 0], v_min, v_max), np.clip(U[:, 1], -w_max, w_max)]).reshape(-1)
        self._plan[3 * (n + 1) + 2 * n:] = 0.0
        self._plan_t = float(t)
        self._has_plan = True
        self._fallback = 0
        self._commit.reset()

    def inject_failure(self, samples: int = 1) -> None:
        """Test hook: make the next ``samples`` solves fail (a NaN in their input)."""
        self._inject = int(samples)

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Return the command ``[v, w]`` for pose ``x_hat`` at trajectory time ``t`` [s]."""
        start = time.perf_counter()
        x_hat = np.array(x_hat, dtype=float).reshape(-1)
        if not valid_input(x_hat, t):
            info = ControlInfo(status='invalid_input', fallback_steps=self._fallback,
                               reference=self._reference_at(t))
            info.solve_time = time.perf_counter() - start
            return np.zeros(2), info
        x_hat[2] = math.remainder(x_hat[2], _TWO_PI)  # heading wrapped to [-pi, pi]
        ref = self.trajectory(t + self._offsets)
        self._ref[:, 0] = ref.x
        self._ref[:, 1] = ref.y
        self._ref[:, 2] = ref.theta
        self._ref[:, 3] = ref.v
        self._ref[:, 4] = ref.w
        reference = self._ref[0].copy()
        self._warm_start(x_hat, t, ref.theta)
        shifted_u = self._U[0].tolist()
        self._x0[:] = x_hat
        status, iterations = self._solve()
        if status == 'ok':
            self._fallback = 0
            self._has_plan = True
            self._plan[:] = self._arg[self.ocp.n_p:]
            self._plan_t = t
            v, w = self._U[0].tolist()
            self.blocked = self._held_block(
                self._avoidance.blocked(x_hat, self._X, self._U, self._S))
            if self.blocked is not None:
                status, v, w = 'infeasible', 0.0, 0.0
        else:
            self._fallback += 1
            if self._fallback <= self.config.max_fallback_steps and self._has_plan:
                v, w = shifted_u
            else:
                v, w = 0.0, 0.0
                self._has_plan = False
        v_min, v_max, w_max = self.limits
        u = np.array([min(max(v, v_min), v_max), min(max(w, -w_max), w_max)])
        info = ControlInfo(status=status, iterations=iterations,
                           max_slack=max(float(self._S.max()), 0.0),
                           fallback_steps=self._fallback, predicted=self._X.copy(),
                           predicted_dt=self.ocp.spec.horizon_dt,
                           reference=reference)
        info.solve_time = time.perf_counter() - start
        return u, info

    def slack_beyond_backoff(self) -> tuple[float, float, int]:
        """
        Return the last solve's slack that exceeds its obstacle's back-off most.

        As ``(S_i, S_bar_i, i)``, ``S_bar_i = 1 - 1/(1 + eps_i)^2`` the slack that the
        back-off absorbs (:mod:`.avoidance`): ``S_i > S_bar_i`` means the plan entered obstacle
        ``i``.  ``(0.0, 0.0, -1)`` without obstacles.
        """
        excess, i = self._avoidance.excess(self._S)
        if i < 0:
            return 0.0, 0.0, -1
        return float(self._S[i]), float(self._avoidance.backoff[i]), i

    def _reference_at(self, t: float) -> np.ndarray:
        """Return the nominal reference [xr, yr, thr, vr, wr] at ``t`` (zeros if ``t`` is bad)."""
        if not (math.isfinite(t) and abs(t) <= MAX_TIME):
            return np.zeros(5)
        r = self.trajectory(t)
        return np.array([r.x, r.y, r.theta, r.v, r.w], dtype=float)

    def _held_block(self, blocked: Blocked | None) -> Blocked | None:
        """
        Keep a stopped robot stopped until ``RELEASE_SAMPLES`` plans in a row are feasible.

        Boxed in, successive real-time iterations alternate between plans that enter an
        obstacle and plans that look feasible for one sample; without this hysteresis the
        robot lurches forward between the stops.
        """
        if blocked is not None:
            self._feasible_run = 0
            self._last_block = blocked
            return blocked
        if self._last_block is None:
            return None
        self._feasible_run += 1
        if self._feasible_run < RELEASE_SAMPLES:
            return self._last_block
        self._last_block = None
        return None

    def _warm_start(self, x_hat: np.ndarray, t: float, ref_theta: np.ndarray) -> None:
        """
        Shift the last solved plan to ``t`` (or start cold), then commit it to a side.

        The shift always starts from the last solution, so that while solves fail the
        fallback follows that plan exactly, however many samples ago it was made.
        """
        if self._has_plan and 0.0 <= t - self._plan_t < self.horizon:
            self._arg[self.ocp.n_p:] = self._plan
            self._shift(self._X, self._U, t - self._plan_t)
            turns = round((self._X[0, 2] - x_hat[2]) / _TWO_PI)
            if turns:
                self._X[:, 2] -= _TWO_PI * turns
        else:
            v_min, v_max, w_max = self.limits
            self._X[:, 0:2] = self._ref[:, 0:2]
            theta = np.unwrap(ref_theta)
            self._X[:, 2] = theta - _TWO_PI * np.round((theta[0] - x_hat[2]) / _TWO_PI)
            self._X[0] = x_hat
            self._U[:, 0] = np.clip(self._ref[:-1, 3], v_min, v_max)
            self._U[:, 1] = np.clip(self._ref[:-1, 4], -w_max, w_max)
            self._S[:] = 0.0
            self._commit.reset()
        self._commit.apply(self._X)

    def _solve(self) -> tuple[str, int]:
        """Run the solver on the prepared input; write the result into the guess in place."""
        if self._inject > 0:
            self._inject -= 1
            self._ref[-1, 0] = np.nan
        n_p = self.ocp.n_p
        if self._rti is not None:
            try:
                self._rti.run()
            except RuntimeError:
                return 'qp_failed', 1
            out, status, iterations = self._rti.res[0], 'ok', 1
        else:
            out, status, iterations = self._converged.solve(self._arg[:n_p].copy(),
                                                            self._arg[n_p:].copy())
        if status == 'ok' and not math.isfinite(out.sum()):  # a NaN or Inf anywhere
            status = 'nonfinite'
        if status == 'ok':
            self._arg[n_p:] = out
        return status, iterations

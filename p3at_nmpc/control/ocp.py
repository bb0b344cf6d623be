"""
The tracking OCP (23) of the NMPC, stated once for every solver that solves it.

Formulation (world frame, multiple shooting).  The decision variables are the poses
``x_k = [x, y, theta]`` at the ``N + 1`` shooting nodes ``t + k h`` (``h`` the shooting
interval, ``T_H = N h``), the controls ``u_k = [v, w]`` held over each interval, and one
slack ``S_i >= 0`` per obstacle (the paper's ``S_i in R+``, one for the whole horizon)::

    min  sum_{k<N} ||xe_k||^2_M + ||ue_k||^2_L  +  ||xe_N||^2_M  +  sum_i W S_i
    s.t. x_0 = x_hat,  x_{k+1} = F(x_k, u_k)           (RK4 of (1), ``substeps`` per h)
         v_min <= v_k <= v_max,  |w_k| <= w_max           (15)-(16)
         ||p_o,i - p_k||^2 / (r_o,i (1 + eps_i))^2 - 1 + S_i >= 0,  k = 1..N    (19)
         the same at the midpoints p_{k+1/2} of F(x_k, u_k),        k = 0..N-1
         S_i >= 0

with ``xe_k = error_state(x_k, x_r(t + k h))`` of (3) and ``ue_k = [vr cos(te) - v, wr - w]``
of (5).  This is the paper's error-frame problem (23) written in world coordinates.  The
map (3) from ``x`` to ``xe`` is, for a given reference pose, a bijection (a rotation and a
translation of the position, a shift of the heading), and the error dynamics (4) are its
time derivative along (1) when the reference itself obeys (1) with ``(vr, wr)``; so the
continuous-time problems are the same problem in two coordinate systems, with the same
cost (written in ``xe`` and ``ue`` here too), the same bounds (15)-(16) on ``u`` (that is,
on their error-frame image (16)) and the same optimal controls.  The world frame keeps the
obstacle constraint (19) a simple function of the decision variables, needs no reference
model inside the integrator (so a reference that is not a unicycle path, a waypoint spline
say, is still exact at the nodes), and gives the predicted path directly.  Discretised,
RK4 of (1) and RK4 of (4) differ by the integration error only, O(h^4) per interval.

The midpoints.  The paper states (19) at the shooting nodes only.  An interval of h = 0.25 s at
1.4 m/s is 35 cm long, half the diameter of an inflated 0.3 m obstacle, so a plan with its
nodes outside can pass through the obstacle between two nodes.  A controller that re-plans
faster than h then deadlocks: its plan waits out the first interval (the robot, facing
inwards at the edge, may not move forwards) and jumps through the obstacle in the second, and
every new plan waits again (at 50 Hz the robot stood 17 s at the obstacle).  With (19) also
at each interval's midpoint (the pose of the first of two RK4 steps, ``F_mid``), a chord
between checked points of 17.5 cm dips at most 1.2 cm into the inflated radius, within its
3 cm back-off.

Inactive obstacle slots (up to ``max_obstacles``) carry ``active = 0``: their rows of (19)
get an infinite lower bound (a constraint that never binds) and their slack stays zero, so
obstacles come and go without rebuilding anything.

Moving obstacles.  A slot carries the obstacle's centre at each of the ``2 N + 1`` points
of time at which (19) is stated (``tau = j h / 2``: node k at ``j = 2 k``, the midpoint
``k + 1/2`` at ``j = 2 k + 1``): (19) at that point is taken to where the obstacle is then,
not where it was seen -- a constant-velocity obstacle at ``p_o + tau v_o``, another robot
along the plan it broadcast (:meth:`~p3at_nmpc.obstacles.Obstacle.centres`); a standing
obstacle has the same centre throughout and the constraint is the paper's.

The parameter vector ``p`` is, column-major, ``x0`` (3), the reference ``[xr, yr, thr, vr,
wr]`` at the ``N + 1`` nodes (5, N + 1), and the obstacle slots ``[r_o (1 + eps), active,
xo_0, yo_0, ..., xo_2N, yo_2N]`` (``slot_size(N)``, max_obstacles).  The primal vector is
``X`` (3, N + 1), ``U`` (2, N), ``S``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from ..model import ca_wrap_angle, error_state, rk4, unicycle
from ..obstacles import constraint_19, Obstacle

__all__ = ['OcpSpec', 'TrackingOcp', 'obstacle_slots', 'slot_size']


@dataclass(frozen=True)
class OcpSpec:
    """The numbers that define the OCP (23); equal specs give the same problem."""

    horizon_steps: int
    horizon_dt: float
    integrator_steps: int
    state_weight: tuple[float, float, float]
    control_weight: tuple[float, float]
    slack_weight: float
    max_obstacles: int
    v_min: float
    v_max: float
    w_max: float

    @property
    def horizon(self) -> float:
        """Return the prediction horizon T_H = N h [s]."""
        return self.horizon_steps * self.horizon_dt


def slot_size(horizon_steps: int) -> int:
    """Return the numbers per obstacle slot: ``r_o (1 + eps)``, active, ``2 N + 1`` centres."""
    return 2 + 2 * (2 * horizon_steps + 1)


def obstacle_slots(obstacles: Sequence[Obstacle], spec: OcpSpec) -> np.ndarray:
    """
    Return the obstacle part of ``p``: rows ``[r_o (1 + eps), active, xo_0, yo_0, ...]``.

    Each active row has the obstacle's centre at ``tau = j h / 2``, ``j = 0 .. 2 N``.
    Unused slots are inactive (radius 1 keeps (19) finite).  ValueError if there are more
    obstacles than slots.
    """
    obstacles = tuple(obstacles)
    if len(obstacles) > spec.max_obstacles:
        raise ValueError(f'{len(obstacles)} obstacles exceed max_obstacles = '
                         f'{spec.max_obstacles} (fixed when the solver is built)')
    n = spec.horizon_steps
    slots = np.zeros((spec.max_obstacles, slot_size(n)))
    slots[:, 0] = 1.0
    times = 0.5 * spec.horizon_dt * np.arange(2 * n + 1)
    for i, o in enumerate(obstacles):
        slots[i, 0:2] = (o.inflated_radius, 1.0)
        slots[i, 2:] = o.centres(times).ravel()
    return slots


class TrackingOcp:
    """The OCP (23) of an :class:`OcpSpec` as CasADi expressions (see the module text)."""

    def __init__(self, spec: OcpSpec) -> None:
        """Build the symbolic pieces: the integrator, the residuals, the constraint (19)."""
        self.spec = spec
        n = spec.horizon_steps
        #: Numbers per obstacle slot (:func:`slot_size`).
        self.slot = slot_size(n)
        self.n_p = 3 + 5 * (n + 1) + self.slot * spec.max_obstacles
        self.n_w = 3 * (n + 1) + 2 * n + spec.max_obstacles
        x = ca.SX.sym('x', 3)
        u = ca.SX.sym('u', 2)
        ref = ca.SX.sym('ref', 5)
        #: ``F(x, u) -> x+``: RK4 of the unicycle (1) over one shooting interval h.
        self.F = ca.Function('F', [x, u],
                             [rk4(unicycle, x, u, spec.horizon_dt, spec.integrator_steps)])
        #: ``F_mid(x, u) -> x_{k+1/2}``: the pose half an interval on, where (19) holds too.
        self.F_mid = ca.Function('F_mid', [x, u], [rk4(unicycle, x, u, 0.5 * spec.horizon_dt,
                                                       max(1, spec.integrator_steps // 2))])
        xe = error_state(x, ref[:3])
        ue = ca.vertcat(ref[3] * ca.cos(xe[2]) - u[0], ref[4] - u[1])
        sq_m = np.sqrt(np.asarray(spec.state_weight, dtype=float))
        sq_l = np.sqrt(np.asarray(spec.control_weight, dtype=float))
        #: Stage least-squares residual ``[sqrt(M) xe; sqrt(L) ue]`` of (23).
        self.stage_residual = ca.Function('r', [x, u, ref], [ca.vertcat(sq_m * xe, sq_l * ue)])
        #: Terminal residual ``sqrt(M) xe_N``.
        self.terminal_residual = ca.Function('rN', [x, ref], [sq_m * xe])

    def split_p(self, p):
        """``x0 (3), ref (5, N+1), obstacles (slot, n_obs)`` views of a parameter vector."""
        n, m = self.spec.horizon_steps, self.spec.max_obstacles
        x0 = p[0:3]
        ref = ca.reshape(p[3:3 + 5 * (n + 1)], 5, n + 1)
        obs = ca.reshape(p[3 + 5 * (n + 1):], self.slot, m)
        return x0, ref, obs

    def split_w(self, w):
        """``X (3, N+1), U (2, N), S (n_obs)`` views of a primal vector."""
        n = self.spec.horizon_steps
        X = ca.reshape(w[0:3 * (n + 1)], 3, n + 1)
        U = ca.reshape(w[3 * (n + 1):3 * (n + 1) + 2 * n], 2, n)
        S = w[3 * (n + 1) + 2 * n:]
        return X, U, S

    @staticmethod
    def obstacle_margin(position, slot, j: int):
        """Return (19) without the slack at the ``j``-th half-node (``tau = j h / 2``)."""
        return constraint_19(position[0] - slot[2 + 2 * j], position[1] - slot[3 + 2 * j],
                             slot[0])

    @staticmethod
    def initial_gap(x0, x_node):
        """``x_hat - x_0`` with the heading difference wrapped (the initial-value embedding)."""
        d = x0 - x_node
        return ca.vertcat(d[0], d[1], ca_wrap_angle(d[2]))

    def nlp(self) -> dict:
        """
        Return the OCP as a stage-structured NLP for a converged solve (ipopt, fatrop).

        The variables are ordered ``z_0, u_0, z_1, u_1, ..., z_N`` with the state augmented
        by the slacks, ``z_k = [x_k; S_k]`` and ``S_{k+1} = S_k`` (the slacks are one value
        for the whole horizon; as constant states they keep the stage structure that
        fatrop detects).  The constraints are, stage by stage, the gap
        ``z_{k+1} - F(z_k, u_k)`` and then the path constraints of node ``k``: ``x_0 = x0``
        at ``k = 0`` (linear: the caller unwraps ``x0``'s heading to within pi of the
        guess), the rows of (19) at ``k >= 1``, then those at the interval's midpoint (a
        function of ``z_k, u_k``); node N's rows close the list.  Returns
        ``{nlp, lbg (a Function of p: it depends on which slots are active), ubg, lbx, ubx,
        equality, order}``.
        """
        spec = self.spec
        n, m = spec.horizon_steps, spec.max_obstacles
        p = ca.SX.sym('p', self.n_p)
        x0, ref, obs = self.split_p(p)
        Z = [ca.SX.sym(f'z{k}', 3 + m) for k in range(n + 1)]
        U = [ca.SX.sym(f'u{k}', 2) for k in range(n)]
        g, lbg, ubg, eq = [], [], [], []

        def rows_19(k: int, position, half: int) -> None:
            for j in range(m):
                g.append(self.obstacle_margin(position, obs[:, j], half) + Z[k][3 + j])
                lbg.append(ca.if_else(obs[1, j] > 0.5, 0.0, -ca.inf))
                ubg.append(ca.inf)
                eq.append(False)

        f = spec.slack_weight * ca.sum1(Z[0][3:])
        w = []
        for k in range(n):
            xk, sk = Z[k][:3], Z[k][3:]
            w += [Z[k], U[k]]
            f += ca.sumsqr(self.stage_residual(xk, U[k], ref[:, k]))
            g.append(Z[k + 1] - ca.vertcat(self.F(xk, U[k]), sk))
            lbg += [0.0] * (3 + m)
            ubg += [0.0] * (3 + m)
            eq += [True] * (3 + m)
            if k == 0:
                g.append(xk - x0)
                lbg += [0.0] * 3
                ubg += [0.0] * 3
                eq += [True] * 3
            else:
                rows_19(k, xk, 2 * k)
            rows_19(k, self.F_mid(xk, U[k]), 2 * k + 1)
        w.append(Z[n])
        rows_19(n, Z[n][:3], 2 * n)
        f += ca.sumsqr(self.terminal_residual(Z[n][:3], ref[:, n]))
        lo, hi = self.primal_bounds()
        order = self.staged_order()
        staged_lo = np.where(order >= 0, lo[np.maximum(order, 0)], 0.0)
        staged_hi = np.where(order >= 0, hi[np.maximum(order, 0)], np.inf)
        return {'nlp': {'x': ca.vertcat(*w), 'p': p, 'f': f, 'g': ca.vertcat(*g)},
                'lbg': ca.Function('lbg', [p], [ca.vertcat(*lbg)]),
                'ubg': np.array([float(v) for v in ubg]),
                'lbx': staged_lo, 'ubx': staged_hi, 'equality': eq, 'order': order}

    def staged_order(self) -> np.ndarray:
        """
        For each staged NLP variable, its index in ``[X, U, S]`` (slacks: node 0's only).

        The staged copies ``S_k`` at ``k >= 1`` map to -1 (they equal ``S_0`` at a
        solution); :meth:`to_staged` fills them from ``S``.
        """
        n, m = self.spec.horizon_steps, self.spec.max_obstacles
        idx = []
        for k in range(n + 1):
            idx += [3 * k, 3 * k + 1, 3 * k + 2]
            idx += list(3 * (n + 1) + 2 * n + np.arange(m)) if k == 0 else [-1] * m
            if k < n:
                idx += [3 * (n + 1) + 2 * k, 3 * (n + 1) + 2 * k + 1]
        return np.array(idx, dtype=int)

    def to_staged(self, w: np.ndarray) -> np.ndarray:
        """Return a primal ``[X, U, S]`` vector in the staged NLP order."""
        order = self.staged_order()
        m = self.spec.max_obstacles
        s = w[len(w) - m:]
        out = np.where(order >= 0, w[np.maximum(order, 0)], 0.0)
        for k in range(1, self.spec.horizon_steps + 1):
            start = k * (5 + m) + 3
            out[start:start + m] = s
        return out

    def from_staged(self, z: np.ndarray) -> np.ndarray:
        """Return the ``[X, U, S]`` vector of a staged NLP primal."""
        order = self.staged_order()
        w = np.zeros(self.n_w)
        w[order[order >= 0]] = z[order >= 0]
        return w

    def primal_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the primal vector: (15)-(16) on U, S >= 0, X free."""
        spec = self.spec
        n, m = spec.horizon_steps, spec.max_obstacles
        lo = np.concatenate([np.full(3 * (n + 1), -np.inf),
                             np.tile([spec.v_min, -spec.w_max], n), np.zeros(m)])
        hi = np.concatenate([np.full(3 * (n + 1), np.inf),
                             np.tile([spec.v_max, spec.w_max], n), np.full(m, np.inf)])
        return lo, hi

"""
One Gauss-Newton real-time iteration of the OCP (23) as a single CasADi Function.

``rti([p; X; U; S]) -> [X+; U+; S+]`` linearises the OCP of :mod:`.ocp` at the guess
``(X, U, S)`` and returns the guess plus the full step of the resulting QP.  Everything
happens inside one Function call (about 1 us of Python overhead through
:class:`~p3at_nmpc.numerics.fastcall.BufferedFunction`), which is code generated and
compiled once (:mod:`.codegen`):

1. Linearisation: ``A_k, B_k`` of the RK4 map, the gaps ``c_k = F(x_k, u_k) - x_{k+1}``,
   the residual Jacobians of (23) (Gauss-Newton Hessian ``2 J^T J``, gradient ``2 J^T r``),
   and (19) at the guess, at the nodes and at the interval midpoints.
2. Condensing: the initial-value gap ``dx_0 = x_hat - x_0`` and the linearised dynamics
   eliminate the state steps (``dx_k = sum_j G_kj du_j + f_k``), which leaves a dense QP in
   the ``2 N`` control steps and the slacks only (N = 20: 40 + n_obs variables).  The
   Hessian is built by the O(N^2) backward recursion ``P_k = Q_k + A_k^T P_{k+1} A_k``,
   ``H_ii = R_i + B_i^T P_{i+1} B_i``, ``H_ij = (S_i^T + B_i^T P_{i+1} A_i) G_ij`` (i > j),
   and the gradient by ``l_k = q_k + Q_k f_k + A_k^T l_{k+1}``, ``g_i = s_i + S_i^T f_i +
   B_i^T l_{i+1}``, never by forming ``J^T J`` of the condensed Jacobian (O(N^3)).
3. The QP is solved exactly by DAQP, a dual active-set method for small dense QPs (it
   factorises the Hessian once and updates the factors as constraints enter and leave the
   working set); the Gauss-Newton Hessian is positive definite in the controls because
   ``L`` is, and the slack block gets a small curvature ``RHO``.  The slack's linear cost
   ``W S`` is exact; the curvature is part of the Hessian approximation only, so it does not
   move the fixed point.
4. Expansion: ``dx_{k+1} = A_k dx_k + B_k du_k + c_k`` recovers the state steps.

Iterated to convergence (guess := result), the full-step Gauss-Newton SQP stops at a KKT
point of the OCP itself: at a fixed point the step is zero, so the QP's optimality
conditions are the NLP's (the Hessian approximation drops out).  Test: ``test_nmpc.py``
compares it with ipopt on the same OCP.
"""

from __future__ import annotations

import casadi as ca

from .ocp import TrackingOcp

__all__ = ['build_rti', 'RHO', 'QP_SOLVER']

#: Curvature of the slack block in the QP Hessian (the cost ``W S`` itself is linear).
RHO = 1.0

#: The dense QP solver (CasADi conic plugin) and its options.
QP_SOLVER = 'daqp'


def build_rti(ocp: TrackingOcp) -> ca.Function:
    """Build the fused linearise-condense-solve-expand Function ``rti(in) -> out``."""
    spec = ocp.spec
    n, m = spec.horizon_steps, spec.max_obstacles
    arg = ca.SX.sym('in', ocp.n_p + ocp.n_w)
    x0, ref, obs = ocp.split_p(arg[:ocp.n_p])
    Xb, Ub, Sb = ocp.split_w(arg[ocp.n_p:])
    lin = _linearisation(ocp, x0, ref, obs, Xb, Ub, Sb)
    lin_fun = ca.Function('rti_linearise', [arg],
                          [lin[k] for k in ('H', 'g', 'A', 'lba', 'lbx', 'ubx', 'expand')])
    du = ca.SX.sym('du', 2 * n + m)
    step = ca.SX.sym('e', lin['expand'].sparsity())
    expand_fun = ca.Function('rti_expand', [arg, step, du],
                             [_expansion(ocp, arg, step, du)])
    qp = ca.conic('rti_qp', QP_SOLVER, {'h': lin['H'].sparsity(), 'a': lin['A'].sparsity()},
                  {'error_on_fail': True})
    a = ca.MX.sym('in', arg.sparsity())
    H, g, A, lba, lbx, ubx, e = lin_fun(a)
    sol = qp(h=H, g=g, a=A, lba=lba, uba=ca.inf, lbx=lbx, ubx=ubx)
    return ca.Function('p3at_nmpc_rti', [a], [expand_fun(a, e, sol['x'])], ['in'], ['out'])


def _linearisation(ocp: TrackingOcp, x0, ref, obs, Xb, Ub, Sb) -> dict:
    """Build the condensed QP (section 2 of the module text) at the guess ``(Xb, Ub, Sb)``."""
    spec = ocp.spec
    n, m = spec.horizon_steps, spec.max_obstacles
    x = ca.SX.sym('x', 3)
    u = ca.SX.sym('u', 2)
    r = ca.SX.sym('r', 5)
    fx = ocp.F(x, u)
    dyn = ca.Function('dyn', [x, u], [fx, ca.jacobian(fx, x), ca.jacobian(fx, u)])
    rs = ocp.stage_residual(x, u, r)
    stage = ca.Function('stage', [x, u, r], [rs, ca.jacobian(rs, x), ca.jacobian(rs, u)])
    rt = ocp.terminal_residual(x, r)
    term = ca.Function('term', [x, r], [rt, ca.jacobian(rt, x)])
    A, B, c, Q, S, R, q, s = [], [], [], [], [], [], [], []
    for k in range(n):
        fk, ak, bk = dyn(Xb[:, k], Ub[:, k])
        A.append(ak)
        B.append(bk)
        c.append(fk - Xb[:, k + 1])
        rk, jx, ju = stage(Xb[:, k], Ub[:, k], ref[:, k])
        Q.append(2 * jx.T @ jx)
        S.append(2 * jx.T @ ju)
        R.append(2 * ju.T @ ju)
        q.append(2 * jx.T @ rk)
        s.append(2 * ju.T @ rk)
    rn, jn = term(Xb[:, n], ref[:, n])
    Q.append(2 * jn.T @ jn)
    q.append(2 * jn.T @ rn)
    # Free response f_k (du = 0) and sensitivities G[k][j] = d dx_k / d du_j (j < k).
    f = [ocp.initial_gap(x0, Xb[:, 0])]
    G: list[list] = [[] for _ in range(n + 1)]
    for k in range(n):
        f.append(A[k] @ f[k] + c[k])
        G[k + 1] = [A[k] @ gj for gj in G[k]] + [B[k]]
    P = [None] * (n + 1)
    ell = [None] * (n + 1)
    P[n] = Q[n]
    ell[n] = q[n] + Q[n] @ f[n]
    for k in range(n - 1, 0, -1):
        P[k] = Q[k] + A[k].T @ P[k + 1] @ A[k]
        ell[k] = q[k] + Q[k] @ f[k] + A[k].T @ ell[k + 1]
    nz = 2 * n + m
    H = ca.SX(nz, nz)
    g = ca.SX(nz, 1)
    for i in range(n):
        bp = B[i].T @ P[i + 1]
        H[2 * i:2 * i + 2, 2 * i:2 * i + 2] = R[i] + bp @ B[i]
        K = S[i].T + bp @ A[i]
        for j in range(i):
            block = K @ G[i][j]
            H[2 * i:2 * i + 2, 2 * j:2 * j + 2] = block
            H[2 * j:2 * j + 2, 2 * i:2 * i + 2] = block.T
        g[2 * i:2 * i + 2] = s[i] + S[i].T @ f[i] + B[i].T @ ell[i + 1]
    for j in range(m):
        H[2 * n + j, 2 * n + j] = RHO
        g[2 * n + j] = spec.slack_weight
    # Rows of (19), linearised at a point p of the plan: h(p) + grad.(sum_j D_j du_j + e) + S
    # + dS >= 0, with D_j = d p / d du_j and e what the free response moves p by.
    rows, lba = [], []
    position = ca.SX.sym('p', 2)
    slot = ca.SX.sym('slot', 4)  # the radius, active, and one centre
    h19 = ocp.obstacle_margin(position, slot, 0)
    margin = ca.Function('margin_19', [position, slot], [h19, ca.jacobian(h19, position)])

    def rows_19(point, sensitivities: dict, free, half: int) -> None:
        for j in range(m):
            centre = obs[2 + 2 * half:4 + 2 * half, j]
            h, grad = margin(point[0:2], ca.vertcat(obs[0:2, j], centre))
            row = ca.SX(1, nz)
            for jj, d in sensitivities.items():
                row[0, 2 * jj:2 * jj + 2] = grad @ d
            row[0, 2 * n + j] = 1.0
            rows.append(row)
            bound = -(h + grad @ free + Sb[j])
            lba.append(ca.if_else(obs[1, j] > 0.5, bound, -ca.inf))

    for k in range(1, n + 1):  # at the nodes: p = x_k
        rows_19(Xb[:, k], {jj: G[k][jj][0:2, :] for jj in range(k)}, f[k][0:2], 2 * k)
    # At the midpoints: p = x_{k+1/2} = F_mid(x_k, u_k), linearised in dx_k and du_k.
    fm = ocp.F_mid(x, u)
    mid = ca.Function('mid', [x, u], [fm, ca.jacobian(fm, x), ca.jacobian(fm, u)])
    for k in range(n):
        pm, am, bm = mid(Xb[:, k], Ub[:, k])
        sensitivities = {jj: am[0:2, :] @ G[k][jj] for jj in range(k)}
        sensitivities[k] = bm[0:2, :]
        rows_19(pm, sensitivities, am[0:2, :] @ f[k], 2 * k + 1)
    lbx = ca.vertcat(ca.vec(ca.vertcat(spec.v_min - Ub[0, :], -spec.w_max - Ub[1, :])), -Sb)
    ubx = ca.vertcat(ca.vec(ca.vertcat(spec.v_max - Ub[0, :], spec.w_max - Ub[1, :])),
                     ca.inf * ca.DM.ones(m))
    expand = ca.vertcat(f[0], *[ca.vertcat(ca.vec(A[k]), ca.vec(B[k]), c[k])
                                for k in range(n)])
    return {'H': H, 'g': g, 'A': ca.vertcat(*rows), 'lba': ca.vertcat(*lba), 'lbx': lbx,
            'ubx': ubx, 'expand': expand}


def _expansion(ocp: TrackingOcp, arg, e, dz):
    """``[X + dX; U + dU; S + dS]`` from the QP step by the forward recursion of dx."""
    n = ocp.spec.horizon_steps
    Xb, Ub, Sb = ocp.split_w(arg[ocp.n_p:])
    dx = e[0:3]
    X = [Xb[:, 0] + dx]
    for k in range(n):
        blk = e[3 + 18 * k:3 + 18 * (k + 1)]
        a = ca.reshape(blk[0:9], 3, 3)
        b = ca.reshape(blk[9:15], 3, 2)
        dx = a @ dx + b @ dz[2 * k:2 * k + 2] + blk[15:18]
        X.append(Xb[:, k + 1] + dx)
    return ca.vertcat(*X, ca.vec(Ub) + dz[:2 * n], Sb + dz[2 * n:])

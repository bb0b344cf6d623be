"""The fused real-time iteration (rti.py): iterated to convergence it is the OCP's solution."""

import numpy as np
from p3at_nmpc.control.converged import ConvergedSolver
from p3at_nmpc.control.ocp import OcpSpec, TrackingOcp
from p3at_nmpc.control.rti import build_rti
import pytest
from support.ocp_cases import iterate_rti, PAPER, scenario


@pytest.mark.parametrize('v_max', [2.0, 0.45])
def test_rti_iterated_to_convergence_equals_ipopt(v_max):
    # The obstacle lies 0.15 m inside the circle, in the way; with v_max = 0.45 < vr the
    # speed bound is active too.
    spec = OcpSpec(**{**PAPER.__dict__, 'v_max': v_max})
    ocp = TrackingOcp(spec)
    p, guess = scenario(spec, -1.85)
    w_rti = iterate_rti(ocp, p, guess)
    w_ipopt, status, _ = ConvergedSolver(ocp, 'ipopt', tol=1e-12).solve(p, guess)
    assert status == 'ok'
    np.testing.assert_allclose(w_rti, w_ipopt, atol=1e-5, rtol=0)
    X = w_rti[:3 * 21].reshape(21, 3)
    U = w_rti[3 * 21:3 * 21 + 40].reshape(20, 2)
    S = w_rti[3 * 21 + 40:]
    F = ocp.F
    gaps = [np.abs(np.asarray(F(X[k], U[k])).ravel() - X[k + 1]).max() for k in range(20)]
    assert max(gaps) < 1e-9
    np.testing.assert_allclose(X[0], p[:3], atol=1e-12)
    assert U[:, 0].min() >= -1e-9 and U[:, 0].max() <= v_max + 1e-9
    assert np.abs(U[:, 1]).max() <= 2.0 + 1e-9
    assert S.min() >= -1e-12 and S.max() < 1e-9  # avoidance is feasible: no slack
    mid = np.array([np.asarray(ocp.F_mid(X[k], U[k])).ravel() for k in range(20)])
    margin = np.hypot(X[1:, 0] + 1.85, X[1:, 1]) - 0.33
    mid_margin = np.hypot(mid[:, 0] + 1.85, mid[:, 1]) - 0.33
    assert min(margin.min(), mid_margin.min()) > -1e-9  # (19) holds at nodes and midpoints
    assert min(margin.min(), mid_margin.min()) < 1e-7  # and is active: the test exercises it
    if v_max < 0.5:
        assert U[:, 0].max() > v_max - 1e-7  # the bound is active


def test_one_step_from_the_solution_stays_there():
    # at a KKT point of the OCP the Gauss-Newton step is zero: the solution is a fixed point
    ocp = TrackingOcp(PAPER)
    p, guess = scenario(PAPER, -1.85)
    solution, status, _ = ConvergedSolver(ocp, 'ipopt', tol=1e-12).solve(p, guess)
    assert status == 'ok'
    rti = build_rti(ocp)
    assert (rti.nnz_in(0), rti.nnz_out(0)) == (ocp.n_p + ocp.n_w, ocp.n_w)
    step = np.asarray(rti(np.concatenate([p, solution]))).ravel() - solution
    assert np.abs(step).max() < 1e-6
    first = np.asarray(rti(np.concatenate([p, guess]))).ravel() - guess
    assert np.abs(first).max() > 1e-2  # from the reference guess it does move

"""The converged solvers (converged.py): ipopt and fatrop on the OCP the RTI iterates."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.converged import ConvergedSolver
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.control.ocp import TrackingOcp
import pytest
from support.ocp_cases import PAPER, scenario

VM = NmpcConfig(codegen=False)


@pytest.mark.parametrize('solver', ['ipopt', 'fatrop'])
def test_converged_solvers_agree_with_the_iterated_rti(solver):
    shared = SharedConfig()
    converged = NmpcController.from_shared(NmpcConfig(solver=solver), shared)
    rti = NmpcController.from_shared(VM, shared)
    x = np.array([2.3, 0.0, 1.77])
    u_c, info = converged.compute(x, 0.0)
    assert info.status == 'ok' and info.iterations > 1
    for _ in range(30):  # the same sample, iterated: the RTI converges to the same solution
        u_r, _ = rti.compute(x, 0.0)
    np.testing.assert_allclose(u_r, u_c, atol=1e-5)


def test_ipopt_and_fatrop_solve_the_same_ocp_to_the_same_point():
    ocp = TrackingOcp(PAPER)
    p, guess = scenario(PAPER, -1.85)
    solutions = {}
    for name in ('ipopt', 'fatrop'):
        solver = ConvergedSolver(ocp, name, tol=1e-10)
        assert solver.name == name
        solutions[name], status, iterations = solver.solve(p, guess)
        assert status == 'ok' and iterations > 1, name
    np.testing.assert_allclose(solutions['fatrop'], solutions['ipopt'], atol=1e-5)
    assert solutions['ipopt'].shape == guess.shape


def test_ipopt_reuses_its_multipliers_until_reset():
    ocp = TrackingOcp(PAPER)
    p, guess = scenario(PAPER, -1.85)
    solver = ConvergedSolver(ocp, 'ipopt')
    solution, _, cold = solver.solve(p, guess)
    _, status, warm = solver.solve(p, solution)  # primal and dual warm start
    assert status == 'ok' and warm < cold
    solver.reset()
    assert solver.solve(p, guess)[2] == cold  # forgotten: the first solve again
    with pytest.raises(KeyError):
        ConvergedSolver(ocp, 'snopt')

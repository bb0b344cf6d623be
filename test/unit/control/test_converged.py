"""The converged solvers (converged.py): ipopt and fatrop on the OCP the RTI iterates."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
import pytest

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

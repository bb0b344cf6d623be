"""The OCP (23) (ocp.py): its slots, stated once for the RTI and the converged solvers."""

import numpy as np
from p3at_nmpc.control.ocp import OcpSpec, TrackingOcp
from p3at_nmpc.control.rti import build_rti
from p3at_nmpc.numerics.fastcall import BufferedFunction
from support.ocp_cases import PAPER, scenario


def test_inactive_obstacle_slots_change_nothing():
    steps = {}
    for slots in (1, 3):
        ocp = TrackingOcp(OcpSpec(**{**PAPER.__dict__, 'max_obstacles': slots}))
        p, w = scenario(ocp.spec, -1.85)
        rti = BufferedFunction(build_rti(ocp))
        rti.args[0][:] = np.concatenate([p, w])
        rti.run()
        steps[slots] = rti.res[0].copy()
    n_xu = 3 * 21 + 40
    np.testing.assert_allclose(steps[1][:n_xu], steps[3][:n_xu], atol=1e-10)
    assert np.all(steps[3][n_xu + 1:] == 0.0)  # the unused slacks stay zero

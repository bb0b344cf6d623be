"""
Known faults of the product, each pinned by a strict expected failure.

A strict ``xfail`` fails the suite as soon as the fault is fixed, so the mark cannot outlive
the fault; docs/reliability.md lists each one under "Open faults".
"""

import numpy as np
from p3at_nmpc.nodes import default_params_file
from p3at_nmpc.sim_command import simulate
import pytest


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason='O5: at 50 Hz the NMPC stalls at the obstacle')
def test_nmpc_passes_the_obstacle_at_50_hz():
    # The NMPC re-plans every 0.02 s on 0.25 s shooting intervals: the robot follows the
    # chords between the nodes, creeps inside the inflated radius r_o (1 + eps) and stops
    # there facing inwards, turning back and forth (seeded: deterministic).
    dt = 0.02
    result = simulate('ekf', 'nmpc', default_params_file(), [f'dt={dt}'], 30.0).run()
    speed = np.hypot(*np.diff(result.x_true[:, :2], axis=0).T) / dt
    assert (speed < 0.05).sum() * dt < 1.0, 'stood still for more than 1 s'

"""
``p3at bench`` control: the paper's real-robot problem, the setups, and their figures.

The set-ups themselves (building the NMPC in six ways) take a quarter of a minute: the
whole quick run is a ``slow`` test; the problem's definition and the figures of one
measured run (with the DFL law, which builds in no time) are checked on every run.
"""

import math
import time

import numpy as np
from p3at_nmpc.benchmarks import control
from p3at_nmpc.benchmarks.control import (PACE, PACED, Paced, paper_problem, PERCEIVED, run,
                                          SETUPS, TRANSIENT)
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.control.nmpc import NmpcConfig
from p3at_nmpc.loop.simulation import Simulation
import pytest


def test_the_problem_is_the_paper_s_real_robot_experiment():
    shared, config = paper_problem()
    # section IV.C: T_H = 5 s of N = 20 intervals, h = 0.25 s, at a control period of 0.25 s
    assert (config.horizon_steps, config.horizon_dt, shared.dt) == (20, 0.25, 0.25)
    assert config.horizon_steps * config.horizon_dt == pytest.approx(5.0)
    assert config.state_weight == (10.0, 10.0, 0.01)
    assert config.control_weight == (10.0, 10.0)
    assert config.slack_weight == 2e5
    assert (shared.v_min, shared.v_max, shared.w_max) == (0.0, 2.0, 2.0)
    assert (shared.obstacles_x, shared.obstacles_y, shared.obstacles_radius) == (
        (-2.0,), (0.0,), (0.3,))  # one obstacle on the 2 m circle
    assert (shared.trajectory_radius, shared.trajectory_speed) == (2.0, 0.5)


def test_every_setup_is_a_valid_nmpc_configuration_beside_the_ipopt_reference():
    _, base = paper_problem()
    assert 'ipopt converged' in SETUPS  # the ratios' reference
    for name, (overrides, options) in SETUPS.items():
        config = NmpcConfig(**{**base.__dict__, **overrides})
        assert config.solver == name.split()[0], name
        assert config.max_obstacles >= 1, name  # the problem has one obstacle
        if config.solver == 'rti':
            assert ('vm' in name) == (not config.codegen), name
            slots = int(name[name.index('(') + 1:].split()[0])
            assert config.max_obstacles == slots, name
        assert options is None or config.solver == 'ipopt', name


def test_a_measured_run_reports_its_timing_tracking_and_failures():
    shared = SharedConfig(dt=0.25)
    steps = 60  # 15 s: past the transient
    figures = control._measure(shared, DflController.from_shared(DflConfig(), shared), steps)
    twin = Simulation(shared, DflController.from_shared(DflConfig(), shared),
                      duration=steps * shared.dt).run()  # the same seed: the same run
    error = twin.tracking_error()[twin.t >= TRANSIENT]
    assert figures['rms_m'] == pytest.approx(math.sqrt(np.mean(error ** 2)), rel=1e-9)
    assert figures['n'] == len(twin.step_time) and figures['collisions'] == twin.collisions
    assert figures['failed_steps'] == sum(s != 'ok' for s in twin.status)
    assert 0.0 < figures['p50_ms'] <= figures['p99_ms'] <= figures['max_ms']


def test_a_paced_controller_computes_once_per_period_and_the_wait_is_not_timed():
    shared = SharedConfig(dt=0.25)
    dfl = DflController.from_shared(DflConfig(), shared)
    paced = Paced(dfl, 0.05)
    assert paced.trajectory is dfl.trajectory  # everything else is the controller's
    start = time.perf_counter()
    infos = [paced.compute(np.array(shared.initial_pose), 0.25 * k)[1] for k in range(6)]
    assert time.perf_counter() - start >= 5 * 0.05 - 1e-3  # five waits for the period
    assert max(info.solve_time for info in infos) < 0.05  # none of them timed
    assert PACED and all(name in SETUPS and 'rti' in name for name in PACED.values())
    assert PACE == 0.1  # the node's control period


@pytest.mark.slow
def test_the_quick_run_measures_every_setup_and_they_track_alike():
    results = run(quick=True)
    assert set(SETUPS) - {'rti codegen (1 slot)', 'rti codegen (4 slots)'} <= set(results)
    assert set(PACED) <= set(results)
    for name, back_to_back in PACED.items():
        assert results[name]['x_back_to_back'] == pytest.approx(
            results[name]['mean_ms'] / results[back_to_back]['mean_ms'])
    ipopt = results['ipopt converged']
    assert ipopt['speedup_vs_ipopt'] == 1.0 and ipopt['rms_vs_ipopt'] == 1.0
    for name, figures in results.items():
        assert figures['collisions'] == 0 and figures['failed_steps'] == 0, name
        assert figures['speedup_vs_ipopt'] == pytest.approx(ipopt['mean_ms'] /
                                                            figures['mean_ms'])
        if 'hybrid' not in name:  # the hybrid tracks by the DFL in free space
            assert abs(figures['rms_vs_ipopt'] - 1.0) < 0.05, name  # one problem, one answer
    rti = [f for name, f in results.items() if name.startswith('rti')]
    assert all(f['speedup_vs_ipopt'] > 3.0 for f in rti)  # the point of the RTI
    perceived = results[PERCEIVED]  # it found the obstacle it was not told of, and passed it
    assert perceived['min_clearance_m'] > 0.0 and perceived['extraction_mean_ms'] > 0.0
    assert perceived['step_with_extraction_mean_ms'] > perceived['mean_ms']
    # The hybrid's row is measured (its mean against the RTI's is the bench's to print: the
    # quick run's 60 steps meet the obstacle at their end, where the hybrid runs the NMPC and
    # pays for engaging it, so no ratio is asserted here).
    hybrid = [f for name, f in results.items() if 'hybrid' in name]
    assert len(hybrid) == 1 and 0.0 < hybrid[0]['mean_ms'] < float('inf')

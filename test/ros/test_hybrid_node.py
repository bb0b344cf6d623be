"""
hybrid_node over real DDS: beside dfl_node and nmpc_node on the same seed, nothing collides.

Three robots (EKF, seed 1; the hybrid, the DFL and the NMPC) run at once, each in its own
namespace with its own plant, every node a process, one recorder, on the paper's scenario and
on a route past two obstacles (:mod:`support.two_obstacles`, given by ``path.file``). From the
bag (the independent reader), over the first ``WINDOW`` seconds of each robot's trajectory
clock (the paper's circle) or the whole route: the hybrid does not collide; it tracks in free
space within ``FREE_SPACE`` of the DFL, passes the obstacles within ``CLEARANCE`` of the NMPC's
least clearance, runs the NMPC on at most ``NMPC_SHARE`` of the time, and on the paper's circle
its mean compute time per step (``solve_time_ms_mean``, over every step) is well below the
NMPC's; its mode, switches and time in each mode are in the diagnostics and in the
bag. ``pytest -s`` prints the figures.
"""

from __future__ import annotations

from p3at_nmpc.evaluation.metrics import compute_metrics
from p3at_nmpc.evaluation.scenarios import flat, SCENARIOS
from p3at_nmpc.report.bag_run import read_run
import pytest
from support import two_obstacles
from support.system import Robot, run_system, truncated

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CONTROLLERS = ('hybrid', 'dfl', 'nmpc')
#: Per world: the window compared [s] after the trajectory clock (None: the whole route), the
#: seconds the system runs once every node reports, the metrics' transient [s].
WORLDS = {'paper': (40.0, 43.0, 10.0),  # the paper's obstacle passed twice
          'route': (None, two_obstacles.DURATION, two_obstacles.TRANSIENT)}
#: As in-process (test/closed_loop/test_hybrid_loop.py): free-space RMS at most 10 % above the
#: DFL's; the least clearance within 2 cm of the NMPC's [m]; the NMPC on at most this share of
#: the time.
FREE_SPACE = 1.10
CLEARANCE = 0.02
NMPC_SHARE = {'paper': 0.3, 'route': 0.45}  # measured over DDS: 0.21, 0.34
#: The mean compute time per step at most this share of the NMPC's (the controllers'
#: solve_time_ms_mean, over every step), where the hybrid saves compute: on the paper's circle
#: (measured over DDS 0.58 and 0.72 in two runs).  On the route, whose two obstacles keep the
#: NMPC on a third of the time, it saves none to speak of (0.73 and 1.02 of the NMPC's): no
#: bound, the figures are printed.
COMPUTE = {'paper': 0.85}


@pytest.mark.timeout(400)
@pytest.mark.parametrize('scenario', ['paper', 'route'])
def test_the_hybrid_over_dds_tracks_like_the_dfl_and_passes_like_the_nmpc(tmp_path, codegen,
                                                                          scenario):
    window, seconds, transient = WORLDS[scenario]
    parameters = (two_obstacles.parameters(tmp_path) if scenario == 'route' else
                  flat(SCENARIOS[scenario]))
    pose = tuple(parameters.get('initial_pose', (2.3, 0.0, 1.7707963267948966)))
    robots = [Robot(c, 'ekf', c, seed=1, initial_pose=pose, parameters=parameters)
              for c in CONTROLLERS]
    system, _ = run_system(tmp_path, robots, seconds)
    metrics, runs, reported = {}, {}, {}
    for robot in robots:
        recorded = read_run(system.bag_dir, robot.namespace)
        run = recorded.run
        if window is not None:
            assert run.t[-1] >= window, (robot.namespace, run.t[-1])
            run = truncated(run, window)
        runs[robot.controller] = run
        metrics[robot.controller] = compute_metrics(run, recorded.world, transient=transient)
        reported[robot.controller] = recorded.reported
    hybrid, dfl, nmpc = (metrics[c] for c in CONTROLLERS)
    status = reported['hybrid']['hybrid_controller']
    mean = {c: float(reported[c][f'{c}_controller']['solve_time_ms_mean']) for c in CONTROLLERS}
    print(f'\n{scenario} over DDS: | controller | path RMS | free-space RMS | min clearance | '
          'compute mean ms (every step) | collisions |')
    for c, m in metrics.items():
        print(f'| {c} | {m.path_rms_m:.4f} | {m.free_space_rms_m:.4f} | '
              f'{m.min_clearance_m:.3f} | {mean[c]:.3f} | {m.collisions} |')
    print(f'hybrid: {status.get("mode_switches")} switches, {status.get("time_dfl_s")} s DFL, '
          f'{status.get("time_nmpc_s")} s NMPC; modes in the bag: '
          f'{sorted(set(runs["hybrid"].mode))}')
    assert all(m.collisions == 0 and m.min_clearance_m > 0.0 for m in metrics.values())
    assert hybrid.free_space_rms_m <= FREE_SPACE * dfl.free_space_rms_m
    assert abs(hybrid.min_clearance_m - nmpc.min_clearance_m) <= CLEARANCE
    if scenario in COMPUTE:
        assert mean['hybrid'] <= COMPUTE[scenario] * mean['nmpc']
    dfl_time, nmpc_time = float(status['time_dfl_s']), float(status['time_nmpc_s'])
    share = nmpc_time / (dfl_time + nmpc_time)
    assert share <= NMPC_SHARE[scenario], share
    assert int(status['mode_switches']) >= 2 and status['mode'] in ('dfl', 'nmpc')
    assert float(status['time_dfl_s']) > float(status['time_nmpc_s']) > 0.0
    assert set(runs['hybrid'].mode) == {'dfl', 'nmpc'}  # the bag places the modes
    assert set(runs['dfl'].mode) == {''}

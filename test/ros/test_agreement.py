"""
The in-process loop and the system over DDS agree; neither controller collides (issue 10).

For each scenario -- the paper's, a figure-eight, and an unseen-like one (a wider circle off
the origin, driven faster, two obstacles of different radii on it, the robot started 0.3 m /
0.2 rad off its reference) -- and each controller, three robots (EKF, seeds 1-3) run at once
over real DDS, each in its own namespace with its own plant (one world each: they do not see
one another), every node a process, one recorder: 10 processes, as many robots as two cores
carry with room to spare (a robot takes about 0.4 of a core; ten robots at once overfilled
the cores, and the bag and the control loops with them, docs/performance.md).  The same
seeds run in-process (``p3at sim``'s system: the same loops and a model of the transport).
Compared, per scenario and controller, over the first ``WINDOW`` seconds after each robot's
trajectory clock:

- the mean path RMS (after the 10 s transient) within ``PATH_TOLERANCE`` (relative, with a
  floor in metres) of each other;
- the mean minimum clearance within ``CLEARANCE_TOLERANCE`` [m];
- either, where the seeds spread more, within ``NOISE`` standard errors of the difference;
- over DDS, no collision in any run.

``pytest -s`` prints the agreement table (docs/performance.md keeps the last one).
"""

from __future__ import annotations

import math

import numpy as np
from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.app.system import node_values, simulation
from p3at_nmpc.evaluation.metrics import compute_metrics, Metrics, World
from p3at_nmpc.evaluation.scenarios import flat, SCENARIOS
from p3at_nmpc.report.bag_run import read_run
import pytest
from support.system import Robot, run_system, truncated
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SEEDS = (1, 2, 3)
CONTROLLERS = ('nmpc', 'dfl')
WINDOW = 20.0  # [s] after the trajectory clock: every obstacle of the scenarios passed
RUN = 23.0  # [s] of the DDS system once every node reports
#: Agreement of the means over the seeds.  Path RMS: 20 % or 1 cm, whichever is larger;
#: minimum clearance: 2 cm (a tenth of the DFL's detour gap, two thirds of the NMPC's
#: back-off on the paper's obstacle).  The DFL's detour is the least predictable part: over
#: DDS its path RMS on the off-origin circle was 0.1965, 0.2229 and 0.2371 m in three runs
#: of one day (31 processes on two cores), in-process 0.2356 m; 15 % failed one of them.
PATH_TOLERANCE = (0.20, 0.01)
CLEARANCE_TOLERANCE = 0.02
#: ... or, where the seeds themselves spread more, within this many standard errors of the
#: difference of the two means (a DFL's detour passes 15-20 cm from an obstacle, seed to seed).
NOISE = 3.0


def _in_process(scenario: str, controller: str, seed: int) -> Metrics:
    overrides = [f'{k}={yaml.safe_dump(v, default_flow_style=True).strip()}'
                 for k, v in flat(SCENARIOS[scenario]).items()] + [f'seed={seed}']
    values = node_values([default_params_file()], 'ekf', controller, overrides)
    sim = simulation('ekf', controller, values, WINDOW + 1.0)
    return compute_metrics(truncated(sim.run(), WINDOW), World.from_config(sim.shared))


def _robots(scenario: str, controller: str) -> list[Robot]:
    parameters = flat(SCENARIOS[scenario])
    pose = tuple(parameters.get('initial_pose', (2.3, 0.0, 1.7707963267948966)))
    return [Robot(f'{controller}{seed}', 'ekf', controller, seed=seed, initial_pose=pose,
                  parameters=parameters)
            for seed in SEEDS]


@pytest.mark.timeout(400)
# One rerun; a second failure fails.
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize('controller', CONTROLLERS)
@pytest.mark.parametrize('scenario', ['paper', 'figure_eight', 'off_origin'])
def test_in_process_and_dds_agree_and_nothing_collides(tmp_path, codegen, scenario, controller):
    robots = _robots(scenario, controller)
    system, up = run_system(tmp_path, robots, RUN)
    dds: list[Metrics] = []
    for robot in robots:
        recorded = read_run(system.bag_dir, robot.namespace)
        run = recorded.run
        assert run.t[-1] >= WINDOW, (robot.namespace, run.t[-1])
        dds.append(compute_metrics(truncated(run, WINDOW), recorded.world))
    sim = [_in_process(scenario, controller, seed) for seed in SEEDS]

    print(f'\n== {scenario}, {controller}: {len(robots)} robots up after {up:.0f} s, '
          f'{WINDOW:g} s compared ==')
    print('| scenario | controller | path RMS m in-process | path RMS m DDS | '
          'min clearance m in-process | min clearance m DDS | collisions DDS |')
    print('|---|---|---|---|---|---|---|')
    print(f'| {scenario} | {controller} | {_pm(sim, "path_rms_m")} | {_pm(dds, "path_rms_m")} | '
          f'{_pm(sim, "min_clearance_m")} | {_pm(dds, "min_clearance_m")} | '
          f'{sum(m.collisions for m in dds)} of {len(dds)} runs |')
    path_sim, path_dds = _mean(sim, 'path_rms_m'), _mean(dds, 'path_rms_m')
    clear_sim, clear_dds = _mean(sim, 'min_clearance_m'), _mean(dds, 'min_clearance_m')
    relative, floor = PATH_TOLERANCE
    seeds = (controller, _each(sim), _each(dds))
    assert abs(path_dds - path_sim) <= max(relative * path_sim, floor,
                                           NOISE * _se(sim, dds, 'path_rms_m')), seeds
    if math.isfinite(clear_sim):
        allowed = max(CLEARANCE_TOLERANCE, NOISE * _se(sim, dds, 'min_clearance_m'))
        assert abs(clear_dds - clear_sim) <= allowed, seeds
    assert all(m.collisions == 0 and m.min_clearance_m > 0.0 for m in dds), (
        controller, [m.min_clearance_m for m in dds])


def _mean(metrics: list[Metrics], name: str) -> float:
    return float(np.mean([getattr(m, name) for m in metrics]))


def _se(a: list[Metrics], b: list[Metrics], name: str) -> float:
    """Return the standard error of the difference of the means of ``name`` over two samples."""
    return float(math.sqrt(sum(np.var([getattr(m, name) for m in x], ddof=1) / len(x)
                               for x in (a, b))))


def _each(metrics: list[Metrics]) -> list[tuple[float, float]]:
    """Return (path RMS, minimum clearance) of every run, for a failure's message."""
    return [(round(m.path_rms_m, 4), round(m.min_clearance_m, 4)) for m in metrics]


def _pm(metrics: list[Metrics], name: str) -> str:
    values = np.array([getattr(m, name) for m in metrics])
    if not np.all(np.isfinite(values)):
        return 'no obstacle'
    return f'{values.mean():.4f} ± {values.std(ddof=1):.4f}'

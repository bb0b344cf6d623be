"""
Obstacles nobody told the controllers about, over real DDS (issue 12).

Every robot is a plant, an EKF and a controller in one process (``--process-per robot``), in
its own namespace and world; one recorder; the bag is read back by the independent reader.
The plants know the obstacles and cast the laser against them; a *perceiving* controller
knows none (its own ``obstacles.*`` empty) and avoids what it finds in ``scan``, a *knowing*
one is the paper's system (its obstacles given, ``obstacles.from_scan: false``). Two runs of
four robots side by side (knowing and perceiving, NMPC and DFL):

- the paper's circle past its obstacle;
- a 10 m route with three obstacles near it.

Asserted: no collision anywhere; a perceiving robot's path RMS within ``RMS_ALLOWANCE`` of
the knowing one's; the perceiving controllers used the scans.  (A disc walking across the
robot's way at 1 m/s is avoided in-process, ``test/closed_loop/test_perceived_obstacles.py``;
over DDS beside 27 processes, timed to meet the robot exactly, the NMPC kept 0.032 m
from it once and touched it once (-0.015 m): see docs/performance.md.)
``pytest -s`` prints the table (docs/performance.md keeps the last one).
"""

from __future__ import annotations

from p3at_nmpc.evaluation.metrics import compute_metrics
from p3at_nmpc.report.bag_run import read_run
import pytest
from support.system import Robot, run_system

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Perceived obstacles cost at most this much path RMS over known ones [m] (in-process the
#: difference is below 2 mm on both scenarios; over DDS the seeds' noise and the load add).
RMS_ALLOWANCE = 0.05
RUN = 32.0  # [s] once every node reports: the circle's obstacle and the routes' ends passed
SCAN_RATE = 10.0  # sensors.scan.rate [Hz]
CIRCLE_POSE = (2.3, 0.0, 1.7707963267948966)
#: The route's legs and three obstacles near it: 0.01-0.03 m outside its spline, inside
#: the NMPC's inflated discs and the DFL's detour circles.
ROUTE = [(0.0, 0.0), (2.5, 0.6), (5.0, -0.6), (7.5, 0.6), (10.0, 0.0)]
ROUTE_OBSTACLES = [(2.5, 0.84, 0.25), (5.0, -0.28, 0.3), (7.5, 0.82, 0.2)]
SPEED = 0.5  # the routes' speed (trajectory.speed) [m/s]


def _obstacles(obstacles) -> dict[str, list[float]]:
    return {'obstacles.x': [o[0] for o in obstacles], 'obstacles.y': [o[1] for o in obstacles],
            'obstacles.radius': [o[2] for o in obstacles]}


NONE = {'obstacles.x': [], 'obstacles.y': [], 'obstacles.radius': []}
KNOWING = {'obstacles.from_scan': False}


def _route_file(tmp_path, name, points):
    path = tmp_path / f'{name}.yaml'
    path.write_text('poses: ' + str([list(p) for p in points]) + '\n')
    return str(path)


def _robots(tmp_path, scenario: str) -> list[Robot]:
    """Return the knowing and the perceiving NMPC and DFL robots of ``scenario``."""
    if scenario == 'circle':
        pose, parameters = CIRCLE_POSE, {}
    else:
        pose = (0.0, 0.0, 0.24)
        parameters = {'trajectory.kind': 'path', 'trajectory.speed': SPEED,
                      'path.file': _route_file(tmp_path, 'route', ROUTE),
                      'initial_estimate': [0.0, 0.0, 0.24], **_obstacles(ROUTE_OBSTACLES)}
    return [Robot(f'{scenario}_{controller}_{kind}', 'ekf', controller, initial_pose=pose,
                  parameters=parameters, controller_parameters=known)
            for controller in ('nmpc', 'dfl')
            for kind, known in (('knows', KNOWING), ('sees', NONE))]


@pytest.mark.timeout(400)
# The two scenarios' eight robots at once failed in CI as 25 processes (the recorder missed
# most messages) and here as nine (the route's knowing NMPC touched its obstacle, -0.015 m, a
# perceiving one tracked 7 cm worse: two cores full); four robots at a time fit.  One rerun;
# a second failure fails.
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize('scenario', ['circle', 'route'])
def test_obstacles_only_the_plants_know_are_avoided_as_when_known(tmp_path, codegen, scenario):
    robots = _robots(tmp_path, scenario)
    system, up = run_system(tmp_path, robots, RUN, process_per='robot')
    rows = {}
    for robot in robots:
        recorded = read_run(system.bag_dir, robot.namespace)
        metrics = compute_metrics(recorded.run, recorded.world)
        values = system.witness.status[robot.node('controller')]
        rows[robot.namespace] = (recorded, metrics, values)
    print(f'\n== perception over DDS: {len(robots)} robots up after {up:.0f} s ==')
    print('| robot | path RMS m | min clearance m | collisions | scans used | tracked at end |')
    print('|---|---|---|---|---|---|')
    for name, (_, m, values) in rows.items():
        print(f'| {name} | {m.path_rms_m:.4f} | {m.min_clearance_m:.4f} | {m.collisions} | '
              f'{values.get("scans_used", "-")} | {values.get("obstacles_tracked", "-")} |')
    for name, (_, m, _) in rows.items():
        assert m.collisions == 0 and m.min_clearance_m > 0.0, (name, m.min_clearance_m)
    for controller in ('nmpc', 'dfl'):
        knows = rows[f'{scenario}_{controller}_knows'][1]
        sees = rows[f'{scenario}_{controller}_sees'][1]
        assert sees.path_rms_m <= knows.path_rms_m + RMS_ALLOWANCE, (
            scenario, controller, knows.path_rms_m, sees.path_rms_m)
        values = rows[f'{scenario}_{controller}_sees'][2]
        assert int(values['scans_used']) >= 0.8 * RUN * SCAN_RATE, values
        assert int(values['obstacles_known']) == 0

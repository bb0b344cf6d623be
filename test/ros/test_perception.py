"""
Obstacles nobody told the controllers about, over real DDS (issue 12).

Every robot is a plant, an EKF and a controller, each a process, in its own namespace and
world; one recorder; the bag is read back by the independent reader.  The plants know the
obstacles and cast the laser against them; a *perceiving* controller knows none (its own
``obstacles.*`` empty) and avoids what it finds in ``scan``, a *knowing* one is the paper's
system (its obstacles given, ``obstacles.from_scan: false``).  Side by side, at once:

- the paper's circle past its obstacle, NMPC and DFL;
- a 10 m route with three obstacles near it, NMPC and DFL;
- a person-sized disc that starts walking across a straight route at 1 m/s once the NMPC
  robot is on its way (set on the plant at runtime, so that it meets the robot whenever the
  nodes came up), which only the scan can show.

Asserted: no collision anywhere; a perceiving robot's path RMS within ``RMS_ALLOWANCE`` of
the knowing one's; the perceiving controllers used the scans; the walker came close.
``pytest -s`` prints the table (docs/performance.md keeps the last one).
"""

from __future__ import annotations

import time

import numpy as np
from p3at_nmpc.app.params import node_specs
from p3at_nmpc.evaluation.metrics import compute_metrics
from p3at_nmpc.report.bag_run import read_run
import pytest
from support.system import check_ran_and_stopped, Robot, System, warm_codegen_cache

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
#: The walker: a 0.25 m disc crossing x = 4 at 1 m/s, started when the robot has this much
#: of its 10 m straight route left, so that both reach the route's crossing point together.
WALKER_X, WALKER_RADIUS, WALKER_SPEED, WALK_FROM = 4.0, 0.25, 1.0, 9.4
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


def _robots(tmp_path) -> list[Robot]:
    route = {'trajectory.kind': 'path', 'trajectory.speed': SPEED,
             'path.file': _route_file(tmp_path, 'route', ROUTE),
             'initial_estimate': [0.0, 0.0, 0.24], **_obstacles(ROUTE_OBSTACLES)}
    straight = {'trajectory.kind': 'path', 'trajectory.speed': SPEED, **NONE,
                'path.file': _route_file(tmp_path, 'straight', [(0.0, 0.0), (5.0, 0.0),
                                                                (10.0, 0.0)]),
                'initial_estimate': [0.0, 0.0, 0.0]}
    robots = []
    for controller in ('nmpc', 'dfl'):
        for kind, known in (('knows', KNOWING), ('sees', NONE)):
            robots.append(Robot(f'circle_{controller}_{kind}', 'ekf', controller,
                                initial_pose=CIRCLE_POSE, controller_parameters=known))
            robots.append(Robot(f'route_{controller}_{kind}', 'ekf', controller,
                                initial_pose=(0.0, 0.0, 0.24), parameters=route,
                                controller_parameters=known))
    robots.append(Robot('walker_nmpc', 'ekf', 'nmpc', initial_pose=(0.0, 0.0, 0.0),
                        parameters=straight))
    return robots


@pytest.fixture(scope='module')
def codegen():
    warm_codegen_cache({})


def _start_walker(system: System, robot: Robot, timeout: float = 60.0) -> float:
    """Set the walker on the robot's plant once it has WALK_FROM metres to go; return the left."""
    controller = robot.node('controller')
    deadline = time.monotonic() + timeout
    while True:
        left = float(system.witness.status.get(controller, {}).get('distance_to_goal_m', 'nan'))
        if left <= WALK_FROM:
            break
        assert time.monotonic() < deadline, f'{controller} did not start its route'
        time.sleep(0.05)
    # The robot reaches x = WALKER_X after (left - (10 - WALKER_X)) / SPEED seconds.
    arrival = (left - (10.0 - WALKER_X)) / SPEED
    walker = {'obstacles.x': [WALKER_X], 'obstacles.y': [WALKER_SPEED * arrival],
              'obstacles.radius': [WALKER_RADIUS], 'obstacles.velocity.x': [0.0],
              'obstacles.velocity.y': [-WALKER_SPEED]}
    assert set(walker) <= set(node_specs('p3at_plant'))
    result = system.witness.set_parameters_atomically(robot.node('plant'), walker)
    assert result.successful, result.reason
    return left


@pytest.mark.timeout(400)
# Nine robots, 28 processes on two cores: in the fresh-clone verification one plant of 28 did
# not stop within 13 s of SIGINT (killed; the run itself passed), the failure the ten-robot
# agreement test reruns for. One rerun; a second failure fails.
@pytest.mark.flaky(reruns=1)
def test_obstacles_only_the_plants_know_are_avoided_as_when_known(tmp_path, codegen):
    robots = _robots(tmp_path)
    system = System(tmp_path, robots, 0.1)
    try:
        up = system.wait_until_up()
        left = _start_walker(system, robots[-1])
        system.run(RUN)
        codes = system.stop()
    finally:
        system.close()
    check_ran_and_stopped(system, codes)
    rows = {}
    for robot in robots:
        recorded = read_run(system.bag_dir, robot.namespace)
        metrics = compute_metrics(recorded.run, recorded.world)
        values = system.witness.status[robot.node('controller')]
        rows[robot.namespace] = (recorded, metrics, values)
    print(f'\n== perception over DDS: {len(robots)} robots up after {up:.0f} s; the walker set '
          f'with {left:.2f} m to go ==')
    print('| robot | path RMS m | min clearance m | collisions | scans used | tracked at end |')
    print('|---|---|---|---|---|---|')
    for name, (_, m, values) in rows.items():
        print(f'| {name} | {m.path_rms_m:.4f} | {m.min_clearance_m:.4f} | {m.collisions} | '
              f'{values.get("scans_used", "-")} | {values.get("obstacles_tracked", "-")} |')
    for name, (_, m, _) in rows.items():
        assert m.collisions == 0 and m.min_clearance_m > 0.0, (name, m.min_clearance_m)
    for scenario in ('circle', 'route'):
        for controller in ('nmpc', 'dfl'):
            knows = rows[f'{scenario}_{controller}_knows'][1]
            sees = rows[f'{scenario}_{controller}_sees'][1]
            assert sees.path_rms_m <= knows.path_rms_m + RMS_ALLOWANCE, (
                scenario, controller, knows.path_rms_m, sees.path_rms_m)
            values = rows[f'{scenario}_{controller}_sees'][2]
            assert int(values['scans_used']) >= 0.8 * RUN * SCAN_RATE, values
            assert int(values['obstacles_known']) == 0
    recorded, _, values = rows['walker_nmpc']
    assert any(o.moving for o in recorded.world.obstacles)  # the walker, from the markers
    gap = _closest_approach(recorded)
    assert gap < 0.6, gap  # it came within 0.6 m of the robot's surface: a real encounter
    assert values['status'] == 'goal_reached', values


def _closest_approach(recorded) -> float:
    """Return the least distance between the robot's centre and the walker's surface [m]."""
    run, world = recorded.run, recorded.world
    walker = [o for o in world.obstacles if o.moving]
    since = run.start + run.t - world.at
    gaps = [np.hypot(run.x_true[:, 0] - (o.x + o.vx * since),
                     run.x_true[:, 1] - (o.y + o.vy * since)) - o.radius for o in walker]
    return float(np.min(gaps))

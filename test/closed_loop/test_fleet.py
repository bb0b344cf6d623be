"""
Robots in one world, in-process (``p3at sim --fleet``): they avoid one another (issue 13).

The shipped fleets -- three robots whose circles cross nearly at once, a head-on pair on one
line -- and a crossing at equal speed (two robots reaching the same point at the same time),
with NMPC and DFL controllers: no robot-robot collision, no obstacle collision, and every
robot covers at least ``COVERED`` of its reference's distance (none stalls the other).  The
same encounters with the controllers blind to their peers (``world.peers`` empty on the
controllers, the plants still sharing the world) collide: the avoidance, not the scenario,
keeps them apart.  ``test/ros/test_fleet.py`` runs the shipped fleets over DDS.
"""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np
from p3at_nmpc.app.fleet_file import FleetRobot, read_fleet_file
from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.app.system import fleet_simulation
from p3at_nmpc.report.fleet import distance_covered
import pytest
from support.paths import ROOT

pytestmark = pytest.mark.slow

#: The least share of its reference's distance every robot covers (the issue's 70 %).
COVERED = 0.7
#: Two robots touch when their centres come closer than this: twice robot_radius [m].
TOUCH = 0.8

CROSSING = (  # robot1 east along y = 0, robot2 north along x = 0: both at the origin at 6 s
    FleetRobot('robot1', 'ekf', 'nmpc', (
        'seed=1', 'obstacles.x=[]', 'obstacles.y=[]', 'obstacles.radius=[]',
        'trajectory.kind=waypoints', 'trajectory.closed=false',
        'trajectory.waypoints.x=[-3.0, 0.0, 3.0]', 'trajectory.waypoints.y=[0.0, 0.0, 0.0]',
        'initial_pose=[-3.0, 0.0, 0.0]', 'initial_estimate=[-3.0, 0.0, 0.0]')),
    FleetRobot('robot2', 'ekf', 'nmpc', (
        'seed=2', 'obstacles.x=[]', 'obstacles.y=[]', 'obstacles.radius=[]',
        'trajectory.kind=waypoints', 'trajectory.closed=false',
        'trajectory.waypoints.x=[0.0, 0.0, 0.0]', 'trajectory.waypoints.y=[-3.0, 0.0, 3.0]',
        'initial_pose=[0.0, -3.0, 1.5707963267948966]',
        'initial_estimate=[0.0, -3.0, 1.5707963267948966]')),
)


def _shipped(name: str, controllers: tuple[str, ...] | None = None) -> tuple[FleetRobot, ...]:
    robots = read_fleet_file(Path(ROOT, 'config', f'fleet_{name}.yaml'), 'ekf', 'nmpc')
    if controllers is None:
        return robots
    return tuple(FleetRobot(r.namespace, r.estimator, c, r.overrides)
                 for r, c in zip(robots, controllers))


def _blind(robots: tuple[FleetRobot, ...]) -> tuple[FleetRobot, ...]:
    """Return the same robots with controllers blind to their peers (the plants share a world)."""
    names = [r.namespace for r in robots]
    return tuple(FleetRobot(r.namespace, r.estimator, r.controller, r.overrides + (
        'world.peers=[]', f'p3at_plant:world.peers={[n for n in names if n != r.namespace]}'))
        for r in robots)


def _run(robots: tuple[FleetRobot, ...], duration: float):
    fleet = fleet_simulation(robots, [default_params_file()], [], duration)
    results = fleet.run()
    least = {}
    for a, b in combinations(results, 2):
        n = min(len(results[a].t), len(results[b].t))
        gap = results[a].x_true[:n, :2] - results[b].x_true[:n, :2]
        least[a, b] = float(np.min(np.hypot(gap[:, 0], gap[:, 1])))
    return fleet, results, least


@pytest.mark.parametrize('robots, duration', [
    (_shipped('circles'), 30.0),
    (_shipped('head_on'), 24.0),
    (_shipped('head_on', ('nmpc', 'dfl')), 24.0),
    (_shipped('head_on', ('dfl', 'nmpc')), 24.0),
    (CROSSING, 16.0),
], ids=['three-circles', 'head-on', 'head-on-nmpc-dfl', 'head-on-dfl-nmpc', 'crossing'])
def test_robots_in_one_world_avoid_one_another(robots, duration):
    fleet, results, least = _run(robots, duration)
    report = {ns: (round(distance_covered(r), 3), r.collisions,
                   fleet.robots[ns].plant.peers.values()['robot_collisions'])
              for ns, r in results.items()}
    assert all(d > TOUCH for d in least.values()), (least, report)
    for ns, result in results.items():
        plant = fleet.robots[ns].plant
        assert plant.peers.collisions == 0 and result.collisions == 0, report
        assert plant.peers.values()['peers_seen'] == len(robots) - 1, report
        assert distance_covered(result) >= COVERED, report
        assert np.isfinite(result.x_true).all()


@pytest.mark.parametrize('robots, duration', [
    (_shipped('circles'), 30.0), (_shipped('head_on'), 16.0), (CROSSING, 16.0),
], ids=['three-circles', 'head-on', 'crossing'])
def test_blind_to_their_peers_they_collide(robots, duration):
    fleet, results, least = _run(_blind(robots), duration)
    assert min(least.values()) < TOUCH, least
    assert sum(sim.plant.peers.collisions for sim in fleet.robots.values()) >= 2

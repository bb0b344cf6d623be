"""
Two robots in one world over DDS (issue 13, part 1): each plant sees the other.

``robot1`` and ``robot2`` list each other in ``world.peers``: each plant reads the other's
``ground_truth/odom``, casts its laser at it and counts their contacts.  Two blind DFL robots
(no obstacle known, none perceived) drive a line head-on: they must meet, and both plants
must say so (``robot_collisions``, ``min_robot_distance_m``); a third, alone in its world on
the same line, must see nothing of them.  Avoiding one another is the controllers' part
(the rest of issue 13).
"""

from __future__ import annotations

import pytest
from support.system import check_ran_and_stopped, Robot, System

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN = 20.0  # [s]: they meet after about 8 s
#: Controllers blind to each other: no perception, no peers (the plants still share a world).
BLIND = {'obstacles.from_scan': False, 'world.peers': []}
NONE = {'obstacles.x': [], 'obstacles.y': [], 'obstacles.radius': []}
RADIUS = 0.4  # robot_radius's default [m]


def _robot(tmp_path, name, start, goal, heading, peers):
    route = tmp_path / f'{name}.yaml'
    route.write_text(f'poses: [{list(start)}, {list(goal)}]\n')
    parameters = {'trajectory.kind': 'path', 'path.file': str(route), 'world.peers': peers,
                  'initial_estimate': [*start, heading], **NONE}
    return Robot(name, 'ekf', 'dfl', initial_pose=(*start, heading), parameters=parameters,
                 controller_parameters=BLIND)


def test_two_robots_in_one_world_meet_and_both_plants_count_it(tmp_path):
    robots = [_robot(tmp_path, 'robot1', (0.0, 0.0), (8.0, 0.0), 0.0, ['robot2']),
              _robot(tmp_path, 'robot2', (8.0, 0.0), (0.0, 0.0), 3.141592653589793,
                     ['robot1']),
              _robot(tmp_path, 'alone', (0.0, 0.0), (8.0, 0.0), 0.0, [])]
    system = System(tmp_path, robots, 0.1)
    try:
        system.wait_until_up()
        system.run(RUN)
        values = {r.namespace: dict(system.witness.status[r.node('plant')]) for r in robots}
        codes = system.stop()
    finally:
        system.close()
    check_ran_and_stopped(system, codes)
    print({name: {k: v.get(k) for k in ('robot_collisions', 'min_robot_distance_m', 'x')}
           for name, v in values.items()})
    for name in ('robot1', 'robot2'):
        assert int(values[name]['robot_collisions']) >= 1, values[name]
        assert float(values[name]['min_robot_distance_m']) < 2 * RADIUS, values[name]
        assert int(values[name]['peers_seen']) == 1
    gap = abs(float(values['robot1']['min_robot_distance_m'])
              - float(values['robot2']['min_robot_distance_m']))
    assert gap < 0.1, values  # one meeting, seen from both sides
    assert 'robot_collisions' not in values['alone']  # a world of its own
    assert int(values['alone']['collisions']) == 0

"""
Robots that avoid one another over real DDS (issue 13): ``p3at launch --fleet``, one world.

Two launches, each a process per robot as a fleet is launched, one recorder, EKF: the
shipped three whose circles cross nearly at once (``config/fleet_circles.yaml``, NMPC, the
paper's obstacle by robot3's circle), and the shipped head-on pair
(``config/fleet_head_on.yaml``, an NMPC ranked before a DFL).  Read back from the bag by the
fleet report: no robot-robot collision (their plants count none, and no pair's centres came
within two footprints), no obstacle collision, every robot covered at least 70 % of its
reference's distance, and the encounter happened (the pair within 2 m).  The five robots once
ran in one launch, the pair 6 m down: five robots fill two cores, and a starved loop, not the
rule, decided the result (docs/performance.md).  ``test/closed_loop/test_fleet.py`` has the
same encounters in-process, and shows that robots blind to their peers collide in them.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

import pytest
from support.paths import ROOT
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

COVERED = 0.7  # the least share of its reference's distance every robot covers
TOUCH = 0.8  # two footprints (robot_radius 0.4): centres closer than this touch [m]


def _fleet(name: str) -> dict:
    fleet = yaml.safe_load((ROOT / 'config' / f'fleet_{name}.yaml').read_text())
    if name == 'head_on':  # the NMPC gives way to no one; the DFL yields by its detour
        for robot, controller in zip(fleet['robots'], ('nmpc', 'dfl')):
            robot['controller'] = controller
    return fleet


@pytest.mark.timeout(600)
# One rerun, a second failure fails.
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize('name, robots', [('circles', 3), ('head_on', 2)])
def test_robots_avoid_one_another_over_dds(tmp_path, name, robots):
    fleet = tmp_path / 'fleet.yaml'
    fleet.write_text(yaml.safe_dump(_fleet(name)))
    out = tmp_path / 'run'
    result = subprocess.run(
        [sys.executable, '-m', 'p3at_nmpc.app.cli', 'launch', '--fleet', str(fleet),
         '--estimator', 'ekf', '--controller', 'nmpc', '--duration', '30',
         '--process-per', 'robot', '--out', str(out)],
        capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    summary = json.loads((out / 'fleet.json').read_text())
    print('\n' + (out / 'fleet.md').read_text())
    rows = summary['robots']
    assert sorted(rows) == [f'robot{k}' for k in range(1, robots + 1)]
    assert summary['robot_collisions'] == 0, summary
    for ns, row in rows.items():
        assert row['robot_collisions'] == 0 and row['collisions'] == 0, (ns, row)
        assert row['distance_covered'] >= COVERED, (ns, row)
    least = {tuple(p['pair']): p['min_distance_m'] for p in summary['pairs']}
    assert all(d > TOUCH for d in least.values()), least
    assert least['robot1', 'robot2'] < 2.0, least  # the encounter happened
    assert Path(out, 'fleet.png').stat().st_size > 10_000

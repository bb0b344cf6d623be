"""
``p3at launch --fleet FILE`` over real DDS: several robots in one world, one bag, the reports.

Two robots, each in its namespace with its own estimator and controller, each robot's nodes
in one process (``--process-per robot``): one on the paper's circle, one on a circle of its
own 6 m away (they should never meet).  The plants list each other (``world.peers``, set by
the launch); one recorder at the root; a report per robot and the fleet's (pairs, robot
collisions, one figure).  And one robot in two launches of
``--only`` (the plant, the rest), as on the robot's computer and a base station.
"""

from __future__ import annotations

import json
from pathlib import Path
import signal
import subprocess
import sys

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FLEET = """
robots:
  - {namespace: robot1, estimator: ekf, controller: nmpc, set: {seed: 1}}
  - namespace: robot2
    controller: dfl
    set:
      trajectory.center: [6.5, 0.0]
      initial_pose: [8.8, 0.0, 1.7707963267948966]
      initial_estimate: [8.5, 0.0, 1.5707963267948966]
      obstacles.x: []
      obstacles.y: []
      obstacles.radius: []
      seed: 2
"""


def _launch(out: Path, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'p3at_nmpc.app.cli', 'launch', '--out', str(out),
                           *options], capture_output=True, text=True, timeout=400)


def test_a_fleet_runs_in_one_world_with_one_bag_and_every_report(tmp_path):
    fleet = tmp_path / 'fleet.yaml'
    fleet.write_text(FLEET)
    out = tmp_path / 'run'
    result = _launch(out, '--fleet', str(fleet), '--estimator', 'mhe', '--duration', '15',
                     '--process-per', 'robot')
    assert result.returncode == 0, result.stdout + result.stderr
    launched = yaml.safe_load((out / 'launch.yaml').read_text())
    robots = {r['namespace']: r for r in launched['robots']}
    assert (robots['robot1']['estimator'], robots['robot2']['estimator']) == ('ekf', 'mhe')
    assert robots['robot1']['overrides']['p3at_plant']['world.peers'] == ['robot2']
    assert robots['robot2']['overrides']['p3at_plant']['world.peers'] == ['robot1']
    assert robots['robot1']['overrides']['nmpc_controller']['world.peers'] == ['robot2']
    assert robots['robot2']['overrides']['dfl_controller']['world.peers'] == ['robot1']
    assert robots['robot2']['overrides']['dfl_controller']['trajectory.center'] == [6.5, 0.0]
    assert launched['process_per'] == 'robot' and sorted(
        p.name for p in (out / 'logs').glob('*.log')) == [
        '00_recorder_node.log', '01_node_host.log', '02_node_host.log']
    metadata = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())
    topics = {t['topic_metadata']['name']: t['message_count']
              for t in metadata['rosbag2_bagfile_information']['topics_with_message_count']}
    for ns in robots:
        assert topics.get(f'/{ns}/ground_truth/odom', 0) > 100, topics
        assert topics.get(f'/{ns}/scan', 0) > 100, topics
        metrics = json.loads((out / ns / 'metrics.json').read_text())
        assert metrics['collisions'] == 0 and metrics['path_rms_m'] < 0.3, (ns, metrics)
        assert (out / ns / 'trajectory.png').stat().st_size > 10_000
    summary = json.loads((out / 'fleet.json').read_text())
    (pair,) = summary['pairs']
    assert pair['pair'] == ['robot1', 'robot2'] and 1.5 < pair['min_distance_m'] < 9.0, pair
    assert summary['robot_collisions'] == 0
    assert all(r['robot_collisions'] == 0 for r in summary['robots'].values())
    assert (out / 'fleet.png').stat().st_size > 10_000 and 'robot1 - robot2' in (
        out / 'fleet.md').read_text()
    assert 'a fleet of 2 robots' in result.stdout and 'robot1 - robot2: least distance' in \
        result.stdout


def test_a_bad_fleet_file_is_refused_before_anything_starts(tmp_path):
    fleet = tmp_path / 'fleet.yaml'
    fleet.write_text('robots: [{namespace: r1}, {namespace: r1}]\n')
    result = _launch(tmp_path / 'run', '--fleet', str(fleet))
    assert result.returncode == 2 and "['r1'] are given more than once" in result.stderr
    result = _launch(tmp_path / 'run2', '--fleet', str(fleet), '--namespace', 'x')
    assert result.returncode == 2 and 'exclude each other' in result.stderr


def test_one_robot_started_in_two_parts_as_on_two_hosts(tmp_path):
    # The robot's computer runs the plant; the base station the rest, and records.
    robot = subprocess.Popen([sys.executable, '-m', 'p3at_nmpc.app.cli', 'launch', '--only',
                              'plant', '--duration', '120', '--out', str(tmp_path / 'robot')],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        base = _launch(tmp_path / 'base', '--only', 'estimator,controller,recorder',
                       '--estimator', 'ekf', '--duration', '15')
    finally:
        robot.send_signal(signal.SIGINT)
        output, _ = robot.communicate(timeout=60)
    assert base.returncode == 0, base.stdout + base.stderr
    metrics = json.loads((tmp_path / 'base' / 'metrics.json').read_text())
    assert metrics['collisions'] == 0 and metrics['tracking_rms_m'] < 0.5, metrics
    assert robot.returncode == 130, output  # stopped by SIGINT, as the module says
    assert not (tmp_path / 'robot' / 'bag').exists() and 'every node is up' in output
    assert sorted(p.name for p in (tmp_path / 'robot' / 'logs').glob('*.log')) == [
        '00_plant_node.log']

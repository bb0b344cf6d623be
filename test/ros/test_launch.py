"""``p3at launch`` end to end over real DDS: four processes, a bag, a report, nothing left."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys

from p3at_nmpc.bag.reader import read_bag
from p3at_nmpc.report.bag_run import read_run
from p3at_nmpc.report.figures import compute_time_figure
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Half a control period [ns]: a step's compute time and reference arrive within it.
HALF_STEP = 50_000_000


def _our_node_processes() -> list[int]:
    """Return the pids of p3at nodes started from this test process's DDS domain."""
    mine = f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}'.encode()
    pids = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes()
            environ = (entry / 'environ').read_bytes()
        except OSError:
            continue
        if b'p3at_nmpc.ros.' in cmdline and mine in environ.split(b'\0'):
            pids.append(int(entry.name))
    return pids


def _launch(out: Path, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'p3at_nmpc.app.cli', 'launch', '--out', str(out),
                           *options], capture_output=True, text=True, timeout=400)


# Bounds on the distance to the nominal path after the 10 s transient, which includes the
# pass round the obstacle (measured: 0.14 m for MHE-NMPC, 0.16 m for EKF-DFL over 25 s), and
# in free space, more than 1 m from the obstacle (measured: 0.028 m and 0.025 m).  The hybrid
# passes the obstacle as the NMPC does and tracks in free space as the DFL does.
@pytest.mark.parametrize('estimator, controller, path_bound, free_bound', [
    ('mhe', 'nmpc', 0.25, 0.06),
    ('ekf', 'dfl', 0.30, 0.10),
    ('ekf', 'hybrid', 0.25, 0.06),
])
def test_launch_records_reports_and_leaves_nothing_behind(tmp_path, estimator, controller,
                                                          path_bound, free_bound):
    out = tmp_path / 'run'
    result = _launch(out, '--estimator', estimator, '--controller', controller,
                     '--duration', '25')
    assert result.returncode == 0, result.stdout + result.stderr
    metadata = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())
    info = metadata['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    for topic in ('/cmd_vel', '/ground_truth/odom', '/odometry/filtered', '/sensors/heading',
                  '/sensors/landmarks', '/reference/current', '/diagnostics'):
        assert topics.get(topic, 0) > 50, (topic, topics)
    for figure in ('trajectory.png', 'controls.png', 'localisation.png', 'compute_time.png'):
        assert (out / figure).stat().st_size > 1000, figure
    metrics = json.loads((out / 'metrics.json').read_text())
    # every control step's compute time is in the bag (one per reference/current, both sent
    # at every step the controller computed, the last step's acknowledged before the
    # controller goes), counted from the first step the recorder heard on both topics (it
    # subscribes them one after the other as it discovers them), and the report's Fig. 7
    # counts them all
    steps = topics['/controller/compute_time']
    assert steps > 200, topics
    times = read_bag(out / 'bag', ['/controller/compute_time', '/reference/current'])
    both = max(times[topic][0][0] for topic in times) - HALF_STEP
    heard = {topic: sum(1 for t, _ in messages if t >= both)
             for topic, messages in times.items()}
    assert heard['/controller/compute_time'] == heard['/reference/current'], heard
    assert metrics['compute_samples'] == steps
    lines = compute_time_figure(read_run(out / 'bag').run).axes[0].get_lines()
    assert f'controller ({steps} of {steps} steps)' in [line.get_label() for line in lines]
    assert metrics['collisions'] == 0
    assert metrics['path_rms_m'] < path_bound, metrics
    assert metrics['free_space_rms_m'] < free_bound, metrics
    assert not metrics['stalled']
    assert metrics['localisation_position_mm'] < 20.0, metrics
    assert not _our_node_processes(), 'node processes outlived p3at launch'
    assert 'bag:' in result.stdout and 'tracking_rms_m' in result.stdout


def test_launch_under_a_namespace(tmp_path):
    out = tmp_path / 'ns'
    result = _launch(out, '--namespace', 'robot7', '--duration', '5', '--no-report')
    assert result.returncode == 0, result.stdout + result.stderr
    metadata = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())
    names = {t['topic_metadata']['name']
             for t in metadata['rosbag2_bagfile_information']['topics_with_message_count']}
    assert {'/robot7/cmd_vel', '/robot7/ground_truth/odom', '/robot7/odometry/filtered'} <= names
    assert '/cmd_vel' not in names
    assert not _our_node_processes()


def test_launch_refuses_a_bad_override_before_starting(tmp_path):
    result = _launch(tmp_path / 'bad', '--set', 'horizon_stepz=3')
    assert result.returncode == 2
    assert "'horizon_stepz'" in result.stderr
    assert not (tmp_path / 'bad').exists()


def test_launch_path_sets_the_kind_everywhere_and_the_file_in_the_controller(tmp_path):
    from p3at_nmpc.ros import launch
    route = tmp_path / 'route.csv'
    route.write_text('0,0\n1,0\n1,1\n')
    parser = argparse.ArgumentParser()
    launch.add_arguments(parser)
    args = parser.parse_args(['--controller', 'dfl', '--path', str(route),
                              '--out', str(tmp_path / 'run')])
    _, out, _, routed = launch._prepare(args)  # what starts nothing: the checks, launch.yaml
    overrides = {'p3at_recorder': routed['p3at_recorder'],
                 **{n: routed['', n] for n in ('p3at_plant', 'mhe_estimator', 'dfl_controller')}}
    assert overrides['dfl_controller']['path.file'] == str(route)
    assert {n: o['trajectory.kind'] for n, o in overrides.items()} == dict.fromkeys(
        ['p3at_recorder', 'p3at_plant', 'mhe_estimator', 'dfl_controller'], 'path')
    assert sum('path.file' in o for o in overrides.values()) == 1
    recorded = yaml.safe_load((out / 'launch.yaml').read_text())['robots'][0]['overrides']
    assert recorded['dfl_controller']['path.file'] == str(route)


def test_launch_refuses_a_bad_path_file_before_starting(tmp_path):
    result = _launch(tmp_path / 'bad', '--path', str(tmp_path / 'missing.yaml'))
    assert result.returncode == 2 and result.stdout == ''
    assert result.stderr == f'error: cannot read path file {tmp_path / "missing.yaml"}: No such ' \
                            'file or directory\n'
    assert not (tmp_path / 'bad').exists()

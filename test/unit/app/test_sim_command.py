"""``p3at sim``: the system in-process from the same YAML, its report, and its refusals."""

import argparse
import json
from pathlib import Path

import numpy as np
from p3at_nmpc.app import sim_command
from p3at_nmpc.report.figures import FIGURES
import pytest


def _parse(argv):
    parser = argparse.ArgumentParser()
    sim_command.add_arguments(parser)
    return parser.parse_args(argv)


def test_options_and_their_defaults():
    args = _parse([])
    assert (args.estimator, args.controller, args.params, args.overrides) == (
        'mhe', 'nmpc', None, [])
    assert (args.seed, args.duration, args.out, args.path) == (
        None, 60.0, Path('out/sim'), None)
    args = _parse(['--estimator', 'ekf', '--controller', 'dfl', '--set', 'a=1', '--set',
                   'b=2', '--seed', '4'])
    assert (args.estimator, args.controller, args.overrides, args.seed) == (
        'ekf', 'dfl', ['a=1', 'b=2'], 4)


def test_a_run_writes_its_report_and_prints_its_metrics(tmp_path, capsys):
    out = tmp_path / 'sim'
    args = _parse(['--estimator', 'ekf', '--controller', 'dfl', '--duration', '3',
                   '--seed', '4', '--out', str(out), '--set', 'trajectory.speed=0.3'])
    assert sim_command.run(args) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0] == f'p3at sim: EKF-DFL (in-process), 3 s, figures and metrics in {out}'
    metrics = json.loads((out / 'metrics.json').read_text())
    assert [line.split()[0] for line in printed[1:]] == list(metrics)
    assert 25 <= metrics['samples'] <= 31  # 3 s at dt = 0.1 s, from the first reference
    assert all((out / name).is_file() for name in FIGURES)
    assert (out / 'metrics.md').read_text().startswith('# EKF-DFL (in-process)')


def test_a_bad_value_is_one_error_line_and_status_2(tmp_path, capsys):
    for argv, words in ((['--seed', '-1'], "'seed' = -1"),  # the seed is checked as --set is
                        (['--set', 'no_such=1'], "no launched node has a parameter 'no_such'"),
                        (['--set', 'dt=0'], "'dt' = 0")):
        args = _parse(argv + ['--estimator', 'ekf', '--controller', 'dfl', '--out',
                              str(tmp_path / 'never')])
        assert sim_command.run(args) == 2, argv
        captured = capsys.readouterr()
        assert captured.out == '' and captured.err.count('\n') == 1
        assert captured.err.startswith('error: ') and words in captured.err, captured.err
    assert not (tmp_path / 'never').exists()


def _s_route(path):
    """Write an S-shaped route of 5.9 m (a lane change of 2 m) from the origin, heading +x."""
    x = np.linspace(0.0, 5.5, 23)
    y = 1.0 - np.cos(np.pi * x / 5.5)
    path.write_text('x, y\n' + ''.join(f'{a:.4f}, {b:.4f}\n' for a, b in zip(x, y)))
    return path


_AT_THE_ROUTE = ['--set', 'initial_pose=[0, 0, 0]', '--set', 'initial_estimate=[0, 0, 0]',
                 '--set', 'obstacles.x=[]', '--set', 'obstacles.y=[]',
                 '--set', 'obstacles.radius=[]']


@pytest.mark.parametrize('controller', ['dfl', 'nmpc'])
def test_a_path_file_is_followed_to_its_end(tmp_path, capsys, controller):
    route = _s_route(tmp_path / 'route.csv')
    out = tmp_path / 'sim'
    args = _parse(['--estimator', 'ekf', '--controller', controller, '--duration', '20',
                   '--path', str(route), '--out', str(out), *_AT_THE_ROUTE])
    assert args.path == route
    assert sim_command.run(args) == 0
    printed = dict(line.split() for line in capsys.readouterr().out.splitlines()[1:])
    assert printed['collisions'] == '0' and printed['stalled'] == 'no'
    metrics = json.loads((out / 'metrics.json').read_text())
    # The route (5.9 m at 0.5 m/s, slower in its turns) ends well before the 20 s: the
    # controller stops at the goal; the circle of config/p3at.yaml would run all 20 s.
    assert 11.0 < metrics['duration_s'] < 17.0, metrics
    assert metrics['path_rms_m'] < 0.05 and metrics['tracking_max_m'] < 0.1, metrics


def test_a_bad_path_file_is_one_error_line_and_status_2(tmp_path, capsys):
    (tmp_path / 'words.yaml').write_text('- [0, zero]\n- [1, 1]\n')
    (tmp_path / 'none.csv').write_text('x,y\n')
    for name, words in (('missing.yaml', 'cannot read path file'),
                        ('words.yaml', 'not a number'), ('none.csv', 'holds no poses')):
        args = _parse(['--path', str(tmp_path / name), '--out', str(tmp_path / 'never')])
        assert sim_command.run(args) == 2, name
        captured = capsys.readouterr()
        assert captured.out == '' and captured.err.count('\n') == 1
        assert captured.err.startswith('error: ') and words in captured.err, captured.err
    assert not (tmp_path / 'never').exists()


def test_a_fleet_runs_in_one_world_and_writes_every_report(tmp_path, capsys):
    out = tmp_path / 'fleet'
    fleet = Path(__file__).resolve().parents[3] / 'config' / 'fleet_head_on.yaml'
    args = _parse(['--fleet', str(fleet), '--estimator', 'ekf', '--controller', 'dfl',
                   '--duration', '3', '--out', str(out)])
    assert sim_command.run(args) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f'p3at sim: 2 robots in one world, 3 s, reports in {out}')
    assert '| robot1 - robot2 |' in printed
    summary = json.loads((out / 'fleet.json').read_text())
    assert sorted(summary['robots']) == ['robot1', 'robot2']
    (pair,) = summary['pairs']
    assert 2.7 < pair['min_distance_m'] < 3.5  # 6 m apart, closing at 2 x 0.5 m/s for 3 s
    for ns in ('robot1', 'robot2'):
        assert json.loads((out / ns / 'metrics.json').read_text())['samples'] >= 25
    assert (out / 'fleet.png').is_file()


def test_a_bad_fleet_file_is_one_error_line_and_status_2(tmp_path, capsys):
    fleet = tmp_path / 'fleet.yaml'
    fleet.write_text('robots: [{namespace: 1robot}]\n')
    assert sim_command.run(_parse(['--fleet', str(fleet), '--out', str(tmp_path / 'no')])) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith('error: ') and '1robot' in captured.err
    assert not (tmp_path / 'no').exists()

"""``p3at sim``: the system in-process from the same YAML, its report, and its refusals."""

import argparse
import json
from pathlib import Path

from p3at_nmpc.app import sim_command
from p3at_nmpc.report.figures import FIGURES


def _parse(argv):
    parser = argparse.ArgumentParser()
    sim_command.add_arguments(parser)
    return parser.parse_args(argv)


def test_options_and_their_defaults():
    args = _parse([])
    assert (args.estimator, args.controller, args.params, args.overrides) == (
        'mhe', 'nmpc', None, [])
    assert (args.seed, args.duration, args.out) == (None, 60.0, Path('out/sim'))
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

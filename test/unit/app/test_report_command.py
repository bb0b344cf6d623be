"""``p3at report BAG_DIR``: its options, its output, and one error line for a bad bag."""

import argparse
import json
from pathlib import Path

from p3at_nmpc.app import cli, report_command
from support.run_bags import synthetic_run, write_bag


def _parse(argv):
    parser = argparse.ArgumentParser()
    report_command.add_arguments(parser)
    return parser.parse_args(argv)


def test_options_and_their_defaults():
    args = _parse(['some/bag'])
    assert (args.bag, args.out, args.namespace, args.title) == (
        Path('some/bag'), Path('out/report'), '', None)
    args = _parse(['b', '--out', 'o', '--namespace', 'robot1', '--title', 'T'])
    assert (args.out, args.namespace, args.title) == (Path('o'), 'robot1', 'T')


def test_cli_report(tmp_path, capsys):
    write_bag(tmp_path / 'bag', synthetic_run(), namespace='robot1')
    assert cli.main(['report', str(tmp_path / 'bag'), '--out', str(tmp_path / 'out'),
                     '--namespace', 'robot1', '--title', 'robot one']) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f'p3at report: {tmp_path / "bag"}, figures and metrics in '
                              f'{tmp_path / "out"}\n')
    assert json.loads(printed[printed.index('{'):]) == json.loads(
        (tmp_path / 'out' / 'metrics.json').read_text())
    assert json.loads(printed[printed.index('{'):])['samples'] == 200
    assert (tmp_path / 'out' / 'metrics.md').read_text().startswith('# robot one\n')
    assert cli.main(['report', str(tmp_path / 'bag'), '--out', str(tmp_path / 'x')]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    assert captured.err.startswith('error: ') and captured.err.count('\n') == 1
    assert 'no messages on /ground_truth/odom' in captured.err
    assert not (tmp_path / 'x').exists()  # nothing written for a bag that cannot be read

"""``p3at bench``: the chosen benchmarks run, one Markdown table each, and the JSON file."""

import argparse
import json

from p3at_nmpc.app import bench_command
import pytest


def _parse(argv):
    parser = argparse.ArgumentParser()
    bench_command.add_arguments(parser)
    return parser.parse_args(argv)


def test_options_name_the_benchmarks_and_repeat():
    args = _parse([])
    assert (args.json, args.only, args.quick) == (None, None, False)
    args = _parse(['--only', 'estimation', '--only', 'control', '--quick'])
    assert args.only == ['estimation', 'control'] and args.quick
    assert sorted(bench_command.BENCHMARKS) == ['control', 'estimation']
    with pytest.raises(SystemExit):
        _parse(['--only', 'transport'])  # a bag's figures, not a benchmark that runs


def test_a_quick_run_prints_its_table_and_writes_its_figures(tmp_path, capsys):
    path = tmp_path / 'deep' / 'bench.json'
    assert bench_command.run(_parse(['--only', 'estimation', '--quick', '--json',
                                     str(path)])) == 0
    out = capsys.readouterr().out
    saved = json.loads(path.read_text())
    assert out.startswith('### estimation\n')
    assert out.rstrip().endswith(f'wrote {path}')
    rows = [line for line in out.splitlines() if line.startswith('| ') and
            not line.startswith('| setup')]
    assert [row.split(' | ')[0][2:] for row in rows] == list(saved)
    assert len(saved) == 4 and any(name.startswith('ekf') for name in saved)
    for figures in saved.values():
        assert 0.0 < figures['p50_ms'] <= figures['p99_ms'] <= figures['max_ms']
        assert figures['n'] > 0

"""
The comparison of cases over seeds, run with stand-in estimators and controllers.

The stand-ins are :mod:`support.standins`; here the comparisons run in parallel worker
processes and in series.  The comparison's own rules (scenarios, values, failures) are
tested in ``test/unit/evaluation/test_compare.py``; the real four cases run in
``test_compare_cases.py``.
"""

import io
import json
import math

import numpy as np
from p3at_nmpc.evaluation.compare import CASES, run_comparison, write_comparison
from p3at_nmpc.evaluation.metrics import ALL_COLUMNS
from p3at_nmpc.report.figures import FIGURES
import pytest
from scipy import stats
from support.standins import standin_builder

DURATION = 14.0
PNG = b'\x89PNG\r\n\x1a\n'
TIMING = ('compute_mean_ms', 'compute_p99_ms', 'compute_max_ms', 'update_mean_ms',
          'update_max_ms', 'deadline_misses')


def untimed(metrics):
    """Return the figures that do not depend on the machine's speed."""
    return {k: v for k, v in metrics.to_dict().items() if k not in TIMING}


@pytest.fixture(scope='module')
def parallel():
    stream = io.StringIO()
    comparison = run_comparison('paper', 2, builder=standin_builder, duration=DURATION,
                                workers=2, progress=stream)
    return comparison, stream.getvalue()


def test_table_has_one_row_per_case(parallel):
    comparison, progress = parallel
    table = comparison.markdown().splitlines()
    assert table[0].startswith('### paper: ') and '2 seeds' in table[0]
    assert table[2].startswith('| case | tracking RMS [m] |')
    assert [row.split(' | ')[0] for row in table[4:]] == [f'| {c.label}' for c in CASES['paper']]
    assert progress.startswith('\rcompare paper [') and progress.endswith('\n')
    assert '12/12 runs' in progress.splitlines()[-1]


def test_seeds_are_paired_across_cases(parallel):
    comparison, _ = parallel
    m = comparison.metrics
    assert comparison.seeds == (1, 2)
    for a, b in (('EKF-DFL', 'MHE-DFL'), ('MHE-NMPC', 'EKF-NMPC')):
        assert [r.path_rms_m for r in m[a]] == [r.path_rms_m for r in m[b]]
        np.testing.assert_array_equal(comparison.runs[a].x_true, comparison.runs[b].x_true)
    assert m['EKF-DFL'][0].path_rms_m != m['EKF-NMPC'][0].path_rms_m
    assert m['EKF-DFL'][0].path_rms_m != m['EKF-DFL'][1].path_rms_m


def test_parallel_equals_serial_and_json_has_intervals(parallel, tmp_path):
    comparison, _ = parallel
    cases = CASES['paper'][:2]
    serial = run_comparison('paper', 2, cases=cases, builder=standin_builder,
                            duration=DURATION, workers=1, progress=None)
    for case in cases:
        assert [untimed(m) for m in serial.metrics[case.label]] == \
            [untimed(m) for m in comparison.metrics[case.label]]
    write_comparison(serial, tmp_path)
    saved = json.loads((tmp_path / 'compare.json').read_text())
    assert saved['scenario'] == 'paper' and saved['seeds'] == [1, 2]
    assert [c['label'] for c in saved['cases']] == [c.label for c in cases]
    first = saved['cases'][0]
    assert set(first['summary']) == set(ALL_COLUMNS) and len(first['runs']) == 2
    values = [r['path_rms_m'] for r in first['runs']]
    summary = first['summary']['path_rms_m']
    assert summary['mean'] == pytest.approx(np.mean(values)) and summary['n'] == 2
    half = stats.t.ppf(0.975, 1) * np.std(values, ddof=1) / math.sqrt(2)
    assert summary['half_width'] == pytest.approx(half)
    assert summary['low'] == pytest.approx(summary['mean'] - half)
    assert '± ' in (tmp_path / 'compare.md').read_text()
    assert (tmp_path / 'trajectories.png').read_bytes().startswith(PNG)
    for case in cases:
        for name in FIGURES:
            assert (tmp_path / 'cases' / case.label / name).read_bytes().startswith(PNG)

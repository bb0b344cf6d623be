"""
Every number has a range, and a run that measured nothing says so (issue 16, finding 5).

Measured before: ``initial_pose=[1.0e+300,0,0]`` was accepted (no range), the estimator never
localised, and ``p3at launch`` returned 0 with every metric None; ``rate=10000`` was accepted
and the plant reached 1.4 kHz while reporting OK (it sustains 1 kHz beside the whole system
on this 2-core machine: 81-99 % of 1 kHz, 57-99 % of 2 kHz, so 1 kHz is the bound).
"""

from __future__ import annotations

import math

from p3at_nmpc.app import roster
from p3at_nmpc.app.params import node_specs
import pytest
from support.paths import CONFIG
from support.processes import run_module

NUMERIC = ('float', 'int', 'floats', 'ints')


@pytest.mark.parametrize('node', roster.node_names())
def test_every_number_of_every_node_has_a_finite_range(node):
    unbounded = [name for name, spec in node_specs(node).items() if spec.kind_key in NUMERIC
                 and not (spec.lo is not None and spec.hi is not None
                          and math.isfinite(spec.lo) and math.isfinite(spec.hi))]
    assert not unbounded, f'{node}: no finite range for {unbounded}'


@pytest.mark.parametrize('line, words', [
    ('initial_pose: [1.0e+300, 0.0, 0.0]', "parameter 'initial_pose' = (1e+300, 0.0, 0.0) "
                                           'is invalid: allowed [-10000, 10000]'),
    ('rate: 10000.0', "parameter 'rate' = 10000.0 is invalid: allowed [1, 1000]"),
    ('landmarks.x: [4.0, -4.0, -4.0, 1.0e+20]', "parameter 'landmarks.x'"),
])
def test_the_plant_refuses_an_absurd_number_on_one_line(tmp_path, line, words):
    """A real ``plant_node`` exits 2 naming the parameter, the value and the range."""
    path = tmp_path / 'absurd.yaml'
    path.write_text(f'/**/p3at_plant:\n  ros__parameters:\n    {line}\n')
    result = run_module('p3at_nmpc.ros.plant_node', '--ros-args', '--params-file',
                        str(CONFIG), '--params-file', str(path), cwd=tmp_path)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stdout + result.stderr
    assert words in lines[0], lines


def test_launch_refuses_an_absurd_number_in_the_file_before_starting(tmp_path):
    """``p3at launch`` reads the file as the nodes will and refuses it before one starts."""
    path = tmp_path / 'absurd.yaml'
    path.write_text(CONFIG.read_text().replace(
        'initial_pose: [2.3, 0.0, 1.7707963267948966]', 'initial_pose: [1.0e+300, 0.0, 0.0]'))
    result = run_module('p3at_nmpc.app.cli', 'launch', '--params', str(path), '--out',
                        str(tmp_path / 'out'), cwd=tmp_path)
    assert result.returncode == 2 and not (tmp_path / 'out').exists(), result.stderr
    assert result.stderr.strip() == ("error: parameter 'initial_pose' = [1e+300, 0.0, 0.0] is "
                                     'invalid: allowed [-10000, 10000], exactly 3 elements')


@pytest.mark.ros
@pytest.mark.slow
def test_a_run_that_never_localised_makes_launch_fail_with_one_line(tmp_path):
    """No landmark within reach: nothing localises, every metric is None, status 1."""
    out = tmp_path / 'run'
    result = run_module('p3at_nmpc.app.cli', 'launch', '--out', str(out), '--duration', '6',
                        '--set', 'sensors.max_range=0.5', cwd=tmp_path, timeout=400)
    errors = [line for line in result.stderr.splitlines() if line.startswith('error: ')]
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'Traceback' not in result.stdout + result.stderr
    assert len(errors) == 1 and errors[0].startswith(
        'error: the run gave no usable metrics (tracking_rms_m, localisation_position_mm '
        'None)'), result.stderr
    assert (out / 'metrics.json').exists()  # the report is written all the same

"""
The comparison's rules without its cost: values per node, cases, tables, failures.

Runs use the stand-ins of :mod:`support.standins` for a few simulated seconds, or none at
all (a comparison of hand-made metrics); the parallel runs are in
``test/closed_loop/test_compare.py``.
"""

import argparse
import io
import json

import numpy as np
from p3at_nmpc.app import roster
from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.config import ConfigError, from_values, SharedConfig
from p3at_nmpc.evaluation import compare
from p3at_nmpc.evaluation.compare import (Case, CASES, Comparison, node_values, PAPER_CASES,
                                          Progress, run_comparison, Scenario, SCENARIOS)
from p3at_nmpc.evaluation.metrics import ALL_COLUMNS, Metrics, World
import pytest
from support.standins import failing_builder, standin_builder

DURATION = 3.0


def test_free_space_scenario_has_no_obstacle():
    path = default_params_file()
    values = node_values(SCENARIOS['free_space'], [path], ['p3at_plant'], 5)['p3at_plant']
    shared = from_values(SharedConfig, values)
    assert shared.obstacles_x == () and shared.seed == 5
    comparison = run_comparison('free_space', 2, cases=[Case('ff', 'ekf', 'dfl')],
                                builder=standin_builder, duration=DURATION, workers=1,
                                progress=None)
    assert comparison.world.obstacles == ()
    summary = comparison.to_dict()['cases'][0]['summary']['min_clearance_m']
    assert summary['mean'] is None  # inf: no obstacle, written as null


def test_bad_scenarios_and_builders_fail_loudly():
    with pytest.raises(ConfigError, match="unknown scenario 'nope'"):
        run_comparison('nope', 1, builder=standin_builder, progress=None)
    typo = Scenario('typo', 'a misspelt parameter', {'nmpc_controller': {'horizon': 1.0}})
    with pytest.raises(ConfigError, match="nmpc_controller has no parameter 'horizon'"):
        run_comparison(typo, 1, builder=standin_builder, progress=None, workers=1)
    local = Scenario('local', 'a plant parameter as shared', {'/**': {'rate': 50.0}})
    with pytest.raises(ConfigError, match="/\\*\\* has no parameter 'rate'"):
        node_values(local, [default_params_file()], ['p3at_plant'], 1)
    short = node_values(SCENARIOS['paper_short_horizon'], [default_params_file()],
                        ['nmpc_controller'], 1)['nmpc_controller']
    assert (short['horizon_steps'], short['horizon_dt'], short['dt']) == (10, 0.1, 0.1)
    with pytest.raises(ValueError, match='no such controller') as err:
        run_comparison('paper', 1, builder=failing_builder, duration=1.0, progress=None)
    assert any('seed 1' in note for note in err.value.__notes__)


def test_the_cases_are_the_paper_s_four_and_the_hybrid_by_their_roster_keys():
    assert [c.label for c in PAPER_CASES] == ['EKF-DFL', 'MHE-DFL', 'MHE-NMPC', 'EKF-NMPC']
    hybrid = ['EKF-HYBRID', 'MHE-HYBRID']
    assert [c.label for c in CASES['paper']] == [c.label for c in PAPER_CASES] + hybrid
    for case in CASES['paper']:
        assert case.label == f'{case.estimator.upper()}-{case.controller.upper()}'
        roster.chosen('estimator', case.estimator)
        roster.chosen('controller', case.controller)


def test_scenario_values_come_after_the_files_section_by_section(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    dt: 0.2\n    seed: 4\n'
                    '/**/nmpc_controller:\n  ros__parameters:\n    horizon_steps: 30\n')
    scenario = Scenario('s', 'two sections', {'/**': {'trajectory.speed': 0.3},
                                              'nmpc_controller': {'horizon_steps': 12}})
    values = node_values(scenario, [path], ['p3at_plant', 'nmpc_controller'], seed=7)
    assert values['p3at_plant'] == {'dt': 0.2, 'seed': 7, 'trajectory.speed': 0.3}
    assert values['nmpc_controller'] == {'dt': 0.2, 'seed': 7, 'trajectory.speed': 0.3,
                                         'horizon_steps': 12}


def _metrics(**values) -> Metrics:
    base = dict.fromkeys(ALL_COLUMNS, 0.0)
    base.update(samples=10, nees_samples=10, collisions=0, compute_samples=10,
                deadline_misses=0, fallback_steps=0, stalled=False)
    base.update(values)
    return Metrics(**base)


def test_a_comparison_summarises_its_seeds_per_case():
    cases = (Case('A', 'ekf', 'dfl'), Case('B', 'mhe', 'nmpc'))
    metrics = {'A': [_metrics(tracking_rms_m=0.1), _metrics(tracking_rms_m=0.3)],
               'B': [_metrics(tracking_rms_m=0.2, stalled=True), _metrics(tracking_rms_m=0.2)]}
    comparison = Comparison(SCENARIOS['paper'], cases, (5, 6), 12.0, metrics, {}, World())
    summaries = comparison.summaries()
    assert summaries['A']['tracking_rms_m'].mean == pytest.approx(0.2)
    assert summaries['B']['tracking_rms_m'].half_width == 0.0
    table = comparison.markdown(columns=('tracking_rms_m', 'stalled')).splitlines()
    assert table[0] == ('### paper: config/p3at.yaml as shipped; 2 seeds, 12 s, '
                        'mean ± 95 % interval')
    assert table[2] == '| case | tracking RMS [m] | stalled |'
    assert table[4].startswith('| A | 0.2') and table[5] == '| B | 0.2 ± 0 | 1/2 |'
    saved = json.loads(json.dumps(comparison.to_dict()))
    assert (saved['scenario'], saved['duration_s'], saved['seeds']) == ('paper', 12.0, [5, 6])
    assert [c['label'] for c in saved['cases']] == ['A', 'B']
    assert saved['cases'][1]['estimator'] == 'mhe'
    assert [r['tracking_rms_m'] for r in saved['cases'][0]['runs']] == [0.1, 0.3]


def test_progress_is_redrawn_in_place_and_ends_its_line():
    stream = io.StringIO()
    bar = Progress(2, 'compare x', stream, width=4)
    bar.advance()
    assert stream.getvalue().startswith('\rcompare x [##..] 1/2 runs')
    bar.advance()
    assert stream.getvalue().split('\r')[-1].startswith('compare x [####] 2/2 runs')
    assert stream.getvalue().endswith('\n') and stream.getvalue().count('\n') == 1
    silent = Progress(1, 'quiet', None)
    silent.advance()
    assert silent.done == 1


def test_the_first_seed_s_run_is_kept_for_the_figures():
    cases = [Case('ff', 'ekf', 'dfl'), Case('slow', 'ekf', 'nmpc')]
    comparison = run_comparison('paper', 2, cases=cases, builder=standin_builder,
                                duration=DURATION, first_seed=3, workers=1, progress=None)
    assert comparison.seeds == (3, 4) and set(comparison.runs) == {'ff', 'slow'}
    assert [len(v) for v in comparison.metrics.values()] == [2, 2]
    # the kept run is the first seed's, built and run as any other
    values = node_values(SCENARIOS['paper'], [default_params_file()],
                         ['p3at_plant', 'ekf_estimator', 'dfl_controller', 'p3at_sim'], 3)
    again = standin_builder(cases[0], values, DURATION).run()
    np.testing.assert_array_equal(comparison.runs['ff'].x_true, again.x_true)
    assert comparison.metrics['ff'][0].path_rms_m != comparison.metrics['slow'][0].path_rms_m
    assert comparison.world == World.from_config(from_values(SharedConfig, node_values(
        SCENARIOS['paper'], [default_params_file()], ['p3at_plant'], 3)['p3at_plant']))


def test_the_command_refuses_a_bad_parameter_file_in_one_line(tmp_path, capsys):
    path = tmp_path / 'bad.yaml'
    path.write_text('/**:\n  ros__parameters:\n    dt: -1.0\n')
    parser = argparse.ArgumentParser()
    compare.add_arguments(parser)
    args = parser.parse_args(['--params', str(path), '--seeds', '1', '--workers', '1',
                              '--out', str(tmp_path / 'out')])
    assert (args.scenario, args.first_seed, args.duration) == ('paper', 1, None)
    assert compare.run(args) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and "error: parameter 'dt' = -1.0" in err
    assert not (tmp_path / 'out').exists()


def test_pairs_differ_in_one_part_and_the_paper_s_four_give_four():
    assert compare.default_pairs(PAPER_CASES) == [
        ('EKF-DFL', 'MHE-DFL'), ('EKF-DFL', 'EKF-NMPC'), ('MHE-DFL', 'MHE-NMPC'),
        ('MHE-NMPC', 'EKF-NMPC')]


def test_paired_differences_see_what_the_spread_over_seeds_hides():
    cases = (Case('A', 'ekf', 'dfl'), Case('B', 'mhe', 'dfl'))
    noise = [0.1, 0.3, 0.2, 0.5]  # the seeds' common spread
    metrics = {'A': [_metrics(path_rms_m=v, tracking_rms_m=v) for v in noise],
               'B': [_metrics(path_rms_m=v + 0.01 + 0.001 * k, tracking_rms_m=v + (-1) ** k * 1e-3)
                     for k, v in enumerate(noise)]}
    comparison = Comparison(SCENARIOS['paper'], cases, (1, 2, 3, 4), 12.0, metrics, {}, World())
    s = comparison.summaries()
    assert s['A']['path_rms_m'].low < s['B']['path_rms_m'].mean < s['A']['path_rms_m'].high
    figures = comparison.paired()[('A', 'B')]
    assert figures['path_rms_m'].difference.mean == pytest.approx(0.0115)
    assert figures['path_rms_m'].verdict == 'b higher'
    assert figures['tracking_rms_m'].verdict == 'no difference'
    rows = comparison.paired_markdown(columns=('path_rms_m', 'tracking_rms_m')).splitlines()
    assert rows[2] == '| b - a | path RMS [m] | tracking RMS [m] |'
    assert rows[4].startswith('| B - A | 0.0115 ± 0.0') and rows[4].endswith(
        '(no difference) |')
    assert '(b higher)' in rows[4]
    saved = json.loads(json.dumps(comparison.to_dict(), allow_nan=False))
    assert saved['paired'][0]['figures']['path_rms_m']['verdict'] == 'b higher'
    assert saved['cases'][0]['nees_test']['verdict'] == 'n/a'  # no NEES samples here
    assert '### NEES against its chi-square bounds' in comparison.report()


def _solver_seen(case, values, duration):
    """Build a stand-in once the converged MHE's solver has reached its node."""
    solver = values.get('mhe_estimator', {}).get('solver', 'rti')
    assert solver == ('ipopt' if 'ipopt' in case.label else 'rti'), case.label
    assert values['p3at_plant']['sensors.max_range'] == 5.0
    return standin_builder(case, values, duration)


def test_a_hard_estimation_scenario_runs_the_three_estimators_with_their_own_settings():
    comparison = run_comparison('range_limited', 1, builder=_solver_seen, duration=DURATION,
                                workers=1, progress=None)
    assert comparison.cases == compare.ESTIMATION_CASES
    assert [c.label for c in comparison.cases] == ['EKF-NMPC', 'MHE-NMPC', 'MHE(ipopt)-NMPC']
    assert compare.default_pairs(comparison.cases) == [
        ('EKF-NMPC', 'MHE-NMPC'), ('EKF-NMPC', 'MHE(ipopt)-NMPC'),
        ('MHE-NMPC', 'MHE(ipopt)-NMPC')]  # every two estimators behind one controller
    hard = [s for s in SCENARIOS.values() if s.kind == 'estimation']
    assert {s.name for s in hard} == {'range_limited', 'narrow_view', 'clutter',
                                      'large_initial_error', 'failing_drive'}

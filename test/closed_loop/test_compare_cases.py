"""
The paper's four cases with the real estimators and controllers, built by the factory.

Two seeds of 60 s (two passes of the obstacle) per case, built as ``p3at launch`` would start
them (:mod:`p3at_nmpc.app.system`).  The thresholds are the product's promises
(``docs/background.md``): no case stalls or
collides, localisation stays at millimetres with a covariance that passes the chi-square
NEES test (:mod:`p3at_nmpc.evaluation.nees`), and the paper's two claims are read where they
can be read: the controllers at equal clearance (:mod:`p3at_nmpc.evaluation.sweep`: the
DFL's detour keeps 0.2 m from the obstacle, the NMPC's back-off 0.03 m, so their default
path RMS compares two distances), and MHE against EKF seed by seed.  Measured (3 seeds,
140 s): at the DFL default's clearance (0.205 m) the DFL's path RMS is 0.148 m, the NMPC's
0.178 m; the NMPC's lower path RMS at the defaults comes from its smaller margin.  In free
space at the real robot's dt = 0.25 s the NMPC tracks better.
"""

import json

import numpy as np
from p3at_nmpc.app import cli
from p3at_nmpc.evaluation.compare import PAPER_CASES, run_comparison, write_comparison
from p3at_nmpc.evaluation.sweep import Margin, run_sweep
from p3at_nmpc.report.figures import FIGURES
import pytest

SEEDS = 2
DURATION = 60.0
PNG = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def paper():
    # four seeds: the NEES bounds need the spread of three or more (evaluation/nees.py)
    return run_comparison('paper', 4, duration=DURATION, workers=2, progress=None)


@pytest.mark.slow
def test_no_case_stalls_or_collides(paper, tmp_path):
    for case in PAPER_CASES:
        for seed, m in zip(paper.seeds, paper.metrics[case.label]):
            where = f'{case.label}, seed {seed}'
            assert not m.stalled, where
            assert m.collisions == 0 and m.min_clearance_m > 0.0, where
            assert m.path_rms_m < 0.2 and m.tracking_rms_m < 0.3, where
            assert abs(m.compute_samples - m.samples) <= 1, where  # every step
    write_comparison(paper, tmp_path)
    assert (tmp_path / 'trajectories.png').read_bytes().startswith(PNG)
    for case in PAPER_CASES:
        for name in FIGURES:
            assert (tmp_path / 'cases' / case.label / name).read_bytes().startswith(PNG)


@pytest.mark.slow
def test_localisation_is_millimetres_and_consistent(paper):
    for case in PAPER_CASES:
        for m in paper.metrics[case.label]:
            assert m.localisation_position_mm < 10.0, case.label
            assert m.localisation_theta_mrad < 2.0, case.label
    for label, test in paper.nees().items():  # both estimators, pooled over the seeds
        assert test.verdict == 'consistent', f'{label}: {test.describe()}'


@pytest.mark.slow
def test_seeds_pair_the_noise_across_estimators(paper):
    for a, b in (('EKF-DFL', 'MHE-DFL'), ('EKF-NMPC', 'MHE-NMPC')):
        gap = np.abs(paper.runs[a].x_true[:, :2] - paper.runs[b].x_true[:, :2]).max()
        assert gap < 0.05, (a, b)


@pytest.mark.slow
def test_controllers_at_equal_clearance():
    """DFL ahead of NMPC on the path at the DFL default's clearance; the margin explains it."""
    margins = (Margin('dfl', 'dfl_controller', 'detour_d1', (0.03, 0.2)),
               Margin('nmpc', '/**', 'obstacles.default_epsilon', (0.1, 0.7)))
    sweep = run_sweep('paper', SEEDS, margins=margins, duration=DURATION, workers=2,
                      progress=None)
    print('\n' + sweep.markdown())
    dfl_default = sweep.points[1].summary
    clearance = dfl_default['min_clearance_m'].mean
    nmpc = sweep.at_clearance('nmpc', clearance)
    assert dfl_default['path_rms_m'].mean < 0.95 * nmpc, sweep.readings()
    # at the defaults the NMPC keeps less than a fifth of the DFL's clearance
    nmpc_default = sweep.points[2].summary
    assert nmpc_default['min_clearance_m'].mean < 0.2 * clearance
    assert nmpc_default['path_rms_m'].mean < dfl_default['path_rms_m'].mean


@pytest.mark.slow
def test_mhe_localises_as_well_as_ekf_seed_by_seed(paper):
    s = paper.summaries()
    for a, b in (('EKF-DFL', 'MHE-DFL'), ('EKF-NMPC', 'MHE-NMPC')):
        figures = paper.paired([(a, b)])[(a, b)]
        assert figures['localisation_position_mm'].difference.high < 0.1, figures
    for controller in ('NMPC', 'DFL'):
        ekf, mhe = s[f'EKF-{controller}'], s[f'MHE-{controller}']
        assert mhe['localisation_position_mm'].mean < 1.1 * ekf['localisation_position_mm'].mean
        assert mhe['localisation_theta_mrad'].mean < 1.1 * ekf['localisation_theta_mrad'].mean


@pytest.mark.slow
def test_nmpc_beats_dfl_in_free_space_at_the_real_robot_sample_time():
    cases = [c for c in PAPER_CASES if c.estimator == 'ekf']
    s = run_comparison('real_robot', SEEDS, cases=cases, duration=DURATION, workers=2,
                       progress=None).summaries()
    assert s['EKF-NMPC']['free_space_rms_m'].mean < 0.8 * s['EKF-DFL']['free_space_rms_m'].mean


@pytest.mark.slow
def test_short_horizon_nmpc_passes_the_obstacle():
    cases = [c for c in PAPER_CASES if c.controller == 'nmpc']
    short = run_comparison('paper_short_horizon', SEEDS, cases=cases, duration=DURATION,
                           workers=2, progress=None)
    for case in cases:
        for m in short.metrics[case.label]:
            assert not m.stalled and m.collisions == 0, case.label


@pytest.mark.slow
def test_cli_compare(tmp_path, capsys):
    assert cli.main(['compare', '--scenario', 'free_space', '--seeds', '1', '--duration', '15',
                     '--out', str(tmp_path)]) == 0
    assert '| EKF-NMPC |' in capsys.readouterr().out
    saved = json.loads((tmp_path / 'compare.json').read_text())
    assert saved['scenario'] == 'free_space' and len(saved['cases']) == 6  # the hybrid's two

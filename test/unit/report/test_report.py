"""
``report_bag`` (the package's entry, ``p3at report``): a recorded bag to its report files.

What the report holds is tested per module (test_bag_run, test_figures); here, that the
bag's run, world and diagnostics reach the report, under the bag's name by default.
"""

import json

from p3at_nmpc.evaluation.metrics import compute_metrics
from p3at_nmpc.report import report_bag
from p3at_nmpc.report.figures import FIGURES
from support.run_bags import synthetic_run, WORLD, write_bag


def test_report_bag_end_to_end(tmp_path):
    run = synthetic_run()
    write_bag(tmp_path / 'bag', run, every=10)
    values = report_bag(tmp_path / 'bag', tmp_path / 'out')
    assert values['compute_samples'] == 200  # every step, not the diagnostics' 20
    assert values['tracking_rms_m'] == compute_metrics(run).tracking_rms_m
    # the world comes from the bag's markers: its obstacle sets the free-space samples
    assert values['free_space_rms_m'] == compute_metrics(run, WORLD).free_space_rms_m
    assert json.loads((tmp_path / 'out' / 'metrics.json').read_text()) == values
    diagnostics = json.loads((tmp_path / 'out' / 'diagnostics.json').read_text())
    assert set(diagnostics) == {'nmpc_controller', 'ekf_estimator', 'p3at_plant'}
    assert '# bag' in (tmp_path / 'out' / 'metrics.md').read_text()
    assert all((tmp_path / 'out' / name).is_file() for name in FIGURES)

"""
The equal-clearance sweep: every margin value reaches its node, curves read at a clearance.

Runs use the stand-ins of :mod:`support.standins` for a few simulated seconds (they ignore
the margins: the points are checked for what reaches the nodes, not for their figures);
the curves are checked on hand-made metrics.
"""

import json
import math

from p3at_nmpc.evaluation.metrics import ALL_COLUMNS, Metrics
from p3at_nmpc.evaluation.scenarios import SCENARIOS
from p3at_nmpc.evaluation.sweep import Margin, MARGINS, run_sweep, Sweep, SweepPoint
import pytest
from support.standins import standin_builder

DFL = Margin('dfl', 'dfl_controller', 'detour_d1', (0.05, 0.2))
NMPC = Margin('nmpc', '/**', 'obstacles.default_epsilon', (0.1, 0.5))


def _metrics(clearance: float, path: float) -> Metrics:
    base = dict.fromkeys(ALL_COLUMNS, 0.0)
    base.update(samples=10, nees_samples=10, collisions=0, compute_samples=10,
                deadline_misses=0, fallback_steps=0, stalled=False,
                min_clearance_m=clearance, path_rms_m=path)
    return Metrics(**base)


def test_the_margins_are_the_two_controllers_and_hold_their_defaults():
    assert [m.controller for m in MARGINS] == ['dfl', 'nmpc']
    assert 0.2 in MARGINS[0].values and 0.1 in MARGINS[1].values  # config/p3at.yaml's


def test_each_margin_value_reaches_its_node_on_every_seed():
    seen = []

    def builder(case, values, duration):
        node = f'{case.controller}_controller'
        seen.append((case.label, values[node]['seed'], values[node].get('detour_d1'),
                     values[node].get('obstacles.default_epsilon')))
        return standin_builder(case, values, duration)

    sweep = run_sweep('paper', 2, margins=(DFL, NMPC), duration=3.0, workers=1,
                      builder=builder, progress=None)
    assert [(p.margin.controller, p.value, len(p.metrics)) for p in sweep.points] == [
        ('dfl', 0.05, 2), ('dfl', 0.2, 2), ('nmpc', 0.1, 2), ('nmpc', 0.5, 2)]
    assert ('EKF-DFL', 2, 0.05, 0.1) in seen and ('EKF-NMPC', 1, None, 0.5) in seen
    assert len(seen) == 8
    assert SCENARIOS['paper'].overrides == {}  # the base scenario is left as it was
    table = sweep.markdown().splitlines()
    assert table[4].startswith('| DFL | detour_d1 = 0.05 |') and len(table) == 4 + 4 + 1 + 2
    saved = json.loads(json.dumps(sweep.to_dict(), allow_nan=False))
    assert len(saved['points']) == 4 and len(saved['readings']) == 2


def test_a_curve_is_read_at_another_controller_s_clearance():
    points = [SweepPoint(DFL, 0.05, [_metrics(0.06, 0.10), _metrics(0.08, 0.12)]),
              SweepPoint(DFL, 0.2, [_metrics(0.20, 0.14)]),
              SweepPoint(NMPC, 0.1, [_metrics(0.03, 0.11)]),
              SweepPoint(NMPC, 0.5, [_metrics(0.15, 0.13)])]
    sweep = Sweep(SCENARIOS['paper'], 'ekf', (1, 2), 60.0, points)
    clearance, rms = sweep.curve('dfl')
    assert clearance.tolist() == pytest.approx([0.07, 0.20]) and rms.tolist() == [0.11, 0.14]
    assert sweep.at_clearance('dfl', 0.135) == pytest.approx(0.125)
    assert math.isnan(sweep.at_clearance('dfl', 0.03))  # below its least clearance
    readings = sweep.readings()
    assert readings[0].startswith('at the clearance of the DFL default (detour_d1 = 0.2: '
                                  '0.200 m), path RMS: DFL 0.1400 m, NMPC nan m')
    assert 'NMPC 0.1100 m' in readings[1] and 'DFL nan m' in readings[1]
    assert len(sweep.figure().axes[0].lines) >= 2

"""The fleet's report (report/fleet.py): pairs' closest approach on one clock."""

import math

import numpy as np
from p3at_nmpc.evaluation.metrics import World
from p3at_nmpc.report.bag_run import BagRun
from p3at_nmpc.report.fleet import closest_approach, distance_covered
import pytest
from support.run_bags import synthetic_run


def _bag_run(run, epoch):
    return BagRun(run, World(), {}, {}, epoch)


def test_the_closest_approach_is_taken_on_one_clock():
    a, b = synthetic_run(n=100), synthetic_run(n=100)  # 0.1 s samples
    a.x_true[:, :2] = np.column_stack([np.linspace(0.0, 9.9, 100), np.zeros(100)])
    b.x_true[:, :2] = np.column_stack([np.linspace(9.9, 0.0, 100), np.full(100, 0.5)])
    # b's clock starts 2 s later: at a's t, b is where its own t - 2 puts it.
    distance, when = closest_approach(_bag_run(a, 100.0), _bag_run(b, 102.0))
    # a at x = t, b at x = 9.9 - (t - 2): they pass at t = 5.95, 0.5 m apart
    assert distance == np.min(np.hypot(a.x_true[20:, 0] - np.interp(
        a.t[20:] - 2.0, b.t, b.x_true[:, 0]), 0.5))
    assert 5.8 <= when <= 6.1 and abs(distance - 0.5) < 0.06


def test_runs_that_never_overlap_have_no_closest_approach():
    a, b = synthetic_run(n=20), synthetic_run(n=20)
    distance, when = closest_approach(_bag_run(a, 0.0), _bag_run(b, 100.0))
    assert distance == math.inf and math.isnan(when)


def test_distance_covered_is_the_driven_length_over_the_reference_length():
    run = synthetic_run(n=100)
    t = run.t
    run.x_true[:, :2] = np.column_stack([0.4 * t, 0.0 * t])  # drives 80 % ...
    run.reference[:, 0] = 0.5 * t  # ... of the distance its reference runs
    run.reference[:, 1] = 0.0
    assert distance_covered(run) == pytest.approx(0.8)
    run.reference[:, :2] = 0.0
    assert math.isnan(distance_covered(run))  # a reference that did not move


def test_a_reference_set_afresh_is_not_distance_to_drive():
    run = synthetic_run(n=100)
    run.x_true[:, :2] = np.column_stack([0.5 * run.t, 0.0 * run.t])
    run.reference[:, :2] = run.x_true[:, :2]
    run.reference[50:, 0] -= 2.0  # set back 2 m half way: 98 of its 99 steps count
    assert distance_covered(run) == pytest.approx(99 / 98)

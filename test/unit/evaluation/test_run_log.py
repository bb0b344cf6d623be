"""
A run's streams to samples: the holds, the events, the interpolation and the run's span.

Each test builds a :class:`RunLog` by hand on samples every 0.1 s, so that every rule of the
module text is met with a value that can be placed by reasoning alone.
"""

import math

import numpy as np
from p3at_nmpc.evaluation.run_log import RunLog, SimResult
from p3at_nmpc.obstacles import clearance, Obstacle
import pytest

DT = 0.1
K = 10


def _log(samples: int = K, references: bool = True) -> RunLog:
    """Return a run standing at (k, 0, 0) at sample k, with a reference at every sample."""
    log = RunLog()
    for k in range(samples):
        log.truth.add(k * DT, [float(k), 0.0, 0.0])
        if references:
            log.references.add(k * DT, [float(k), 1.0, 0.0, 0.5, 0.0])
    return log


def test_a_run_without_ground_truth_has_no_samples():
    with pytest.raises(ValueError, match='without ground truth'):
        RunLog().samples()


def test_an_estimate_is_held_from_the_latest_one_before_the_sample_ends():
    log = _log()
    cov = np.eye(3)
    log.estimates.add(0.25, ([2.5, 0.0, 0.0], 2 * cov))  # in sample 2: it serves sample 2
    log.estimates.add(0.05, ([0.5, 0.0, 0.0], cov))  # streams may come in any order
    log.estimates.add(0.5, ([5.0, 0.0, 0.0], 3 * cov))  # at the end of 4: it is sample 5's
    run = log.samples()
    assert run.x_hat[:, 0].tolist() == [0.5, 0.5, 2.5, 2.5, 2.5, 5.0, 5.0, 5.0, 5.0, 5.0]
    assert run.P[1, 0, 0] == 1.0 and run.P[3, 0, 0] == 2.0 and run.P[9, 0, 0] == 3.0


def test_before_the_first_value_nothing_is_held():
    log = _log()
    log.commands.add(0.32, [0.4, 0.1])
    run = log.samples()
    assert np.isnan(run.u[:3]).all() and run.u[3:].tolist() == [[0.4, 0.1]] * (K - 3)
    assert np.isnan(run.x_hat).all() and np.isnan(run.P).all()


def test_the_last_sample_lasts_one_median_spacing():
    log = _log()
    log.commands.add(0.9 + 0.05, [1.0, 0.0])  # within the last sample
    log.commands.add(0.9 + 0.15, [2.0, 0.0])  # after it
    assert log.samples().u[-1].tolist() == [1.0, 0.0]


def test_steps_and_updates_fill_the_sample_whose_interval_holds_them():
    log = _log()
    log.steps.add(0.31, (0.004, 0.01, 2, 'fallback'))
    log.steps.add(0.55, (0.002, 0.0, 0, 'ok'))
    log.steps.add(5.0, (9.0, 9.0, 9, 'late'))  # outside the run: no sample takes it
    log.updates.add(0.0, 1e-4)
    run = log.samples()
    assert run.status == ['', '', '', 'fallback', '', 'ok', '', '', '', '']
    assert run.solve_time[3] == 0.004 and run.solve_time[5] == 0.002
    assert np.isnan(np.delete(run.solve_time, [3, 5])).all()
    assert run.max_slack[3] == 0.01 and np.isnan(run.max_slack[0])
    assert run.fallback_steps.tolist() == [0, 0, 0, 2, 0, 0, 0, 0, 0, 0]
    assert run.update_time[0] == 1e-4 and np.isnan(run.update_time[1:]).all()


def test_the_run_is_what_the_references_span_and_counts_from_its_first_sample():
    log = _log(references=False)
    for k in (3, 7):  # the controller ran from sample 3 to sample 7
        log.references.add(k * DT, [float(k), 0.0, 0.0, 0.5, 0.0])
    run = log.samples()
    assert len(run.t) == 5 and run.start == pytest.approx(0.3)
    np.testing.assert_allclose(run.t, [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-12)
    np.testing.assert_allclose(run.x_true[:, 0], [3.0, 4.0, 5.0, 6.0, 7.0])
    np.testing.assert_allclose(run.reference[:, 0], [3.0, 4.0, 5.0, 6.0, 7.0])  # linear


def test_every_step_is_kept_two_in_one_sample_too_on_the_run_s_clock():
    log = _log(references=False)
    for t in (0.32, 0.72):  # the controller's steps ran from 0.32 s to 0.72 s
        log.references.add(t, [10 * t, 0.0, 0.0, 0.5, 0.0])
    for t, seconds in ((0.72, 4e-3), (0.32, 1e-3), (0.41, 2e-3), (0.49, 3e-3)):
        log.compute.add(t, seconds)  # 0.41 and 0.49 fall into one sample: both are kept
    run = log.samples()
    assert run.start == pytest.approx(0.4)  # the first sample the references cover
    np.testing.assert_allclose(run.step_t, [-0.08, 0.01, 0.09, 0.32], atol=1e-12)
    np.testing.assert_array_equal(run.step_time, [1e-3, 2e-3, 3e-3, 4e-3])
    assert RunLog.samples(_log()).step_time.shape == (0,)  # none recorded


def test_references_are_interpolated_at_the_samples_headings_across_the_cut():
    log = _log(references=False)
    log.references.add(-0.05, [0.0, 0.0, math.pi - 0.1, 0.5, 0.0])
    log.references.add(0.95, [10.0, 0.0, -math.pi + 0.1, 0.5, 1.0])
    run = log.samples()
    assert len(run.t) == K
    # halfway between pi - 0.1 and -pi + 0.1 the short way round is pi, not 0
    k = 5  # at 0.5 s: 0.55 of the way from -0.05 s to 0.95 s
    expected = math.pi - 0.1 + 0.55 * 0.2
    assert run.reference[k, 2] == pytest.approx(math.remainder(expected, 2 * math.pi))
    assert np.all(np.abs(run.reference[:, 2]) > math.pi - 0.11)
    assert run.reference[k, 4] == pytest.approx(0.55)


def test_clearance_is_recorded_or_taken_from_the_poses():
    obstacle = Obstacle(4.0, 0.0, 0.5, 0.0)
    log = _log()
    run = log.samples((obstacle,))
    np.testing.assert_allclose(run.clearance, clearance(run.x_true[:, :2], (obstacle,)))
    for k in range(K):
        log.clearances.add(k * DT, -1.0 if k == 2 else 7.0)
    assert log.samples((obstacle,)).clearance.tolist() == [7.0, 7.0, -1.0] + [7.0] * 7


def test_the_plant_s_running_minimum_sharpens_the_nearest_sample_of_its_interval():
    obstacle = Obstacle(6.2, 0.0, 0.1, 0.0)  # nearest to sample 6 (0.1 m off its surface)
    log = _log()
    log.plant_minima.add(0.25, 5.0)  # in sample 2: no closer than sample 2 itself (4.1 m)
    log.plant_minima.add(0.85, 0.02)  # dropped since: closer than any sample showed
    run = log.samples((obstacle,))
    poses = clearance(run.x_true[:, :2], (obstacle,))
    changed = np.flatnonzero(run.clearance != poses)
    assert changed.tolist() == [6] and run.clearance[6] == 0.02


def test_collisions_are_the_reported_count_or_the_entries_the_samples_show():
    obstacle = Obstacle(4.5, 0.0, 1.0, 0.0)  # samples 4 and 5 inside
    log = _log()
    assert log.samples((obstacle,)).collisions == 1  # one entry, two samples inside
    log.collisions = 3
    assert log.samples((obstacle,)).collisions == 3


def _result(**changes) -> SimResult:
    n = 4
    base = {'t': np.arange(n) * DT, 'x_true': np.zeros((n, 3)), 'x_hat': np.zeros((n, 3)),
            'P': np.zeros((n, 3, 3)), 'u': np.zeros((n, 2)), 'reference': np.zeros((n, 5)),
            'solve_time': np.zeros(n), 'update_time': np.zeros(n), 'clearance': np.zeros(n)}
    base.update(changes)
    return SimResult(**base)


def test_sim_result_errors_and_the_transient_mask():
    x_true = np.array([[0.0, 0.0, math.pi - 0.01], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0],
                       [3.0, 4.0, 0.0]])
    x_hat = np.array([[0.1, 0.0, -math.pi + 0.01], [1.0, 1.0, 0.5], [0.0, 0.0, 0.0],
                      [3.0, 4.0, 0.0]])
    run = _result(x_true=x_true, x_hat=x_hat)
    np.testing.assert_allclose(run.tracking_error(), [0.0, math.sqrt(2), 0.0, 5.0])
    error = run.localisation_error()
    np.testing.assert_allclose(error[0], [0.1, 0.0, 0.02], atol=1e-12)  # wrapped
    np.testing.assert_allclose(error[1], [0.0, 0.0, 0.5])
    assert run.after(0.15).tolist() == [False, False, True, True]
    assert run.after(0.1).tolist() == [False, True, True, True]

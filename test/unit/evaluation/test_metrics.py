"""The run metrics against values computed by hand on synthetic runs."""

import json
import math

import numpy as np
from p3at_nmpc.evaluation.metrics import (ALL_COLUMNS, compute_metrics, DEFAULT_COLUMNS,
                                          markdown_table, Metrics, path_distance, summarise,
                                          World)
from p3at_nmpc.loop.simulation import SimResult
from p3at_nmpc.obstacles import clearance, Obstacle
from p3at_nmpc.trajectory import Circle
import pytest
from scipy import stats

DT = 0.1
CIRCLE = Circle((0.0, 0.0), 2.0, 0.5)
OBSTACLE = Obstacle(-2.0, 0.0, 0.3, 0.1)


def synthetic_run(duration: float = 40.0, radius: float = 2.0, lag: float = 0.0,
                  x_true: np.ndarray | None = None) -> SimResult:
    """Return a run on the 2 m circle whose robot is at ``radius`` and ``lag`` s behind."""
    t = np.arange(int(round(duration / DT))) * DT
    ref = CIRCLE(t)
    reference = np.column_stack([ref.pose(), ref.controls()])
    if x_true is None:
        behind = CIRCLE(t - lag).pose()
        x_true = behind.copy()
        x_true[:, :2] *= radius / 2.0
    n = len(t)
    return SimResult(t=t, x_true=x_true, x_hat=x_true.copy(), P=np.zeros((n, 3, 3)),
                     u=reference[:, 3:].copy(), reference=reference,
                     solve_time=np.full(n, 1e-3), update_time=np.full(n, 2e-4),
                     clearance=np.full(n, 1.0), status=['ok'] * n,
                     max_slack=np.zeros(n), fallback_steps=np.zeros(n, dtype=int))


def test_constant_offset_gives_its_rms():
    m = compute_metrics(synthetic_run(radius=2.1))
    assert m.tracking_rms_m == pytest.approx(0.1, abs=1e-12)
    assert m.tracking_max_m == pytest.approx(0.1, abs=1e-12)
    # The path is the polyline of the reference: its chords lie 0.16 mm inside the circle.
    assert m.path_rms_m == pytest.approx(0.1, abs=2e-4)
    assert m.samples == 400 and m.duration_s == pytest.approx(40.0)


def test_path_rms_ignores_a_lag_along_the_path():
    m = compute_metrics(synthetic_run(lag=1.0))
    assert m.tracking_rms_m == pytest.approx(2 * 2.0 * math.sin(0.125), abs=1e-12)
    assert m.path_rms_m < 2e-4


def test_path_distance_is_exact_to_segments():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    points = np.array([[0.5, 0.3], [2.0, 0.5], [-1.0, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(path_distance(points, path, chunk=3), [0.3, 1.0, 1.0, 1.0])
    assert path_distance(points[:1], path[:1])[0] == pytest.approx(math.hypot(0.5, 0.3))


def test_transient_is_left_out():
    run = synthetic_run(radius=2.1)
    run.x_true[run.t < 10.0, :2] *= 2.0
    m = compute_metrics(run, transient=10.0)
    assert m.tracking_rms_m == pytest.approx(0.1, abs=1e-12)
    assert compute_metrics(run, transient=0.0).tracking_rms_m > 0.5


def test_free_space_leaves_out_the_samples_near_an_obstacle():
    run = synthetic_run(radius=2.1)
    near = clearance(run.reference[:, :2], (OBSTACLE,)) <= 1.0
    run.x_true[near, :2] *= 2.3 / 2.1
    m = compute_metrics(run, World((OBSTACLE,)), free_space_margin=1.0)
    assert m.free_space_rms_m == pytest.approx(0.1, abs=1e-12)
    assert m.tracking_rms_m > 0.12
    assert compute_metrics(run).free_space_rms_m == pytest.approx(m.tracking_rms_m)


def test_localisation_errors_in_mm_and_mrad_with_heading_wrapped():
    run = synthetic_run()
    run.x_hat += [0.003, -0.004, 0.0005]
    run.x_true[:, 2] = math.pi - 0.0002
    run.x_hat[:, 2] = -math.pi + 0.0003  # 0.5 mrad ahead across the wrap
    m = compute_metrics(run)
    assert m.localisation_x_mm == pytest.approx(3.0)
    assert m.localisation_y_mm == pytest.approx(4.0)
    assert m.localisation_position_mm == pytest.approx(5.0)
    assert m.localisation_theta_mrad == pytest.approx(0.5, rel=1e-6)


def test_the_figures_from_t_0_include_the_transient():
    run = synthetic_run()
    run.x_true[:50, 1] += 0.3  # 0.3 m off for the first 5 s, on the reference after
    run.x_hat[:50, 0] += 0.01
    m = compute_metrics(run)
    assert m.tracking_rms_m == pytest.approx(0.0, abs=1e-9) and m.path_rms_m < 1e-3
    assert m.tracking_rms_all_m == pytest.approx(0.3 * math.sqrt(50 / 400), rel=1e-6)
    assert m.path_rms_all_m > 0.05
    assert m.localisation_position_all_mm > 1.0 > m.localisation_position_mm


def test_nees_of_consistent_errors_is_three():
    run = synthetic_run(duration=110.0)
    rng = np.random.default_rng(7)
    a = rng.normal(size=(len(run.t), 3, 3)) * [[0.01], [0.01], [0.001]]
    run.P[:] = a @ np.swapaxes(a, 1, 2) + 1e-8 * np.eye(3)
    run.x_hat = run.x_true + np.einsum('kij,kj->ki', np.linalg.cholesky(run.P),
                                       rng.standard_normal((len(run.t), 3)))
    run.P[-50:] = 0.0  # no covariance: left out
    m = compute_metrics(run)
    k = len(run.t) - 100 - 50
    assert m.nees_samples == k
    low, high = stats.chi2.ppf([0.0005, 0.9995], 3 * k) / k
    assert low < m.nees_mean < high
    assert 0.8 * k < m.nees_effective <= 1.2 * k  # independent draws: all of them count
    run.P[:] = 0.0
    zero = compute_metrics(run)
    assert math.isnan(zero.nees_mean) and zero.nees_samples == 0


def test_a_robot_standing_still_is_stalled():
    t = np.arange(400) * DT
    held = CIRCLE(np.where(t < 15.0, t, np.where(t < 25.0, 15.0, t - 10.0))).pose()
    held[(t >= 15.0) & (t < 25.0), 2] += np.linspace(0.0, 3.0, 100)  # turning in place
    m = compute_metrics(synthetic_run(x_true=held))
    assert m.longest_stall_s == pytest.approx(10.0)
    assert m.stalled
    brief = CIRCLE(np.where(t < 15.0, t, np.where(t < 18.0, 15.0, t - 3.0))).pose()
    m = compute_metrics(synthetic_run(x_true=brief), stall_time=5.0)
    assert m.longest_stall_s == pytest.approx(3.0) and not m.stalled
    assert compute_metrics(synthetic_run(radius=2.1)).longest_stall_s == 0.0


def test_clearance_collisions_compute_time_and_fallbacks():
    run = synthetic_run()
    run.clearance[123] = -0.02
    run.collisions = 1
    run.solve_time[::4] = np.linspace(0.02, 0.2, 100)
    run.solve_time[1::4] = np.nan  # not reported
    run.fallback_steps[200:203] = [1, 2, 3]
    run.max_slack[250] = 0.4
    m = compute_metrics(run)
    assert m.min_clearance_m == -0.02 and m.collisions == 1
    reported = run.solve_time[np.isfinite(run.solve_time)]
    assert m.compute_samples == 300
    assert m.compute_mean_ms == pytest.approx(1e3 * reported.mean())
    assert m.compute_p99_ms == pytest.approx(1e3 * np.percentile(reported, 99))
    assert m.compute_max_ms == pytest.approx(200.0)
    assert m.deadline_misses == int(np.count_nonzero(reported > DT + 1e-12))
    assert m.update_mean_ms == pytest.approx(0.2)
    assert m.fallback_steps == 3 and m.max_slack == 0.4
    assert compute_metrics(run, dt=0.25).deadline_misses == 0
    assert compute_metrics(run, World()).min_clearance_m == -0.02


def test_compute_figures_take_every_step_when_the_run_has_them():
    run = synthetic_run()
    run.step_t = np.arange(450) * 0.09  # more steps than samples (a fast timer)
    run.step_time = np.full(450, 1e-3)
    run.step_time[7] = 0.15
    m = compute_metrics(run)
    assert m.compute_samples == 450 and m.compute_max_ms == pytest.approx(150.0)
    assert m.deadline_misses == 1


def test_to_dict_is_strict_json():
    m = compute_metrics(synthetic_run(duration=5.0))  # all samples in the transient
    d = m.to_dict()
    assert list(d) == list(ALL_COLUMNS)
    assert d['tracking_rms_m'] is None and d['nees_mean'] is None
    assert json.loads(json.dumps(d, allow_nan=False)) == d


def test_summary_mean_and_t_interval():
    base = compute_metrics(synthetic_run())
    runs = [Metrics(**{**base.__dict__, 'tracking_rms_m': v, 'stalled': s,
                       'nees_mean': nees})
            for v, s, nees in ((1.0, True, math.nan), (2.0, False, 3.0), (3.0, True, 5.0))]
    s = summarise(runs)
    assert s['tracking_rms_m'].mean == 2.0 and s['tracking_rms_m'].n == 3
    half = stats.t.ppf(0.975, 2) * 1.0 / math.sqrt(3)
    assert s['tracking_rms_m'].half_width == pytest.approx(half)
    assert s['tracking_rms_m'].low == pytest.approx(2.0 - half)
    assert s['stalled'].mean == pytest.approx(2 / 3)
    assert s['nees_mean'].n == 2 and s['nees_mean'].mean == 4.0
    assert math.isnan(summarise(runs[:1])['tracking_rms_m'].half_width)
    d = s['tracking_rms_m'].to_dict()
    assert set(d) == {'mean', 'half_width', 'low', 'high', 'n'}


def test_markdown_tables_of_runs_and_summaries():
    m = compute_metrics(synthetic_run(radius=2.1))
    table = markdown_table({'a': m, 'b': m})
    lines = table.splitlines()
    assert len(lines) == 4 and lines[0].startswith('| run | tracking RMS [m] |')
    assert lines[2].startswith('| a | 0.1 |') and lines[2].endswith('| no |')
    s = summarise([m, m, m])
    row = markdown_table({'case': s}, key='case').splitlines()[2]
    assert '0.1 ± 0' in row and row.endswith('| 0/3 |')
    tall = markdown_table({'a': m}, ALL_COLUMNS, transpose=True, title='T').splitlines()
    assert tall[0] == '### T' and len(tall) == 4 + len(ALL_COLUMNS)
    assert set(DEFAULT_COLUMNS) <= set(ALL_COLUMNS)

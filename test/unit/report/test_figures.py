"""
The figures of a run and :func:`write_report`: what is drawn is the run's data.

Figures are inspected as matplotlib objects (lines, patches, axes limits) rather than as
pictures; one test writes the PNG files and the metrics.
"""

import json
import math

from matplotlib.patches import Circle
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.evaluation.metrics import ALL_COLUMNS, compute_metrics, World
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.report.figures import (comparison_figure, compute_time_figure, controls_figure,
                                      FIGURES, localisation_figure, mode_spans,
                                      trajectory_figure, write_json, write_report)
import pytest
from support.run_bags import PNG, synthetic_run, WORLD


def _line(ax, label):
    (line,) = [line for line in ax.get_lines() if line.get_label() == label]
    return line


def test_write_report_writes_figures_and_metrics(tmp_path):
    run = synthetic_run()
    shared = SharedConfig()  # the world given as the configuration that describes it
    values = write_report(run, tmp_path / 'out', 'synthetic', shared,
                          reported={'p3at_plant': {'collisions': '0'}})
    for name in FIGURES:
        data = (tmp_path / 'out' / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name
    saved = json.loads((tmp_path / 'out' / 'metrics.json').read_text())
    expected = compute_metrics(run, World.from_config(shared)).to_dict()
    assert list(saved) == list(ALL_COLUMNS)
    assert saved == values == expected
    assert saved['free_space_rms_m'] != compute_metrics(run, WORLD).to_dict()['free_space_rms_m']
    assert saved['samples'] == 200 and saved['compute_samples'] == 200
    assert saved['tracking_rms_m'] == pytest.approx(0.0707, rel=0.2)
    md = (tmp_path / 'out' / 'metrics.md').read_text()
    assert md.startswith('# synthetic') and 'tracking RMS [m]' in md
    assert all(f'![{name[:-4]}]({name})' in md for name in FIGURES)
    assert json.loads((tmp_path / 'out' / 'diagnostics.json').read_text()) == {
        'p3at_plant': {'collisions': '0'}}


def test_the_trajectory_draws_the_paths_the_obstacles_inflated_and_the_landmarks():
    run = synthetic_run(n=50)
    ax = trajectory_figure(run, WORLD, 'title').axes[0]
    np.testing.assert_array_equal(_line(ax, 'true').get_xydata(), run.x_true[:, :2])
    np.testing.assert_array_equal(_line(ax, 'estimate').get_xydata(), run.x_hat[:, :2])
    np.testing.assert_array_equal(_line(ax, 'reference').get_xydata(), run.reference[:, :2])
    np.testing.assert_array_equal(_line(ax, 'landmarks').get_xydata(),
                                  np.array(WORLD.landmarks))
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    (obstacle,) = WORLD.obstacles
    assert sorted((c.get_radius(), c.get_fill()) for c in circles) == [
        (obstacle.radius, True), (obstacle.radius * (1 + obstacle.epsilon), False)]
    assert all(c.center == (obstacle.x, obstacle.y) for c in circles)
    assert ax.get_title() == 'title'


def test_a_moving_obstacle_is_drawn_at_start_and_end_and_the_perceived_ones_beside():
    run = synthetic_run(n=50)  # 4.9 s
    mover = Obstacle(0.0, -3.0, 0.3, 0.2, vx=0.0, vy=0.5)
    seen = ((1.0, (Obstacle(0.05, -2.5, 0.25),)), (3.0, (Obstacle(0.02, -1.5, 0.28),)))
    ax = trajectory_figure(run, World((mover,), perceived=seen), '').axes[0]
    (track,) = [line for line in ax.get_lines() if line.get_label() == 'obstacle track']
    np.testing.assert_allclose(track.get_xydata(), [[0.0, -3.0], [0.0, -3.0 + 0.5 * 4.9]])
    np.testing.assert_allclose(_line(ax, 'avoided (known and perceived)').get_xydata(),
                               [[0.05, -2.5], [0.02, -1.5]])
    dash_dotted = [p for p in ax.patches if isinstance(p, Circle) and p.get_linestyle() == '-.']
    assert [(c.center, c.get_radius()) for c in dash_dotted] == [((0.02, -1.5), 0.28)]


def test_a_run_without_estimates_draws_no_estimate():
    run = synthetic_run(n=20)
    run.x_hat[:] = np.nan
    ax = trajectory_figure(run, World(), '').axes[0]
    labels = {line.get_label() for line in ax.get_lines()}
    assert 'estimate' not in labels and 'landmarks' not in labels and 'true' in labels
    assert not ax.patches


def test_the_controls_are_the_commands_held_beside_the_reference():
    run = synthetic_run(n=30)
    v_ax, w_ax = controls_figure(run).axes
    for column, ax in enumerate((v_ax, w_ax)):
        (command,) = [line for line in ax.get_lines() if 'command' in line.get_label()]
        assert command.get_drawstyle() == 'steps-post'
        np.testing.assert_array_equal(command.get_ydata(), run.u[:, column])
        (reference,) = [line for line in ax.get_lines() if 'reference' in line.get_label()]
        np.testing.assert_array_equal(reference.get_ydata(), run.reference[:, 3 + column])


def test_a_switching_controller_s_modes_are_shaded_on_the_path_and_the_controls():
    run = synthetic_run(n=30)
    run.mode = ['dfl'] * 10 + ['nmpc'] * 12 + ['dfl'] * 8
    assert mode_spans(run) == [(0, 10, 'dfl'), (10, 22, 'nmpc'), (22, 30, 'dfl')]
    ax = trajectory_figure(run, World(), '').axes[0]
    bands = [line for line in ax.get_lines() if line.get_linewidth() == 7.0]
    assert [len(b.get_xdata()) for b in bands] == [11, 13, 8]  # each joined to the next
    np.testing.assert_array_equal(bands[1].get_xdata(), run.x_true[10:23, 0])
    labels = {line.get_label() for line in ax.get_lines()}
    assert {'DFL mode', 'NMPC mode'} <= labels
    v_ax, w_ax = controls_figure(run).axes
    assert len(v_ax.patches) == len(w_ax.patches) == 3
    assert {'DFL mode', 'NMPC mode'} <= {p.get_label() for p in v_ax.patches}
    run.mode = []
    assert mode_spans(run) == [] and not controls_figure(run).axes[0].patches


def test_the_localisation_axes_show_the_errors_not_the_prior_s_wide_band():
    run = synthetic_run(n=200)
    run.P[:5] = np.eye(3)  # a prior of 1 m and 1 rad: a band of +-3000 mm
    axes = localisation_figure(run).axes
    error = run.localisation_error() * 1e3
    for i, ax in enumerate(axes):
        low, high = ax.get_ylim()
        assert low == -high
        assert np.percentile(np.abs(error[:, i]), 99) < high < 300.0  # a tenth of the band
        np.testing.assert_allclose(_line(ax, 'error').get_ydata(), error[:, i])


def test_compute_times_are_drawn_in_milliseconds_on_a_log_scale_with_the_period():
    run = synthetic_run(n=100)
    run.step_t = run.step_time = np.zeros(0)  # a bag recorded before controller/compute_time
    run.update_time[:] = np.nan
    run.update_time[::10] = 2e-5  # a bag with a tenth of the estimator's updates
    ax = compute_time_figure(run).axes[0]
    assert ax.get_yscale() == 'log'
    lines = {line.get_label(): line for line in ax.get_lines()}
    controller = lines['controller (100 of 100 samples)']
    np.testing.assert_allclose(controller.get_ydata(), 1e3 * run.solve_time)
    estimator = lines['estimator (10 of 100 samples)']
    assert estimator.get_linestyle() == 'None' and estimator.get_marker() == '.'
    (period,) = [line for label, line in lines.items() if label.startswith('sample period')]
    assert period.get_ydata()[0] == pytest.approx(100.0)  # dt = 0.1 s


def test_the_controller_s_every_step_is_drawn_when_the_run_has_them():
    run = synthetic_run(n=100)
    run.step_t = np.arange(103) * 0.097
    run.step_time = np.linspace(1e-4, 1e-3, 103)
    lines = {line.get_label(): line for line in compute_time_figure(run).axes[0].get_lines()}
    controller = lines['controller (103 of 103 steps)']
    np.testing.assert_allclose(controller.get_xdata(), run.step_t)
    np.testing.assert_allclose(controller.get_ydata(), 1e3 * run.step_time)


def test_a_run_without_compute_times_says_so_on_a_linear_axis():
    run = synthetic_run(n=20)
    run.solve_time[:] = np.nan
    run.step_t = run.step_time = np.zeros(0)
    run.update_time[:] = 0.0  # zero is not a time a log axis can show
    ax = compute_time_figure(run).axes[0]
    assert ax.get_yscale() == 'linear'
    assert [t.get_text() for t in ax.texts] == ['no compute times recorded']


def test_a_comparison_has_one_panel_per_case_and_hides_the_spare_one():
    runs = {label: synthetic_run(n=20, seed=k) for k, label in enumerate('ABC')}
    fig = comparison_figure(runs, WORLD, 'cases')
    axes = fig.axes
    assert len(axes) == 4
    assert [ax.get_title() for ax in axes[:3]] == ['A', 'B', 'C']
    assert [ax.get_visible() for ax in axes] == [True, True, True, False]
    for ax, run in zip(axes, runs.values()):
        np.testing.assert_array_equal(_line(ax, 'true').get_xydata(), run.x_true[:, :2])
    assert fig.get_suptitle() == 'cases'


def test_json_is_strict_and_ends_with_a_newline(tmp_path):
    write_json(tmp_path / 'a.json', {'x': [1, 2.5], 'y': None})
    text = (tmp_path / 'a.json').read_text()
    assert text.endswith('}\n') and json.loads(text) == {'x': [1, 2.5], 'y': None}
    with pytest.raises(ValueError):
        write_json(tmp_path / 'b.json', {'x': math.nan})

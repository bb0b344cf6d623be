"""
The figures of a run in the paper's spirit, and :func:`write_report`.

- trajectory against the reference with the obstacles (r_o filled, r_o (1 + eps) dashed; a
  moving one at the start and the end, its track dotted), what the controller avoided (known
  and perceived, read from the bag) and the landmarks (Fig. 3); for a comparison, one such
  panel per case;
- the controls v and w over time beside the reference's (Fig. 4);
- the localisation errors in x, y and theta with their 3-sigma bands (Fig. 5);
- the compute time per step on a log scale with the sample period as a line (Fig. 7);
- for controllers compared at equal footing, path error against minimum clearance.

A run of a switching controller (the hybrid) has its modes shaded: a wide pale band under the
true path and behind the controls, one colour per mode (:data:`MODE_COLOURS`).

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never
through pyplot, so that nothing depends on a display or on global state.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any, Mapping, Sequence

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle
import numpy as np

from ..config import SharedConfig
from ..evaluation.metrics import (ALL_COLUMNS, compute_metrics, markdown_table, Metrics,
                                  Summary, World)
from ..evaluation.run_log import SimResult

__all__ = ['mode_spans', 'plot_trajectory', 'plot_world', 'trajectory_figure',
           'controls_figure', 'localisation_figure', 'compute_time_figure', 'comparison_figure',
           'sweep_figure', 'write_report', 'write_json', 'FIGURES', 'MODE_COLOURS']

#: The files :func:`write_report` writes beside ``metrics.json`` and ``metrics.md``.
FIGURES = ('trajectory.png', 'controls.png', 'localisation.png', 'compute_time.png')

#: Shading of a switching controller's modes (any other mode: C4).
MODE_COLOURS = {'dfl': 'C2', 'nmpc': 'C1'}


def mode_spans(run: SimResult) -> list[tuple[int, int, str]]:
    """Return the runs of samples in one mode, ``(first, last + 1, mode)``, '' left out."""
    spans: list[tuple[int, int, str]] = []
    start = 0
    for k in range(1, len(run.mode) + 1):
        if k == len(run.mode) or run.mode[k] != run.mode[start]:
            if run.mode[start]:
                spans.append((start, k, run.mode[start]))
            start = k
    return spans


def _mode_colour(mode: str) -> str:
    return MODE_COLOURS.get(mode, 'C4')


def _shade_path(ax: Axes, run: SimResult) -> None:
    """Draw a wide pale band under the true path in each mode."""
    labelled: set[str] = set()
    for first, end, mode in mode_spans(run):
        ax.plot(run.x_true[first:min(end + 1, len(run.t)), 0],
                run.x_true[first:min(end + 1, len(run.t)), 1], color=_mode_colour(mode),
                lw=7.0, alpha=0.25, solid_capstyle='butt',
                label=f'{mode.upper()} mode' if mode not in labelled else None)
        labelled.add(mode)


def _shade_time(ax: Axes, run: SimResult, legend: bool) -> None:
    """Shade the time axis behind each mode."""
    labelled: set[str] = set()
    for first, end, mode in mode_spans(run):
        until = run.t[end] if end < len(run.t) else run.t[-1]
        ax.axvspan(run.t[first], until, color=_mode_colour(mode), alpha=0.15, lw=0,
                   label=f'{mode.upper()} mode' if legend and mode not in labelled else None)
        labelled.add(mode)


def _figure(width: float, height: float, rows: int = 1, cols: int = 1,
            **kwargs: Any) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width, height), layout='constrained')
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False, **kwargs)


def plot_trajectory(ax: Axes, run: SimResult, world: World, title: str = '',
                    legend: bool = True) -> None:
    """Draw the true and estimated paths, the reference, obstacles and landmarks on ``ax``."""
    _shade_path(ax, run)
    ax.plot(run.reference[:, 0], run.reference[:, 1], '--', color='0.45', lw=1.0,
            label='reference')
    if np.isfinite(run.x_hat).any():
        ax.plot(run.x_hat[:, 0], run.x_hat[:, 1], ':', color='C1', lw=1.0, label='estimate')
    ax.plot(run.x_true[:, 0], run.x_true[:, 1], color='C0', lw=1.2, label='true')
    ax.plot(*run.x_true[0, :2], 'o', color='C0', ms=5, label='start')
    plot_world(ax, run, world)
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(loc='upper left', bbox_to_anchor=(1.02, 1.0), fontsize='small')


def plot_world(ax: Axes, run: SimResult, world: World) -> None:
    """Draw the obstacles over ``run`` (see :func:`_plot_obstacles`) and the landmarks."""
    _plot_obstacles(ax, run, world)
    if world.landmarks:
        ax.plot(*np.array(world.landmarks).T, '^', color='C2', ms=7, label='landmarks')
    ax.set_aspect('equal', adjustable='box')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.grid(True, alpha=0.3)


def _plot_obstacles(ax: Axes, run: SimResult, world: World) -> None:
    """
    Draw the true obstacles and, if known, what the controller perceived and avoided.

    A moving obstacle is drawn where it was at the run's start (faint) and end, its track
    dotted between; the perceived ones are the centres of every obstacle the controller
    avoided as its list changed (crosses) and its last list's circles (dash-dotted).
    """
    span = (run.start, run.start + float(run.t[-1])) if len(run.t) else (world.at, world.at)
    for i, (first, last) in enumerate(zip(world.obstacles_at(span[0]),
                                          world.obstacles_at(span[1]))):
        if last.moving:
            ax.add_patch(Circle((first.x, first.y), first.radius, color='C3', alpha=0.15))
            ax.plot([first.x, last.x], [first.y, last.y], ':', color='C3', lw=1.0,
                    label='obstacle track' if i == 0 else None)
        ax.add_patch(Circle((last.x, last.y), last.radius, color='C3', alpha=0.5,
                            label='obstacle $r_o$' if i == 0 else None))
        ax.add_patch(Circle((last.x, last.y), last.inflated_radius, fill=False, ls='--',
                            color='C3', label=r'$r_o (1 + \epsilon)$' if i == 0 else None))
    if not world.perceived:
        return
    centres = np.array([(o.x, o.y) for _, seen in world.perceived for o in seen]).reshape(-1, 2)
    ax.plot(centres[:, 0], centres[:, 1], 'x', color='C4', ms=3, alpha=0.5,
            label='avoided (known and perceived)')
    for o in world.perceived[-1][1]:
        ax.add_patch(Circle((o.x, o.y), o.radius, fill=False, ls='-.', color='C4'))


def trajectory_figure(run: SimResult, world: World, title: str = '') -> Figure:
    """Return the trajectory against the reference with obstacles and landmarks (Fig. 3)."""
    fig, axes = _figure(8.0, 6.0)
    plot_trajectory(axes[0, 0], run, world, title)
    return fig


def comparison_figure(runs: Mapping[str, SimResult], world: World, title: str = '') -> Figure:
    """Return one trajectory panel per case, two panels a row (Fig. 3 (a)-(d))."""
    cols = min(2, len(runs))
    rows = math.ceil(len(runs) / cols)
    fig, axes = _figure(5.0 * cols, 4.8 * rows + 0.6, rows, cols, sharex=True, sharey=True)
    for ax, (label, run) in zip(axes.flat, runs.items()):
        plot_trajectory(ax, run, world, label, legend=False)
        ax.label_outer()
    for ax in axes.flat[len(runs):]:
        ax.set_visible(False)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc='outside lower center', ncols=4,
               fontsize='small')
    if title:
        fig.suptitle(title)
    return fig


def sweep_figure(curves: Mapping[str, Sequence[tuple[Summary, Summary, str]]],
                 title: str = '') -> Figure:
    """
    Return path error against minimum clearance, one curve per controller (equal footing).

    ``curves`` maps a controller to its points: (clearance, path RMS, label of the margin),
    each a mean with its 95 % interval, drawn as error bars.
    """
    fig, axes = _figure(7.0, 4.8)
    ax = axes[0, 0]
    for k, (controller, points) in enumerate(curves.items()):
        points = sorted(points, key=lambda p: p[0].mean)
        x = [c.mean for c, _, _ in points]
        y = [r.mean for _, r, _ in points]
        ax.errorbar(x, y, xerr=[np.nan_to_num(c.half_width) for c, _, _ in points],
                    yerr=[np.nan_to_num(r.half_width) for _, r, _ in points], fmt='o-',
                    color=f'C{k}', ms=4, lw=1.0, capsize=2, label=controller)
        for xi, yi, (_, _, label) in zip(x, y, points):
            ax.annotate(label, (xi, yi), textcoords='offset points', xytext=(4, 4),
                        fontsize='x-small', color=f'C{k}')
    ax.set_xlabel('minimum clearance [m]')
    ax.set_ylabel('path RMS [m]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize='small')
    if title:
        ax.set_title(title)
    return fig


def controls_figure(run: SimResult, title: str = '') -> Figure:
    """Return the commanded v and w over time beside the reference's vr and wr (Fig. 4)."""
    fig, axes = _figure(7.5, 5.0, 2, 1, sharex=True)
    for column, (name, unit) in enumerate((('v', 'm/s'), (r'\omega', 'rad/s'))):
        ax = axes[column, 0]
        _shade_time(ax, run, legend=column == 0)
        ax.plot(run.t, run.reference[:, 3 + column], '--', color='0.45', lw=1.0,
                label=f'reference ${name}_r$')
        ax.step(run.t, run.u[:, column], where='post', color='C0', lw=1.0,
                label=f'command ${name}$')
        ax.set_ylabel(f'${name}$ [{unit}]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize='small')
    axes[1, 0].set_xlabel('time [s]')
    if title:
        axes[0, 0].set_title(title)
    return fig


def localisation_figure(run: SimResult, title: str = '') -> Figure:
    """Return the estimate's errors in x, y [mm] and theta [mrad] with 3-sigma bands (Fig. 5)."""
    fig, axes = _figure(7.5, 6.5, 3, 1, sharex=True)
    error = run.localisation_error() * 1e3
    sigma = np.sqrt(np.clip(np.diagonal(run.P, axis1=1, axis2=2), 0.0, None)) * 1e3
    for i, (ax, label) in enumerate(zip(axes[:, 0], ('x error [mm]', 'y error [mm]',
                                                     r'$\theta$ error [mrad]'))):
        ax.fill_between(run.t, -3.0 * sigma[:, i], 3.0 * sigma[:, i], color='C1', alpha=0.25,
                        lw=0, label=r'$\pm 3\sigma$')
        ax.plot(run.t, error[:, i], color='C0', lw=0.8, label='error')
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        limit = _robust_limit(error[:, i], 3.0 * sigma[:, i])
        if limit > 0.0:
            ax.set_ylim(-limit, limit)
    axes[0, 0].legend(loc='upper right', fontsize='small')
    axes[-1, 0].set_xlabel('time [s]')
    if title:
        axes[0, 0].set_title(title)
    return fig


def _robust_limit(error: np.ndarray, band: np.ndarray) -> float:
    """Return an axis limit that shows the errors, not the prior's wide band (0: automatic)."""
    error, band = np.abs(error[np.isfinite(error)]), band[np.isfinite(band)]
    if not error.size:
        return 0.0
    return 1.2 * max(float(np.percentile(error, 99)),
                     float(np.percentile(band, 95)) if band.size else 0.0)


def compute_time_figure(run: SimResult, title: str = '') -> Figure:
    """
    Return the controller's and estimator's time per step, log scale, with dt (Fig. 7).

    The controller's every step when the run has them (``step_time``), else the samples
    that report one.
    """
    fig, axes = _figure(7.5, 4.0)
    ax = axes[0, 0]
    shown = False
    controller = ((run.step_t, run.step_time, 'controller', 'steps') if run.step_time.size
                  else (run.t, run.solve_time, 'controller', 'samples'))
    for t, series, label, unit, color in (
            (*controller, 'C0'), (run.t, run.update_time, 'estimator', 'samples', 'C2')):
        have = np.isfinite(series) & (series > 0.0)
        if not have.any():
            continue
        sparse = have.sum() < 0.5 * len(series)
        ax.plot(t[have], 1e3 * series[have], '.' if sparse else '-', color=color, lw=0.8,
                ms=3, label=f'{label} ({int(have.sum())} of {len(series)} {unit})')
        shown = True
    if len(run.t) > 1:
        dt = float(np.median(np.diff(run.t)))
        ax.axhline(1e3 * dt, color='C3', ls='--', lw=1.0,
                   label=f'sample period {1e3 * dt:.4g} ms')
    if shown:
        ax.set_yscale('log')
    else:
        ax.text(0.5, 0.5, 'no compute times recorded', transform=ax.transAxes, ha='center')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('compute time per step [ms]')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(loc='upper right', fontsize='small')
    if title:
        ax.set_title(title)
    return fig


def write_report(run: SimResult, out_dir: str | os.PathLike[str], title: str,
                 world: World | SharedConfig, *, transient: float = 10.0,
                 reported: Mapping[str, Mapping[str, str]] | None = None) -> dict[str, Any]:
    """
    Write the figures of ``run``, ``metrics.json`` and ``metrics.md`` into ``out_dir``.

    ``world`` may be given as the shared configuration that describes it.  ``reported`` (what
    the nodes last said on ``/diagnostics``, from a bag) is written to ``diagnostics.json``
    when given.  Returns the metrics as :meth:`Metrics.to_dict` does.
    """
    if isinstance(world, SharedConfig):
        world = World.from_config(world)
    os.makedirs(out_dir, exist_ok=True)
    metrics = compute_metrics(run, world, transient=transient)
    figures = (trajectory_figure(run, world, title), controls_figure(run, title),
               localisation_figure(run, title), compute_time_figure(run, title))
    for name, fig in zip(FIGURES, figures):
        fig.savefig(os.path.join(out_dir, name), dpi=110)
    values = metrics.to_dict()
    write_json(os.path.join(out_dir, 'metrics.json'), values)
    if reported is not None:
        write_json(os.path.join(out_dir, 'diagnostics.json'), reported)
    with open(os.path.join(out_dir, 'metrics.md'), 'w') as f:
        f.write(_metrics_markdown(title, metrics, transient) + '\n')
    return values


def _metrics_markdown(title: str, metrics: Metrics, transient: float) -> str:
    notes = (f'Errors over t >= {transient:g} s; compute time over {metrics.compute_samples} '
             f'control steps ({metrics.samples} samples).')
    table = markdown_table({title: metrics}, columns=ALL_COLUMNS, transpose=True)
    return f'# {title}\n\n{notes}\n\n{table}\n\n' + '\n'.join(
        f'![{name[:-4]}]({name})' for name in FIGURES)


def write_json(path: str | os.PathLike[str], value: Any) -> None:
    """Write ``value`` as strict JSON (no NaN), indented, ending with a newline."""
    with open(path, 'w') as f:
        json.dump(value, f, indent=2, allow_nan=False)
        f.write('\n')

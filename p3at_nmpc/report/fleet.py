"""
The report of a fleet's bag: every robot's tracking, every pair's closest approach, one figure.

:func:`fleet_report` reads each robot's run from the one bag (:func:`~.bag_run.read_run` in
its namespace), :func:`write_fleet_report` takes the runs (``p3at sim --fleet`` gives its
own), and writes ``fleet.json``, ``fleet.md`` and ``fleet.png`` into the output directory:

- per robot: path RMS (after the transient), minimum obstacle clearance and obstacle
  collisions (as in its own report), ``robot_collisions`` as its plant last reported it, and
  the share of its reference's distance it covered (:func:`distance_covered`);
- per pair: the least distance between their centres, from their ground truths on one clock
  (the second robot's poses interpolated at the first one's sample times), and when;
- one figure: every robot's true path over its reference, the obstacles, the landmarks.
"""

from __future__ import annotations

from itertools import combinations
import json
import math
import os
from typing import Any, Mapping, Sequence

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from .bag_run import BagRun, read_run
from .figures import plot_world
from ..evaluation.metrics import compute_metrics
from ..evaluation.run_log import SimResult

__all__ = ['fleet_report', 'write_fleet_report', 'closest_approach', 'distance_covered']


def closest_approach(a: BagRun, b: BagRun) -> tuple[float, float]:
    """Return the least distance between two robots' centres [m] and when, on a's clock [s]."""
    ta = a.epoch + a.run.start + a.run.t
    tb = b.epoch + b.run.start + b.run.t
    both = (ta >= tb[0]) & (ta <= tb[-1])
    if not both.any():
        return math.inf, math.nan
    xb = np.interp(ta[both], tb, b.run.x_true[:, 0])
    yb = np.interp(ta[both], tb, b.run.x_true[:, 1])
    d = np.hypot(a.run.x_true[both, 0] - xb, a.run.x_true[both, 1] - yb)
    k = int(np.argmin(d))
    return float(d[k]), float(a.run.t[both][k])


#: A reference step longer than this between two samples is a jump, not a distance [m]: at
#: the 0.1 s samples, 5 m/s, beyond any P3-AT speed.
JUMP = 0.5


def distance_covered(run: SimResult, jump: float = JUMP) -> float:
    """
    Return the distance the robot drove over the distance its reference ran (1: all of it).

    Both are path lengths over the run's samples (the reference stands while the loop holds
    the robot); a step of the reference longer than ``jump`` [m] between two samples is a
    reference set afresh (a DFL detour ended, a new route), not distance to drive, and is
    left out.  NaN for a reference that did not move.
    """
    def steps(points: np.ndarray) -> np.ndarray:
        d = np.diff(points[np.all(np.isfinite(points), axis=1)], axis=0)
        return np.hypot(d[:, 0], d[:, 1])
    reference = steps(run.reference[:, :2])
    reference = float(reference[reference <= jump].sum())
    return float(steps(run.x_true[:, :2]).sum()) / reference if reference > 0.0 else math.nan


def _robot_row(recorded: BagRun) -> dict[str, Any]:
    metrics = compute_metrics(recorded.run, recorded.world)
    plant = [v for v in recorded.reported.values() if 'collisions' in v]
    robot_collisions = plant[-1].get('robot_collisions') if plant else None
    return {'path_rms_m': metrics.path_rms_m, 'min_clearance_m': metrics.min_clearance_m,
            'collisions': metrics.collisions,
            'robot_collisions': int(robot_collisions) if robot_collisions else 0,
            'distance_covered': distance_covered(recorded.run)}


def fleet_report(bag_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str],
                 namespaces: Sequence[str], title: str = 'fleet') -> dict[str, Any]:
    """Write the fleet's report (module text) into ``out_dir``; return what fleet.json holds."""
    return write_fleet_report({ns: read_run(bag_dir, ns) for ns in namespaces}, out_dir, title)


def write_fleet_report(runs: Mapping[str, BagRun], out_dir: str | os.PathLike[str],
                       title: str = 'fleet') -> dict[str, Any]:
    """Write the report of ``runs`` (namespace -> run, bag or in-process) into ``out_dir``."""
    namespaces = list(runs)
    robots = {ns: _robot_row(recorded) for ns, recorded in runs.items()}
    pairs = []
    for a, b in combinations(namespaces, 2):
        distance, when = closest_approach(runs[a], runs[b])
        pairs.append({'pair': [a, b], 'min_distance_m': distance, 'at_s': when})
    summary = {'robots': robots, 'pairs': pairs,
               'robot_collisions': sum(r['robot_collisions'] for r in robots.values()) // 2
               if len(robots) > 1 else 0}
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, 'fleet.json'), 'w') as f:
        json.dump(_finite(summary), f, indent=2)
    with open(os.path.join(out_dir, 'fleet.md'), 'w') as f:
        f.write(_markdown(robots, pairs))
    _figure_of(runs, title).savefig(os.path.join(out_dir, 'fleet.png'), dpi=120)
    return summary


def _finite(value: Any) -> Any:
    """Return ``value`` with inf and NaN as None (JSON has neither)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _markdown(robots: Mapping[str, dict[str, Any]], pairs: list[dict[str, Any]]) -> str:
    lines = ['| robot | path RMS m | min clearance m | collisions | robot collisions | '
             'distance covered |', '|---|---|---|---|---|---|']
    lines += [f'| {ns} | {r["path_rms_m"]:.4f} | {r["min_clearance_m"]:.4f} | '
              f'{r["collisions"]} | {r["robot_collisions"]} | {r["distance_covered"]:.0%} |'
              for ns, r in robots.items()]
    lines += ['', '| pair | least distance between centres m | at s |', '|---|---|---|']
    lines += [f'| {p["pair"][0]} - {p["pair"][1]} | {p["min_distance_m"]:.3f} | '
              f'{p["at_s"]:.1f} |' for p in pairs]
    return '\n'.join(lines) + '\n'


def _figure_of(runs: Mapping[str, BagRun], title: str) -> Figure:
    fig = Figure(figsize=(8.0, 6.5), layout='constrained')
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    first = next(iter(runs.values()))
    plot_world(ax, first.run, first.world)
    for i, (ns, recorded) in enumerate(runs.items()):
        run = recorded.run
        colour = f'C{i % 10}'
        ax.plot(run.reference[:, 0], run.reference[:, 1], '--', color=colour, lw=0.8,
                alpha=0.6)
        ax.plot(run.x_true[:, 0], run.x_true[:, 1], color=colour, lw=1.2, label=ns)
        ax.plot(*run.x_true[0, :2], 'o', color=colour, ms=4)
    ax.set_title(title)
    ax.legend(loc='upper left', bbox_to_anchor=(1.02, 1.0), fontsize='small')
    return fig

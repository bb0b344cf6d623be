"""
Controllers compared at equal clearance: each one's margin swept, path error against clearance.

The path RMS counts a wider detour against its controller: the DFL's detour keeps
``detour_d1`` (0.2 m) from the obstacle, the NMPC's back-off is ``eps r_o`` (0.03 m), so the
four-case table compares two different distances from the obstacle as much as two control
laws.  Here each controller's margin is swept (:data:`MARGINS`: the DFL's ``detour_d1``,
the NMPC's ``obstacles.default_epsilon``) over the same seeds, and each point is the mean
minimum clearance and the mean path RMS over them: two curves of path error against
clearance (:func:`~p3at_nmpc.report.figures.sweep_figure`).  The paper's claim is read off
at equal clearance (:meth:`Sweep.at_clearance`: one curve interpolated at the other's
clearance), not at the two defaults.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import math
import os
import sys
from typing import Any, Sequence, TextIO

from matplotlib.figure import Figure
import numpy as np

from .compare import Builder, Case, run_comparison, system_builder
from .metrics import format_value, Metrics, summarise, Summary
from .scenarios import Scenario, SCENARIOS
from ..app.params import default_params_file
from ..app.params_file import load_parameters
from ..report.figures import sweep_figure, write_json

__all__ = ['Margin', 'MARGINS', 'SweepPoint', 'Sweep', 'run_sweep']


@dataclass(frozen=True)
class Margin:
    """A controller's margin from the obstacle: the parameter and the values it takes."""

    controller: str  # roster key
    section: str  # the node that declares it, or '/**' for a shared parameter
    name: str  # its ROS name
    values: tuple[float, ...]


#: The swept margins: the DFL's detour (never inside r_o (1 + eps), 0.03 m here) and the
#: NMPC's relative back-off eps of (19) (r_o eps = 0.03 m at the default 0.1).
MARGINS = (Margin('dfl', 'dfl_controller', 'detour_d1', (0.03, 0.05, 0.08, 0.12, 0.2, 0.3)),
           Margin('nmpc', '/**', 'obstacles.default_epsilon', (0.1, 0.2, 0.35, 0.5, 0.7, 1.0)))


@dataclass
class SweepPoint:
    """One value of one margin: the runs of every seed."""

    margin: Margin
    value: float
    metrics: list[Metrics]

    @property
    def summary(self) -> dict[str, Summary]:
        """Return the mean and 95 % interval of every figure over the seeds."""
        return summarise(self.metrics)


@dataclass
class Sweep:
    """Every point of every margin, on one scenario and one estimator."""

    scenario: Scenario
    estimator: str
    seeds: tuple[int, ...]
    duration: float
    points: list[SweepPoint]

    def curve(self, controller: str) -> tuple[np.ndarray, np.ndarray]:
        """Return one controller's (min clearance, path RMS) means, by clearance."""
        rows = sorted((p.summary['min_clearance_m'].mean, p.summary['path_rms_m'].mean)
                      for p in self.points if p.margin.controller == controller)
        pairs = np.array(rows, dtype=float).reshape(-1, 2)
        return pairs[:, 0], pairs[:, 1]

    def at_clearance(self, controller: str, clearance: float) -> float:
        """Return the controller's path RMS at ``clearance``, interpolated (NaN outside)."""
        x, y = self.curve(controller)
        if not len(x) or not x[0] <= clearance <= x[-1]:
            return math.nan
        return float(np.interp(clearance, x, y))

    def readings(self) -> list[str]:
        """Return, at each default margin's clearance, every controller's path RMS there."""
        controllers = list(dict.fromkeys(p.margin.controller for p in self.points))
        lines = []
        for p in self.points:
            if p.value != _default(p.margin):
                continue
            c = p.summary['min_clearance_m'].mean
            rms = ', '.join(f'{k.upper()} {self.at_clearance(k, c):.4f} m' for k in controllers)
            lines.append(f'at the clearance of the {p.margin.controller.upper()} default '
                         f'({p.margin.name} = {p.value:g}: {c:.3f} m), path RMS: {rms}')
        return lines

    def markdown(self) -> str:
        """Return the sweep as a table and the equal-clearance readings."""
        columns = ('min_clearance_m', 'path_rms_m', 'path_rms_all_m', 'free_space_rms_m',
                   'collisions', 'stalled')
        lines = [f'### {self.scenario.name}: path error against clearance, {self.estimator} '
                 f'estimator, {len(self.seeds)} seeds, {self.duration:g} s, mean ± 95 % '
                 'interval', '',
                 '| controller | margin | min clearance [m] | path RMS [m] | path RMS from '
                 't = 0 [m] | free-space RMS [m] | collisions | stalled |',
                 '|' + '---|' * 8]
        for p in self.points:
            s = p.summary
            cells = [format_value(c, s[c]) for c in columns]
            lines.append(f'| {p.margin.controller.upper()} | {p.margin.name} = {p.value:g} | '
                         + ' | '.join(cells) + ' |')
        return '\n'.join(lines + [''] + [f'- {r}' for r in self.readings()])

    def figure(self) -> Figure:
        """Return path RMS against min clearance, one curve per controller."""
        curves: dict[str, list] = {}
        for p in self.points:
            s = p.summary
            curves.setdefault(p.margin.controller.upper(), []).append(
                (s['min_clearance_m'], s['path_rms_m'], f'{p.value:g}'))
        return sweep_figure(curves, f'{self.scenario.name}: path error against clearance '
                            f'({len(self.seeds)} seeds)')

    def write(self, out_dir: str | os.PathLike[str]) -> None:
        """Write ``sweep.json``, ``sweep.md`` and ``sweep.png`` into ``out_dir``."""
        os.makedirs(out_dir, exist_ok=True)
        write_json(os.path.join(out_dir, 'sweep.json'), self.to_dict())
        with open(os.path.join(out_dir, 'sweep.md'), 'w') as f:
            f.write(self.markdown() + '\n\n![path error against clearance](sweep.png)\n')
        self.figure().savefig(os.path.join(out_dir, 'sweep.png'), dpi=110)

    def to_dict(self) -> dict[str, Any]:
        """Return the points as JSON-ready values."""
        return {'scenario': self.scenario.name, 'estimator': self.estimator,
                'seeds': list(self.seeds), 'duration_s': self.duration,
                'points': [{'controller': p.margin.controller, 'parameter': p.margin.name,
                            'value': p.value,
                            'summary': {k: v.to_dict() for k, v in p.summary.items()},
                            'runs': [m.to_dict() for m in p.metrics]} for p in self.points],
                'readings': self.readings()}


@functools.lru_cache(maxsize=None)
def _default(margin: Margin) -> float:
    """Return the margin's shipped value (``config/p3at.yaml``)."""
    node = 'p3at_plant' if margin.section == '/**' else margin.section
    return float(load_parameters([default_params_file()], node)[margin.name])


def run_sweep(scenario: str | Scenario = 'paper', seeds: int = 3, *, estimator: str = 'ekf',
              margins: Sequence[Margin] = MARGINS, duration: float | None = None,
              first_seed: int = 1, workers: int = 2, builder: Builder = system_builder,
              paths: Sequence[str | os.PathLike[str]] | None = None,
              progress: TextIO | None = sys.stderr) -> Sweep:
    """
    Run every value of every margin on the same seeds (common random numbers).

    The arguments are :func:`~.compare.run_comparison`'s; ``estimator`` runs every case.
    """
    base = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    points = []
    for margin in margins:
        for value in margin.values:
            case = Case(f'{estimator.upper()}-{margin.controller.upper()}', estimator,
                        margin.controller, {margin.section: {margin.name: value}})
            result = run_comparison(base, seeds, cases=[case], builder=builder,
                                    paths=paths, duration=duration, first_seed=first_seed,
                                    workers=workers, progress=progress)
            points.append(SweepPoint(margin, value, result.metrics[case.label]))
    return Sweep(base, estimator, tuple(range(first_seed, first_seed + seeds)),
                 base.duration if duration is None else duration, points)

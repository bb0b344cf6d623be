"""
The paper's four cases and the hybrid it proposes, with each estimator: ``p3at compare``.

EKF-DFL, MHE-DFL, MHE-NMPC, EKF-NMPC, and EKF-HYBRID, MHE-HYBRID (DFL in free space, NMPC
near obstacles) over seeds.

A scenario of the ``estimation`` kind (:data:`~.scenarios.HARD_ESTIMATION`) runs
:data:`ESTIMATION_CASES` instead: the EKF, the real-time MHE and the converged MHE behind
the NMPC; a case may carry parameter overrides of its own (the converged MHE's solver).

Every case runs the in-process system (:mod:`p3at_nmpc.app.system`: the nodes' very loops
with the transport model between them) of a named :class:`~.scenarios.Scenario` for each
seed, with common random numbers: a seed is the plant's seed, so
the same seed gives every case the same actuator and sensor noise draws (the true paths then
differ only through the controls).  Runs are spread over worker processes; the figures of each
case are reduced to :class:`~p3at_nmpc.evaluation.metrics.Metrics` in the worker, and the
mean with its 95 % confidence interval over seeds is reported per case.

Paired differences.  A case's interval over seeds holds the noise's spread, which is common
to the cases of a seed; the difference of two cases seed by seed (common random numbers)
does not.  So every comparison also gives, for each pair of cases that differ in one part
(the estimator or the controller: :func:`default_pairs`), the per-seed difference ``b - a``
of each figure of :data:`PAIRED_COLUMNS` with its 95 % interval (t), and says ``no
difference`` when the interval holds zero (:class:`Paired`).  The NEES of each case is
tested against its chi-square bounds (:mod:`.nees`).

A scenario is data: a name, a description and parameter overrides keyed by node name
(``'/**'`` for the shared parameters every node reads, ``'p3at_sim'`` for the transport model)
over the parameter file, normally ``config/p3at.yaml``.  An override must name a parameter
its node declares (:func:`p3at_nmpc.app.params.node_specs`), so that a renamed parameter
fails loudly instead of leaving a scenario silently at its defaults.

The system is built by a *builder*, by default :func:`system_builder` (what ``p3at launch``
would start, from the nodes' parameter values); the cases and the builder are arguments, so
that other combinations or stand-ins run the same way.
"""

from __future__ import annotations

import argparse
from concurrent.futures import as_completed, ProcessPoolExecutor
import dataclasses
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Mapping, Sequence, TextIO

from .metrics import (column_label, compute_metrics, DEFAULT_COLUMNS, format_value, interval,
                      markdown_table, Metrics, summarise, Summary, World)
from .nees import nees_test, NeesTest
from .run_log import SimResult
from .scenarios import Scenario, SCENARIOS
from ..app.output import output_dir
from ..app.params import default_params_file, node_specs
from ..app.params_file import load_parameters
from ..app.system import check_values, PLANT, system_nodes
from ..config import ConfigError, from_values, param_specs, SharedConfig
from ..loop.simulation import Simulation
from ..report.figures import comparison_figure, write_json, write_report

__all__ = ['Case', 'PAPER_CASES', 'HYBRID_CASES', 'ESTIMATION_CASES', 'CASES', 'Scenario',
           'SCENARIOS', 'node_values', 'system_builder',
           'Comparison', 'Paired', 'with_case', 'paired', 'default_pairs', 'PAIRED_COLUMNS',
           'run_comparison', 'write_comparison', 'Progress', 'add_arguments', 'run']

_SHARED_NAMES = frozenset(s.ros_name for s in param_specs(SharedConfig))


@dataclass(frozen=True)
class Case:
    """One combination: a label, an estimator and a controller name, and its own parameters."""

    label: str
    estimator: str
    controller: str
    #: Parameter overrides of this case alone, keyed by node, applied after the scenario's.
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, hash=False)


#: The paper's four cases, in its order (section IV.B).
PAPER_CASES = (Case('EKF-DFL', 'ekf', 'dfl'), Case('MHE-DFL', 'mhe', 'dfl'),
               Case('MHE-NMPC', 'mhe', 'nmpc'), Case('EKF-NMPC', 'ekf', 'nmpc'))
#: The hybrid of the paper's conclusion (:mod:`p3at_nmpc.control.hybrid`) with each estimator.
HYBRID_CASES = (Case('EKF-HYBRID', 'ekf', 'hybrid'), Case('MHE-HYBRID', 'mhe', 'hybrid'))

#: The estimators of a hard-estimation scenario behind the NMPC: the EKF, the real-time MHE
#: and the MHE solved to convergence at every sample (ipopt).
ESTIMATION_CASES = (Case('EKF-NMPC', 'ekf', 'nmpc'), Case('MHE-NMPC', 'mhe', 'nmpc'),
                    Case('MHE(ipopt)-NMPC', 'mhe', 'nmpc',
                         {'mhe_estimator': {'solver': 'ipopt'}}))

#: The cases of each kind of scenario (:attr:`Scenario.kind`): the paper's four and the
#: hybrid with each estimator (six), or the estimators behind the NMPC.
CASES = {'paper': PAPER_CASES + HYBRID_CASES, 'estimation': ESTIMATION_CASES}


#: The figures whose per-seed differences every comparison gives.
PAIRED_COLUMNS = ('tracking_rms_m', 'path_rms_m', 'min_clearance_m', 'path_rms_all_m',
                  'localisation_position_mm', 'localisation_position_all_mm', 'nees_mean')


@dataclass(frozen=True)
class Paired:
    """The per-seed differences ``b - a`` of one figure: mean and 95 % interval (t)."""

    difference: Summary

    @property
    def verdict(self) -> str:
        """Return ``no difference`` (the interval holds 0), ``b higher`` or ``b lower``."""
        d = self.difference
        if not math.isfinite(d.half_width):
            return 'n/a'
        if d.low <= 0.0 <= d.high:
            return 'no difference'
        return 'b higher' if d.low > 0.0 else 'b lower'


def paired(a: Sequence[Metrics], b: Sequence[Metrics], figure: str,
           confidence: float = 0.95) -> Paired:
    """Return the differences ``b - a`` of ``figure`` over the seeds the runs share in order."""
    values = [float(getattr(y, figure)) - float(getattr(x, figure)) for x, y in zip(a, b)]
    return Paired(interval(values, confidence))


def default_pairs(cases: Sequence[Case]) -> list[tuple[str, str]]:
    """
    Return every pair of cases (in their order) that differ in one part only.

    The parts are the estimation (the estimator with the case's own overrides) and the
    controller.
    """
    def parts(c: Case) -> tuple:
        return (c.estimator, dict(c.overrides)), c.controller
    return [(a.label, b.label) for i, a in enumerate(cases) for b in cases[i + 1:]
            if sum(x != y for x, y in zip(parts(a), parts(b))) == 1]


def node_values(scenario: Scenario, paths: Sequence[str | os.PathLike[str]],
                nodes: Sequence[str], seed: int) -> dict[str, dict[str, Any]]:
    """
    Return each node's parameter values under ``scenario`` with the plant seed ``seed``.

    The overrides are applied after the files (an empty list then means none, as
    docs/design.md, section 5 reads it).  Raises :class:`ConfigError` for an override that
    names no shared parameter (``'/**'``) or no parameter of its node.
    """
    for section, overrides in scenario.overrides.items():
        known = _SHARED_NAMES if section == '/**' else node_specs(section)
        for name in overrides:
            if name not in known:
                raise ConfigError(f"scenario '{scenario.name}': {section} has no parameter "
                                  f"'{name}'")
    out = {}
    for node in nodes:
        values = load_parameters(paths, node)
        values.update(scenario.overrides.get('/**', {}))
        values.update(scenario.overrides.get(node, {}))
        values['seed'] = seed
        out[node] = values
    return out


def with_case(scenario: Scenario, case: Case) -> Scenario:
    """Return ``scenario`` with the case's own overrides after its own."""
    if not case.overrides:
        return scenario
    merged = {node: dict(values) for node, values in scenario.overrides.items()}
    for node, values in case.overrides.items():
        merged.setdefault(node, {}).update(values)
    return dataclasses.replace(scenario, overrides=merged)


Builder = Callable[[Case, Mapping[str, Mapping[str, Any]], float], Simulation]


def system_builder(case: Case, values: Mapping[str, Mapping[str, Any]],
                   duration: float) -> Simulation:
    """Build the case's system as ``p3at launch`` would start it (:mod:`p3at_nmpc.app.system`)."""
    from ..app.system import simulation  # imported here so that stand-ins need none
    return simulation(case.estimator, case.controller, values, duration)


@dataclass(frozen=True)
class _Task:
    """One case on one seed, as sent to a worker process."""

    index: int
    case: Case
    seed: int
    scenario: Scenario
    paths: tuple[str, ...]
    duration: float
    transient: float
    builder: Builder
    keep_run: bool


def _run_task(task: _Task) -> tuple[int, int, Metrics, SimResult | None]:
    try:
        values = node_values(with_case(task.scenario, task.case), task.paths,
                             system_nodes(task.case.estimator, task.case.controller), task.seed)
        sim = task.builder(task.case, values, task.duration)
        shared = sim.shared
        run = sim.run()
    except Exception as err:
        err.add_note(f'in case {task.case.label}, seed {task.seed}')
        raise
    metrics = compute_metrics(run, World.from_config(shared), transient=task.transient)
    return task.index, task.seed, metrics, run if task.keep_run else None


class Progress:
    """A one-line progress bar on a text stream (stderr), redrawn in place."""

    def __init__(self, total: int, label: str, stream: TextIO | None = sys.stderr,
                 width: int = 30) -> None:
        """Count ``total`` runs under ``label``; a None stream draws nothing."""
        self.total, self.label, self.stream, self.width = total, label, stream, width
        self.done = 0
        self.start = time.monotonic()

    def advance(self) -> None:
        """Count one more finished run and redraw."""
        self.done += 1
        if self.stream is None:
            return
        filled = self.width * self.done // max(self.total, 1)
        elapsed = time.monotonic() - self.start
        left = elapsed / self.done * (self.total - self.done)
        self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (self.width - filled)}] '
                          f'{self.done}/{self.total} runs, {elapsed:.0f} s, ~{left:.0f} s left')
        if self.done == self.total:
            self.stream.write('\n')
        self.stream.flush()


@dataclass
class Comparison:
    """The cases' metrics over seeds, and the first seed's run of each case for figures."""

    scenario: Scenario
    cases: tuple[Case, ...]
    seeds: tuple[int, ...]
    duration: float
    metrics: dict[str, list[Metrics]]  # case label -> one per seed, in seed order
    runs: dict[str, SimResult]  # case label -> the run of the first seed
    world: World

    def summaries(self) -> dict[str, dict[str, Summary]]:
        """Return the mean and 95 % interval of every figure, per case."""
        return {label: summarise(runs) for label, runs in self.metrics.items()}

    def markdown(self, columns: Sequence[str] = DEFAULT_COLUMNS) -> str:
        """Return the table of means with 95 % intervals, one row per case."""
        title = (f'{self.scenario.name}: {self.scenario.description}; {len(self.seeds)} seeds, '
                 f'{self.duration:g} s, mean ± 95 % interval')
        return markdown_table(self.summaries(), columns, title=title, key='case')

    def paired(self, pairs: Sequence[tuple[str, str]] | None = None,
               columns: Sequence[str] = PAIRED_COLUMNS
               ) -> dict[tuple[str, str], dict[str, Paired]]:
        """Return the per-seed differences of ``pairs`` (default: :func:`default_pairs`)."""
        pairs = default_pairs(self.cases) if pairs is None else pairs
        return {(a, b): {c: paired(self.metrics[a], self.metrics[b], c) for c in columns}
                for a, b in pairs}

    def nees(self) -> dict[str, NeesTest]:
        """Return each case's NEES tested against its chi-square bounds (:mod:`.nees`)."""
        return {label: nees_test([m.nees_mean for m in runs], [m.nees_effective for m in runs],
                                 [m.nees_samples for m in runs])
                for label, runs in self.metrics.items()}

    def paired_markdown(self, pairs: Sequence[tuple[str, str]] | None = None,
                        columns: Sequence[str] = PAIRED_COLUMNS) -> str:
        """Return the table of per-seed differences, one row per pair ``b - a``."""
        labels = [column_label(c) for c in columns]
        lines = [f'### paired differences b - a over {len(self.seeds)} seeds (common random '
                 'numbers), mean ± 95 % interval', '',
                 '| b - a | ' + ' | '.join(labels) + ' |', '|' + '---|' * (len(columns) + 1)]
        for (a, b), figures in self.paired(pairs, columns).items():
            cells = [_paired_cell(c, figures[c]) for c in columns]
            lines.append(f'| {b} - {a} | ' + ' | '.join(cells) + ' |')
        return '\n'.join(lines)

    def report(self) -> str:
        """Return the case table, the paired differences and the NEES tests, in Markdown."""
        nees = '\n'.join(f'- {label}: {test.describe()}' for label, test in self.nees().items())
        return (f'{self.markdown()}\n\n{self.paired_markdown()}\n\n'
                f'### NEES against its chi-square bounds (95 %)\n\n{nees}')

    def to_dict(self) -> dict[str, Any]:
        """Return everything as JSON-ready values (summaries and the per-seed figures)."""
        summaries = self.summaries()
        nees = self.nees()
        return {
            'scenario': self.scenario.name, 'description': self.scenario.description,
            'overrides': {k: dict(v) for k, v in self.scenario.overrides.items()},
            'duration_s': self.duration, 'seeds': list(self.seeds),
            'cases': [{'label': c.label, 'estimator': c.estimator, 'controller': c.controller,
                       'summary': {k: s.to_dict() for k, s in summaries[c.label].items()},
                       'runs': [m.to_dict() for m in self.metrics[c.label]],
                       'nees_test': nees[c.label].to_dict()}
                      for c in self.cases],
            'paired': [{'a': a, 'b': b,
                        'figures': {k: {**p.difference.to_dict(), 'verdict': p.verdict}
                                    for k, p in figures.items()}}
                       for (a, b), figures in self.paired().items()]}


def _paired_cell(name: str, p: Paired) -> str:
    """Return a difference as ``mean ± half (verdict)``, to the interval's two digits."""
    return f'{format_value(name, p.difference)} ({p.verdict})'


def checked(scenario: str | Scenario, paths: Sequence[str | os.PathLike[str]],
            cases: Sequence[Case] | None = None) -> Scenario:
    """
    Return the scenario, once every case's parameters are valid (ConfigError: one line).

    So that a bad file or value is refused before the first of many runs starts.  The cases
    default to those of the scenario's kind (:data:`CASES`).
    """
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise ConfigError(f"unknown scenario '{scenario}': allowed "
                              f'{", ".join(SCENARIOS)}')
        scenario = SCENARIOS[scenario]
    for case in CASES[scenario.kind] if cases is None else cases:
        check_values(node_values(with_case(scenario, case), paths,
                                 system_nodes(case.estimator, case.controller), 1))
    return scenario


def run_comparison(scenario: str | Scenario = 'paper', seeds: int = 20, *,
                   cases: Sequence[Case] | None = None, builder: Builder = system_builder,
                   paths: Sequence[str | os.PathLike[str]] | None = None,
                   duration: float | None = None, first_seed: int = 1, workers: int = 2,
                   transient: float = 10.0,
                   progress: TextIO | None = sys.stderr) -> Comparison:
    """
    Run every case of ``cases`` on seeds ``first_seed .. first_seed + seeds - 1``.

    ``scenario`` is a name of :data:`SCENARIOS` or a :class:`Scenario`; ``cases`` default to
    those of its kind (:data:`CASES`); ``paths`` the parameter
    files (default ``config/p3at.yaml``); ``duration`` overrides the scenario's.
    ``workers`` processes run in parallel (1: in this process).  ``builder`` must be picklable
    (a module-level function) when ``workers`` > 1.
    """
    files = tuple(os.fspath(p) for p in (paths or (default_params_file(),)))
    scenario = checked(scenario, files, cases)
    cases = CASES[scenario.kind] if cases is None else tuple(cases)
    duration = scenario.duration if duration is None else duration
    seed_list = tuple(range(first_seed, first_seed + seeds))
    tasks = [_Task(i, case, seed, scenario, files, duration, transient, builder,
                   seed == seed_list[0])
             for i, case in enumerate(cases) for seed in seed_list]
    bar = Progress(len(tasks), f'compare {scenario.name}', progress)
    results = []
    if workers <= 1:
        for task in tasks:
            results.append(_run_task(task))
            bar.advance()
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run_task, task) for task in tasks]
            try:
                for future in as_completed(futures):
                    results.append(future.result())
                    bar.advance()
            except BaseException:
                pool.shutdown(cancel_futures=True)
                raise
    metrics: dict[str, list[Metrics]] = {case.label: [] for case in cases}
    runs = {}
    for index, seed, m, run in sorted(results, key=lambda r: (r[0], r[1])):
        metrics[cases[index].label].append(m)
        if run is not None:
            runs[cases[index].label] = run
    shared = from_values(SharedConfig, node_values(scenario, files, (PLANT,),
                                                   first_seed)[PLANT])
    return Comparison(scenario, tuple(cases), seed_list, duration, metrics, runs,
                      World.from_config(shared))


def write_comparison(comparison: Comparison, out_dir: str | os.PathLike[str]) -> None:
    """
    Write ``compare.json``, ``compare.md`` and ``trajectories.png`` into ``out_dir``.

    Each case's first-seed run also gets a full report in ``out_dir/cases/<label>/``.
    """
    os.makedirs(out_dir, exist_ok=True)
    write_json(os.path.join(out_dir, 'compare.json'), comparison.to_dict())
    with open(os.path.join(out_dir, 'compare.md'), 'w') as f:
        f.write(comparison.report() + '\n\n![trajectories](trajectories.png)\n')
    seed = comparison.seeds[0]
    comparison_figure(comparison.runs, comparison.world,
                      f'{comparison.scenario.name}, seed {seed}').savefig(
        os.path.join(out_dir, 'trajectories.png'), dpi=110)
    for label, run in comparison.runs.items():
        write_report(run, os.path.join(out_dir, 'cases', label), f'{label}, seed {seed}',
                     comparison.world)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``p3at compare`` (docs/design.md, section 3)."""
    parser.add_argument('--scenario', choices=tuple(SCENARIOS), default='paper',
                        help='; '.join(f'{s.name}: {s.description}' for s in SCENARIOS.values()))
    parser.add_argument('--seeds', type=int, default=20, help='noise seeds per case')
    parser.add_argument('--first-seed', type=int, default=1)
    parser.add_argument('--duration', type=float, default=None,
                        help='simulated seconds per run (default: that of the scenario)')
    parser.add_argument('--workers', type=int, default=2, help='parallel processes')
    parser.add_argument('--params', type=Path, default=None,
                        help='parameter file (default: the package config/p3at.yaml)')
    parser.add_argument('--out', type=Path, default=Path('out/compare'))
    parser.add_argument('--sweep', action='store_true',
                        help='instead of the four cases: each controller at several margins '
                        '(detour_d1, eps), path error against minimum clearance '
                        '(p3at_nmpc.evaluation.sweep)')


def run(args: argparse.Namespace) -> int:
    """Run the scenario's cases, print the tables and write the figures and files to ``--out``."""
    paths = [args.params] if args.params else [default_params_file()]
    try:
        checked(args.scenario, paths)
        out = output_dir(args.out)
        if args.sweep:
            from .sweep import run_sweep  # it builds on this module
            sweep = run_sweep(args.scenario, args.seeds, duration=args.duration,
                              first_seed=args.first_seed, workers=args.workers, paths=paths)
            sweep.write(out)
            print(sweep.markdown())
            print(f'\np3at compare --sweep: sweep.json, sweep.md and sweep.png in {args.out}')
            return 0
        comparison = run_comparison(args.scenario, args.seeds, paths=paths,
                                    duration=args.duration, first_seed=args.first_seed,
                                    workers=args.workers)
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    write_comparison(comparison, out)
    print(comparison.report())
    print(f'\np3at compare: compare.json, compare.md and figures in {args.out}')
    return 0

"""
Tracking, localisation, clearance and timing figures of one closed-loop run, and over seeds.

:func:`compute_metrics` reduces a :class:`~p3at_nmpc.evaluation.run_log.SimResult` (from the
in-process simulation or rebuilt from a bag) to a :class:`Metrics` record; :func:`summarise`
gives the mean and a 95 % confidence interval (t distribution) of each figure over seeds;
:func:`markdown_table` renders either.  The definitions follow the paper's evaluation and
the reproduction of the paper (``docs/background.md``):

- *tracking*: distance from the true position to the reference position at the same time,
  over the samples at or after ``transient`` seconds;
- *path*: distance from the true position to the nominal reference path (the polyline of the
  run's reference positions; its chords at dt = 0.1 s lie within 0.2 mm of a 2 m circle), the
  only like-for-like measure between NMPC and DFL, since DFL tracks its own detour;
- *free space*: tracking over the samples whose reference position is farther than
  ``free_space_margin`` from every obstacle surface (the same samples for every controller);
- *localisation*: the estimate's error ``x_hat - x_true`` after the transient; NEES
  ``e^T P^-1 e`` over the samples whose covariance is positive definite (3 when consistent),
  with its effective number of independent samples (:mod:`.nees`, for the chi-square test);
- *from t = 0*: tracking, path and localisation RMS over the whole run, the transient from
  the initial offset included (``*_all``), beside the figures after it;
- *clearance* and *collisions*: over the whole run, transient included;
- *compute time*: the controller's compute time over every control step of the run
  (:attr:`~p3at_nmpc.evaluation.run_log.SimResult.step_time`); a run without them (a bag
  recorded before ``controller/compute_time``) falls back to the samples that report one
  (the 1 Hz diagnostics); a deadline miss is a step longer than dt;
- *fallback steps*: the samples on which the controller followed its shifted previous plan
  (a nonzero ``fallback_steps`` counter), among the samples that report it;
- *stalled*: after the transient, the true speed (displacement per sample) stays below
  ``stall_fraction`` of the reference speed ``|vr|`` for more than ``stall_time`` seconds in a
  row while the reference moves; a converged NMPC with a short horizon brakes to v = 0 in front
  of an obstacle and turns in place, which this detects.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Mapping, Sequence

import numpy as np
from scipy import stats

from .nees import effective_samples
from .run_log import SimResult
from .timing import timing_stats
from ..config import SharedConfig
from ..obstacles import clearance, Obstacle, obstacles_from_config

__all__ = ['World', 'Metrics', 'Summary', 'compute_metrics', 'interval', 'path_distance',
           'summarise', 'markdown_table', 'column_label', 'format_value', 'DEFAULT_COLUMNS',
           'ALL_COLUMNS']


@dataclass(frozen=True)
class World:
    """
    What a run's figures draw and its metrics need: the obstacles and the landmarks.

    A moving obstacle is listed where it stands at time ``at`` [s] of the run's clock (a
    sample's time there is ``run.start + run.t``) and moves on at its velocity.  ``perceived``
    is what a controller found in its scans, ``(time, obstacles)`` as it changed, for the
    figures to draw against the true obstacles (empty: nothing was perceived, or unknown).
    """

    obstacles: tuple[Obstacle, ...] = ()
    landmarks: tuple[tuple[float, float], ...] = ()
    at: float = 0.0
    perceived: tuple[tuple[float, tuple[Obstacle, ...]], ...] = ()

    def obstacles_at(self, t: float) -> tuple[Obstacle, ...]:
        """Return the obstacles where they are at time ``t`` [s] of the run's clock."""
        return tuple(o.moved(t - self.at) for o in self.obstacles)

    @classmethod
    def from_config(cls, shared: SharedConfig) -> 'World':
        """Return the world that ``shared`` describes."""
        return cls(obstacles_from_config(shared),
                   tuple(zip(shared.landmarks_x, shared.landmarks_y)))


def _metric(label: str, digits: int = 4) -> Any:
    """Declare a :class:`Metrics` field with its table header (units in brackets)."""
    return dataclasses.field(metadata={'label': label, 'digits': digits})


@dataclass(frozen=True)
class Metrics:
    """The figures of one run (NaN where a figure has no samples, inf where no obstacle)."""

    duration_s: float = _metric('duration [s]')
    samples: int = _metric('samples')
    tracking_rms_m: float = _metric('tracking RMS [m]')
    tracking_max_m: float = _metric('tracking max [m]')
    path_rms_m: float = _metric('path RMS [m]')
    free_space_rms_m: float = _metric('free-space RMS [m]')
    localisation_x_mm: float = _metric('loc. RMS x [mm]', 3)
    localisation_y_mm: float = _metric('loc. RMS y [mm]', 3)
    localisation_position_mm: float = _metric('loc. RMS position [mm]', 3)
    localisation_theta_mrad: float = _metric('loc. RMS theta [mrad]', 3)
    nees_mean: float = _metric('NEES', 3)
    nees_samples: int = _metric('NEES samples')
    nees_effective: float = _metric('NEES effective samples', 4)
    tracking_rms_all_m: float = _metric('tracking RMS from t = 0 [m]')
    path_rms_all_m: float = _metric('path RMS from t = 0 [m]')
    localisation_position_all_mm: float = _metric('loc. RMS position from t = 0 [mm]', 3)
    min_clearance_m: float = _metric('min clearance [m]', 3)
    collisions: int = _metric('collisions')
    compute_mean_ms: float = _metric('compute mean [ms]', 3)
    compute_p99_ms: float = _metric('compute p99 [ms]', 3)
    compute_max_ms: float = _metric('compute max [ms]', 3)
    compute_samples: int = _metric('compute samples')
    deadline_misses: int = _metric('deadline misses')
    update_mean_ms: float = _metric('estimator mean [ms]', 3)
    update_max_ms: float = _metric('estimator max [ms]', 3)
    max_slack: float = _metric('max slack', 3)
    fallback_steps: int = _metric('fallback steps')
    longest_stall_s: float = _metric('longest stall [s]', 3)
    stalled: bool = _metric('stalled')

    def to_dict(self) -> dict[str, Any]:
        """Return the figures as JSON-ready values (None for NaN and inf)."""
        return {name: _json_value(value) for name, value in dataclasses.asdict(self).items()}


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


#: The columns of the paper-reference tables, in order: the minimum clearance beside the
#: path RMS (a wider detour costs path error), the figures from t = 0 beside those after the
#: transient.
DEFAULT_COLUMNS = ('tracking_rms_m', 'path_rms_m', 'min_clearance_m', 'path_rms_all_m',
                   'free_space_rms_m', 'localisation_position_mm',
                   'localisation_position_all_mm', 'localisation_theta_mrad', 'nees_mean',
                   'collisions', 'compute_mean_ms', 'compute_max_ms', 'stalled')


#: Every figure, in the order of :class:`Metrics`.
ALL_COLUMNS = tuple(f.name for f in dataclasses.fields(Metrics))


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else math.nan


def path_distance(points: np.ndarray, path: np.ndarray, chunk: int = 128) -> np.ndarray:
    """
    Distance [m] from each point (K, 2) to the polyline ``path`` (M, 2).

    Exact point-to-segment distances; repeated and non-finite path points are dropped.  A
    path of one point gives the distance to that point; an empty path gives NaN.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    path = path[np.all(np.isfinite(path), axis=1)]
    if len(path) > 1:
        path = path[np.concatenate([[True], np.any(np.diff(path, axis=0) != 0.0, axis=1)])]
    if len(path) == 0:
        return np.full(len(points), math.nan)
    if len(path) == 1:
        return np.hypot(*(points - path[0]).T)
    a, d = path[:-1], np.diff(path, axis=0)
    length2 = np.sum(d * d, axis=1)
    out = np.empty(len(points))
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk, None, :] - a  # (chunk, M - 1, 2)
        s = np.clip(np.sum(p * d, axis=2) / length2, 0.0, 1.0)
        gap = p - s[..., None] * d
        out[start:start + chunk] = np.sqrt(np.min(np.sum(gap * gap, axis=2), axis=1))
    return out


def _nees(error: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Return ``e^T P^-1 e`` of the samples whose P is finite and positive definite."""
    finite = np.all(np.isfinite(P), axis=(1, 2)) & np.all(np.isfinite(error), axis=1)
    error, P = error[finite], P[finite]
    if not len(P):
        return np.zeros(0)
    eig = np.linalg.eigvalsh(0.5 * (P + np.swapaxes(P, 1, 2)))
    good = eig[:, 0] > 1e-12 * np.maximum(eig[:, -1], 1e-300)
    e, P = error[good], P[good]
    return np.einsum('ki,ki->k', e, np.linalg.solve(P, e[..., None])[..., 0])


def _longest_stall(run: SimResult, after: np.ndarray, fraction: float) -> float:
    """Longest time [s] after the transient with the true speed below ``fraction`` |vr|."""
    if len(run.t) < 2:
        return 0.0
    dt = np.diff(run.t)
    speed = np.hypot(*np.diff(run.x_true[:, :2], axis=0).T) / dt
    vr = np.abs(run.reference[:-1, 3])
    slow = after[:-1] & (vr > 1e-6) & (speed < fraction * vr)
    longest = current = 0.0
    for is_slow, step in zip(slow, dt):
        current = current + step if is_slow else 0.0
        longest = max(longest, current)
    return float(longest)


def compute_metrics(run: SimResult, world: World = World(), *, transient: float = 10.0,
                    free_space_margin: float = 1.0, stall_fraction: float = 0.1,
                    stall_time: float = 5.0, dt: float | None = None) -> Metrics:
    """
    Compute the :class:`Metrics` of ``run`` in ``world`` (see the module text for each).

    ``dt`` is the deadline for the solve time; by default the median sample spacing.
    """
    t = np.asarray(run.t, dtype=float)
    spacing = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    deadline = dt if dt is not None else (spacing or math.inf)
    after = run.after(transient)
    tracking = run.tracking_error()
    tracked = after & np.isfinite(tracking)
    ref_xy = run.reference[:, :2]
    since = run.start + t - world.at  # where each moving obstacle is at each sample
    free = tracked & (clearance(ref_xy, world.obstacles, since) > free_space_margin)
    loc = run.localisation_error()
    finite = np.all(np.isfinite(loc), axis=1)
    estimated = after & finite
    nees = _nees(loc[estimated], run.P[estimated])
    loc_all = loc[finite]
    loc = loc[estimated]
    everywhere = np.isfinite(tracking)
    solve = run.step_time if run.step_time.size else run.solve_time
    solve = solve[np.isfinite(solve)]
    timing = timing_stats(solve)
    update = timing_stats(run.update_time[np.isfinite(run.update_time)])
    slack = run.max_slack[np.isfinite(run.max_slack)]
    gaps = run.clearance[~np.isnan(run.clearance)]
    stall = _longest_stall(run, after, stall_fraction)
    return Metrics(
        duration_s=len(t) * spacing,
        samples=len(t),
        tracking_rms_m=_rms(tracking[tracked]),
        tracking_max_m=float(tracking[tracked].max()) if tracked.any() else math.nan,
        path_rms_m=_rms(path_distance(run.x_true[after, :2], ref_xy)),
        free_space_rms_m=_rms(tracking[free]),
        localisation_x_mm=1e3 * _rms(loc[:, 0]),
        localisation_y_mm=1e3 * _rms(loc[:, 1]),
        localisation_position_mm=1e3 * _rms(np.hypot(loc[:, 0], loc[:, 1])),
        localisation_theta_mrad=1e3 * _rms(loc[:, 2]),
        nees_mean=float(nees.mean()) if nees.size else math.nan,
        nees_samples=int(nees.size),
        nees_effective=effective_samples(nees),
        tracking_rms_all_m=_rms(tracking[everywhere]),
        path_rms_all_m=_rms(path_distance(run.x_true[:, :2], ref_xy)),
        localisation_position_all_mm=1e3 * _rms(np.hypot(loc_all[:, 0], loc_all[:, 1])),
        min_clearance_m=float(gaps.min()) if gaps.size else math.inf,
        collisions=int(run.collisions),
        compute_mean_ms=timing['mean_ms'],
        compute_p99_ms=timing['p99_ms'],
        compute_max_ms=timing['max_ms'],
        compute_samples=timing['n'],
        deadline_misses=int(np.count_nonzero(solve > deadline)),
        update_mean_ms=update['mean_ms'],
        update_max_ms=update['max_ms'],
        max_slack=float(slack.max()) if slack.size else math.nan,
        fallback_steps=int(np.count_nonzero(run.fallback_steps)),
        longest_stall_s=stall,
        stalled=bool(stall > stall_time),
    )


@dataclass(frozen=True)
class Summary:
    """A figure over seeds: mean and half width of its 95 % confidence interval (t)."""

    mean: float
    half_width: float
    n: int

    @property
    def low(self) -> float:
        """Lower end of the interval."""
        return self.mean - self.half_width

    @property
    def high(self) -> float:
        """Upper end of the interval."""
        return self.mean + self.half_width

    def to_dict(self) -> dict[str, Any]:
        """Return ``mean, half_width, low, high, n`` as JSON-ready values."""
        return {key: _json_value(float(value)) if key != 'n' else value for key, value in
                (('mean', self.mean), ('half_width', self.half_width), ('low', self.low),
                 ('high', self.high), ('n', self.n))}


def summarise(runs: Sequence[Metrics], confidence: float = 0.95) -> dict[str, Summary]:
    """
    Return the mean and confidence interval of every figure over ``runs`` (one per seed).

    NaN values (a figure without samples) are left out and ``n`` counts the rest; a boolean
    figure's mean is the fraction of runs where it holds.  Fewer than two values give a NaN
    half width.
    """
    return {f.name: interval([float(getattr(m, f.name)) for m in runs], confidence)
            for f in dataclasses.fields(Metrics)}


def interval(values: Sequence[float], confidence: float = 0.95) -> Summary:
    """
    Return the mean of ``values`` and the half width of its t-distribution confidence range.

    NaN values are left out; fewer than two give a NaN half width.
    """
    values = np.asarray(values, dtype=float)
    values = values[~np.isnan(values)]
    n = int(values.size)
    mean = float(values.mean()) if n else math.nan
    half = math.nan
    if n > 1:
        spread = float(values.std(ddof=1)) if np.all(np.isfinite(values)) else math.nan
        half = float(stats.t.ppf(0.5 + 0.5 * confidence, n - 1)) * spread / math.sqrt(n)
    return Summary(mean, half, n)


_FIELDS = {f.name: f for f in dataclasses.fields(Metrics)}


def column_label(name: str) -> str:
    """Return the table header of a figure of :class:`Metrics` (units in brackets)."""
    return _FIELDS[name].metadata['label']


def format_value(name: str, value: Any) -> str:
    """Return a figure of :class:`Metrics` (or a :class:`Summary` of it) as a table shows it."""
    return _cell(name, value)


def _cell(name: str, value: Any) -> str:
    f = _FIELDS[name]
    digits = f.metadata['digits']
    if isinstance(value, Summary):
        if f.type in ('bool', bool):
            return f'{round(value.mean * value.n)}/{value.n}'
        half = value.half_width
        if not math.isfinite(half) or half == 0.0 or not math.isfinite(value.mean):
            return _cell(name, value.mean) + ('' if math.isnan(half) else f' ± {half:g}')
        decimals = max(0, 1 - math.floor(math.log10(half)))  # two digits of the interval
        return f'{value.mean:.{decimals}f} ± {half:.{decimals}f}'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return 'n/a' if math.isnan(value) else f'{value:.{digits}g}'
    if value is None:  # a figure of Metrics.to_dict() without samples, or inf
        return 'n/a'
    return str(value)


def markdown_table(rows: Mapping[str, Metrics | Mapping[str, Summary]],
                   columns: Sequence[str] = DEFAULT_COLUMNS, transpose: bool = False,
                   title: str = '', key: str = 'run') -> str:
    """
    Render runs (or per-seed summaries from :func:`summarise`) as a Markdown table.

    One row per entry of ``rows`` and one column per figure in ``columns``; ``transpose``
    swaps them (one row per figure), which reads better for a single run or many figures.
    ``key`` heads the column of the entries' names.
    """
    def value(entry: Metrics | Mapping[str, Summary], name: str) -> Any:
        return entry[name] if isinstance(entry, Mapping) else getattr(entry, name)

    labels = [column_label(name) for name in columns]
    if transpose:
        header = ['figure'] + list(rows)
        body = [[label] + [_cell(name, value(entry, name)) for entry in rows.values()]
                for name, label in zip(columns, labels)]
    else:
        header = [key] + labels
        body = [[key] + [_cell(name, value(entry, name)) for name in columns]
                for key, entry in rows.items()]
    lines = [f'### {title}', ''] if title else []
    lines += ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(cells) + ' |' for cells in body]
    return '\n'.join(lines)

"""
One closed-loop run, as what its nodes said (:class:`RunLog`) and as samples (:class:`SimResult`).

A run over DDS is a bag (:mod:`p3at_nmpc.report.bag_run` reads it into a :class:`RunLog`);
a run of the in-process :class:`~p3at_nmpc.loop.simulation.Simulation` records the same
streams as it goes.  Both become samples by one function, :meth:`RunLog.samples`, so that
the metrics of a simulated run and of a recorded one are computed the same way:

- ``truth``: the plant's samples (time ``t_k``, true pose); sample ``k`` covers
  ``[t_k, t_k+1)`` (the last one ``dt`` long, dt the median spacing);
- ``estimates`` (stamped with their sample), ``commands`` and controller ``steps`` (compute
  time, slack, fallback, status; a bag has them from the 1 Hz diagnostics), estimator
  ``updates`` (update time): the estimate and the
  command of sample ``k`` are held from the latest one before ``t_k+1`` (a zero-order hold
  evaluated at the end of the sample: the estimate of ``t_k`` and the command computed from
  it arrive within the sample when the loop's latency is below dt); a step or an update is
  an event that fills the sample whose interval holds its time, and samples without one keep
  NaN (times, slack), 0 (fallback steps) and '' (status);
- ``modes``: the law of a switching controller (the hybrid: ``dfl``, ``nmpc``) from a time on,
  held like the commands ('' before the first, and for controllers of one law);
- ``references``: the controller's nominal reference at its ticks, interpolated at the
  samples (the controller's timer is not in phase with the plant's samples; holding the
  latest reference would pair a true pose with a reference up to one period older);
- ``compute``: the compute time of every control step (a bag: ``controller/compute_time``),
  kept per step (:attr:`SimResult.step_t`, :attr:`SimResult.step_time`), not per sample: two
  steps that fall into one sample (the timer's jitter) are both kept;
- ``clearances``: each sample's least clearance over the integration steps when known (the
  simulation), else the true pose's, sharpened by the plant's running minimum
  (``plant_minima``: where it drops between two reports, the sample of that interval
  closest to an obstacle takes it).

The run is the samples that the controller's references span: from the first (its trajectory
clock has started) to the last (its last step; what the plant sampled after the controller
had stopped is not part of the closed loop); ``t`` counts from the first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np

from ..model import wrap_angle
from ..obstacles import clearance, Obstacle

__all__ = ['RunLog', 'SimResult']


@dataclass
class SimResult:
    """Everything one closed-loop run produced, one row per plant sample."""

    t: np.ndarray  # (K,) sample times [s] from the run's first sample
    x_true: np.ndarray  # (K, 3) true pose at t_k
    x_hat: np.ndarray  # (K, 3) estimate held at the end of the sample
    P: np.ndarray  # (K, 3, 3) its covariance
    u: np.ndarray  # (K, 2) command held at the end of the sample
    reference: np.ndarray  # (K, 5) xr, yr, thr, vr, wr at t_k
    solve_time: np.ndarray  # (K,) controller compute time of the sample's step [s]
    update_time: np.ndarray  # (K,) estimator update time of the sample [s]
    clearance: np.ndarray  # (K,) minimum obstacle clearance over the sample [m]
    status: list[str] = field(default_factory=list)
    max_slack: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fallback_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    mode: list[str] = field(default_factory=list)  # a switching controller's law ('' none)
    collisions: int = 0
    start: float = 0.0  # [s] the first sample's time on the run's clock
    #: Every control step of the run (a controller computes only while its run lasts): its
    #: time [s] on the clock of ``t`` and its compute time [s]; empty when none was recorded.
    step_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    step_time: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def tracking_error(self) -> np.ndarray:
        """Distance [m] between the true position and the reference position, per sample."""
        return np.hypot(*(self.x_true[:, :2] - self.reference[:, :2]).T)

    def localisation_error(self) -> np.ndarray:
        """Return the estimate's error ``x_hat - x_true`` (K, 3), heading wrapped."""
        err = self.x_hat - self.x_true
        err[:, 2] = wrap_angle(err[:, 2])
        return err

    def after(self, t0: float) -> np.ndarray:
        """Return a boolean mask of the samples at or after ``t0`` [s] (past the transient)."""
        return self.t >= t0


@dataclass
class _Stream:
    """Timed values of one kind, appended in any order and sorted when read."""

    times: list[float] = field(default_factory=list)
    values: list = field(default_factory=list)

    def add(self, t: float, value) -> None:
        self.times.append(float(t))
        self.values.append(value)

    def ordered(self) -> tuple[np.ndarray, list]:
        times = np.asarray(self.times, dtype=float)
        order = np.argsort(times, kind='stable')
        return times[order], [self.values[i] for i in order]


class RunLog:
    """The streams of one run (see the module text); times in seconds on one clock."""

    def __init__(self) -> None:
        """Start with every stream empty."""
        self.truth = _Stream()  # pose (3,)
        self.clearances = _Stream()  # the sample's least clearance [m] (same times as truth)
        self.estimates = _Stream()  # (pose (3,), covariance (3, 3))
        self.commands = _Stream()  # [v, w]
        self.references = _Stream()  # [xr, yr, thr, vr, wr]
        self.steps = _Stream()  # (solve time [s], max slack, fallback steps, status)
        self.updates = _Stream()  # update time [s]
        self.compute = _Stream()  # every control step's compute time [s]
        self.modes = _Stream()  # a switching controller's law from this time on
        self.plant_minima = _Stream()  # the plant's running minimum clearance [m]
        self.collisions: int | None = None

    def samples(self, obstacles: Sequence[Obstacle] = (), at: float = 0.0) -> SimResult:
        """
        Turn the streams into one row per sample (module text); obstacles: for clearance.

        Moving obstacles stand where they are listed at time ``at`` [s] of the streams, and
        where their velocity takes them at every other sample.
        """
        stamps, poses = self.truth.ordered()
        n = len(stamps)
        if not n:
            raise ValueError('a run without ground truth has no samples')
        step = float(np.median(np.diff(stamps))) if n > 1 else 0.0
        ends = np.append(stamps[1:], stamps[-1] + step)
        x_true = np.array(poses, dtype=float).reshape(n, 3)
        x_hat = np.full((n, 3), np.nan)
        P = np.full((n, 3, 3), np.nan)
        u = np.full((n, 2), np.nan)
        reference = np.full((n, 5), np.nan)
        times, values = self.estimates.ordered()
        held = _hold(times, ends)
        _fill(x_hat, held, [v[0] for v in values])
        _fill(P, held, [v[1] for v in values])
        times, values = self.commands.ordered()
        _fill(u, _hold(times, ends), values)
        times, values = self.modes.ordered()
        mode = [values[k] if k >= 0 else '' for k in _hold(times, ends)]
        covered = _interpolate(reference, stamps, *self.references.ordered())
        solve_time = np.full(n, np.nan)
        max_slack = np.full(n, np.nan)
        fallback = np.zeros(n, dtype=int)
        status = [''] * n
        times, values = self.steps.ordered()
        for k, (solve, slack, fallback_steps, word) in zip(_sample_of(times, stamps, ends),
                                                           values):
            if k >= 0:
                solve_time[k], max_slack[k] = solve, slack
                fallback[k], status[k] = fallback_steps, word
        update_time = np.full(n, np.nan)
        times, values = self.updates.ordered()
        for k, value in zip(_sample_of(times, stamps, ends), values):
            if k >= 0:
                update_time[k] = value
        gaps = self._clearance(x_true, stamps, ends, obstacles, at)
        inside = gaps < 0.0
        collisions = (self.collisions if self.collisions is not None else
                      int(np.count_nonzero(inside[1:] & ~inside[:-1])))
        covered = np.flatnonzero(covered)
        run = slice(int(covered[0]), int(covered[-1]) + 1) if covered.size else slice(0, n)
        origin = float(stamps[run][0])
        step_t, step_time = self.compute.ordered()
        return SimResult(
            t=stamps[run] - stamps[run][0], x_true=x_true[run], x_hat=x_hat[run], P=P[run],
            u=u[run], reference=reference[run], solve_time=solve_time[run],
            update_time=update_time[run], clearance=gaps[run], status=status[run],
            max_slack=max_slack[run], fallback_steps=fallback[run], mode=mode[run],
            collisions=collisions, start=origin, step_t=step_t - origin,
            step_time=np.asarray(step_time, dtype=float).reshape(len(step_t)))

    def _clearance(self, x_true: np.ndarray, stamps: np.ndarray, ends: np.ndarray,
                   obstacles: Sequence[Obstacle], at: float) -> np.ndarray:
        """Return each sample's least clearance: recorded, or sharpened from the poses."""
        times, values = self.clearances.ordered()
        if len(times) == len(stamps):
            return np.asarray(values, dtype=float)
        gaps = np.asarray(clearance(x_true[:, :2], tuple(obstacles), stamps - at), dtype=float)
        times, values = self.plant_minima.ordered()
        lowest, first = math.inf, 0
        for k, reported in zip(_sample_of(times, stamps, ends), values):
            if k < 0:
                continue
            span = gaps[first:k + 1]
            if reported < lowest and span.size and reported < span.min():
                gaps[first + int(np.argmin(span))] = reported
            lowest, first = min(lowest, reported), k + 1
        return gaps


def _hold(times: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Return the index of the latest value before each sample's end (-1: none yet)."""
    return np.searchsorted(times, ends, side='left') - 1


def _sample_of(times: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Index of the sample whose interval holds each time (-1: outside the run)."""
    k = np.searchsorted(starts, times, side='right') - 1
    return np.where((k >= 0) & (times < ends[np.maximum(k, 0)]), k, -1)


def _fill(rows: np.ndarray, held: np.ndarray, values: list) -> None:
    """Set ``rows[k] = values[held[k]]`` wherever a value is held."""
    have = held >= 0
    if have.any():
        rows[have] = np.asarray(values, dtype=float)[held[have]]


def _interpolate(rows: np.ndarray, stamps: np.ndarray, times: np.ndarray,
                 values: list) -> np.ndarray:
    """Set ``rows`` to the reference interpolated at ``stamps``; the mask of those inside."""
    inside = np.zeros(len(stamps), dtype=bool)
    if len(times) == 0:
        return inside
    table = np.asarray(values, dtype=float).reshape(len(times), 5)
    table[:, 2] = np.unwrap(table[:, 2])
    inside = (stamps >= times[0]) & (stamps <= times[-1])
    for j in range(table.shape[1]):
        rows[inside, j] = np.interp(stamps[inside], times, table[:, j])
    rows[inside, 2] = wrap_angle(rows[inside, 2])
    return inside

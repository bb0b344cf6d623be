"""
The two interfaces the loops rely on (docs/design.md, section 1).

An :class:`Estimator` turns commanded controls and measurements into a pose estimate with
its covariance; a :class:`Controller` turns a pose estimate and a time into a command.  The
loops of :mod:`p3at_nmpc.loop` run them, in the nodes and in the simulation alike; what a
loop asks of them beyond the paper's three calls (counters, a warning, the obstacles, the
trajectory) is part of the interface, so that any object that has it runs in both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ['Measurement', 'ControlInfo', 'Estimator', 'Controller']


@dataclass(frozen=True)
class Measurement:
    """
    One sensor sample (7)-(9) taken at time ``t`` [s].

    ``heading`` is NaN when no heading was measured.  ``landmark_ids`` index the configured
    landmarks; ``ranges`` [m] and ``bearings`` [rad, from the heading direction] are aligned
    with them.  Any subset of landmarks may be present, including none.
    """

    t: float
    heading: float = float('nan')
    landmark_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ranges: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bearings: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        """Normalise the arrays and check that they are aligned."""
        ids = np.asarray(self.landmark_ids, dtype=np.int64).reshape(-1)
        ranges = np.asarray(self.ranges, dtype=float).reshape(-1)
        bearings = np.asarray(self.bearings, dtype=float).reshape(-1)
        if not len(ids) == len(ranges) == len(bearings):
            raise ValueError(f'landmark_ids, ranges and bearings differ in length: '
                             f'{len(ids)}, {len(ranges)}, {len(bearings)}')
        object.__setattr__(self, 'landmark_ids', ids)
        object.__setattr__(self, 'ranges', ranges)
        object.__setattr__(self, 'bearings', bearings)
        object.__setattr__(self, 'heading', float(self.heading))

    @property
    def has_heading(self) -> bool:
        """Whether a finite heading was measured."""
        return bool(np.isfinite(self.heading))


@dataclass
class ControlInfo:
    """
    What a controller reports about one step (published in the diagnostics).

    ``predicted`` is the predicted world-frame trajectory (N + 1, 3), empty for controllers
    without a prediction, its poses ``predicted_dt`` seconds apart from the step's time;
    ``status`` is a short solver status word; ``mode`` the law of a controller that switches
    between laws (the hybrid: ``dfl`` or ``nmpc``), '' for one law.
    """

    solve_time: float = 0.0  # [s] wall time of this step
    status: str = 'ok'
    iterations: int = 0
    max_slack: float = 0.0
    fallback_steps: int = 0  # consecutive steps on the shifted previous plan
    predicted: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    predicted_dt: float = 0.0  # [s] between the predicted poses
    reference: np.ndarray = field(default_factory=lambda: np.zeros(5))  # x, y, th, vr, wr
    active_detour: bool = False
    mode: str = ''


@runtime_checkable
class Estimator(Protocol):
    """A pose estimator: EKF or MHE (paper section III.A and IV.A)."""

    def predict(self, u_cmd: np.ndarray, dt: float) -> None:
        """Propagate the estimate over ``dt`` [s] under the commanded control ``[v, w]``."""

    def correct(self, z: Measurement) -> None:
        """Fuse a measurement (any subset of heading and landmarks, possibly empty)."""

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the current pose estimate, shape (3,), and its covariance, shape (3, 3)."""

    #: Counters since the start (:class:`p3at_nmpc.estimation.common.EstimatorStats`).
    stats: Any
    #: Whether a sample has fixed the pose: before, the loop publishes nothing.
    localised: bool
    #: What the node reports as WARN ('' for nothing).
    warning: str

    def diagnostics(self) -> dict[str, object]:
        """Return the estimator's own figures for the status."""


@runtime_checkable
class Controller(Protocol):
    """A tracking controller: NMPC or DFL (paper section III.B and IV.B)."""

    #: The nominal reference (17) it tracks (:class:`p3at_nmpc.trajectory.Trajectory`).
    trajectory: Any
    #: The obstacles it avoids (the loop's safety check avoids them too).
    obstacles: tuple

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Return the command ``[v, w]`` for pose ``x_hat`` at trajectory time ``t`` [s]."""

    def set_obstacles(self, obstacles: Any) -> None:
        """Replace the obstacles (a runtime change)."""

    def set_trajectory(self, trajectory: Any) -> None:
        """Track a new reference from the next sample on (a new route), without a jump."""

"""
The in-process closed loop of plant, estimator and controller (no ROS).

Each sample ``k`` at ``t_k = k dt``: the plant measures, the estimator corrects with that
measurement, the controller computes a command from the estimate, the estimator predicts
with the command, and the plant integrates one sample under it.  The same estimator and
controller objects run inside the nodes; here they run seeded and far faster than real time,
for experiments, Monte Carlo studies and benchmarks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Callable

import numpy as np

from ..config import SharedConfig
from ..interfaces import ControlInfo, Controller, Estimator, Measurement
from ..model import wrap_angle
from ..plant import Plant, PlantConfig
from ..trajectory import make_trajectory, Trajectory

__all__ = ['TrueState', 'Feedforward', 'SimResult', 'Simulation']


class TrueState:
    """
    An :class:`Estimator` that reads the plant's true state (zero covariance).

    Stands in for a real estimator when a controller is studied on its own.
    """

    def __init__(self, plant: Plant) -> None:
        """Read the state of ``plant``."""
        self.plant = plant

    def predict(self, u_cmd: np.ndarray, dt: float) -> None:
        """Nothing to propagate: the plant does it."""

    def correct(self, z: Measurement) -> None:
        """Nothing to fuse."""

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the true pose and a zero covariance."""
        return self.plant.state.copy(), np.zeros((3, 3))


class Feedforward:
    """
    A :class:`Controller` that commands the reference controls ``(vr, wr)`` of (17).

    Open loop: it ignores the estimate.  It stands in for a tracking controller in tests of
    the plant and the estimators.
    """

    def __init__(self, trajectory: Trajectory) -> None:
        """Follow ``trajectory`` open loop."""
        self.trajectory = trajectory

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Return the reference controls at ``t``."""
        ref = self.trajectory(t)
        reference = np.array([ref.x, ref.y, ref.theta, ref.v, ref.w], dtype=float)
        return reference[3:].copy(), ControlInfo(reference=reference)


@dataclass
class SimResult:
    """Everything one closed-loop run produced, one row per sample."""

    t: np.ndarray  # (K,) sample times [s]
    x_true: np.ndarray  # (K, 3) true pose at t_k
    x_hat: np.ndarray  # (K, 3) estimate used by the controller at t_k
    P: np.ndarray  # (K, 3, 3) its covariance
    u: np.ndarray  # (K, 2) command issued at t_k
    reference: np.ndarray  # (K, 5) xr, yr, thr, vr, wr at t_k
    solve_time: np.ndarray  # (K,) controller wall time [s]
    update_time: np.ndarray  # (K,) estimator correct + predict wall time [s]
    clearance: np.ndarray  # (K,) minimum obstacle clearance over the sample's sub-steps [m]
    status: list[str] = field(default_factory=list)
    max_slack: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fallback_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    collisions: int = 0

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


class Simulation:
    """
    A seeded closed loop of :class:`Plant`, an :class:`Estimator` and a :class:`Controller`.

    ``estimator`` may be a factory taking the plant (``TrueState`` is one) or an estimator;
    None means the true state.
    """

    def __init__(self, shared: SharedConfig, controller: Controller,
                 estimator: Estimator | Callable[[Plant], Estimator] | None = None,
                 duration: float = 60.0, plant_config: PlantConfig = PlantConfig()) -> None:
        """Set up a run of ``duration`` seconds of ``shared``'s scenario."""
        self.shared = shared
        self.plant = Plant(shared, plant_config)
        self.controller = controller
        if estimator is None:
            estimator = TrueState
        if isinstance(estimator, type) or not hasattr(estimator, 'estimate'):
            estimator = estimator(self.plant)
        self.estimator = estimator
        self.steps = int(round(duration / shared.dt))

    def run(self, on_step: Callable[[int, 'Simulation'], None] | None = None) -> SimResult:
        """Run every sample; ``on_step(k, sim)`` is called before each (fault injection)."""
        dt = self.shared.dt
        n = self.steps
        t = np.arange(n) * dt
        rows = {name: np.zeros(shape) for name, shape in (
            ('x_true', (n, 3)), ('x_hat', (n, 3)), ('P', (n, 3, 3)), ('u', (n, 2)),
            ('reference', (n, 5)), ('solve_time', n), ('update_time', n), ('clearance', n),
            ('max_slack', n))}
        fallback = np.zeros(n, dtype=int)
        status = []
        for k in range(n):
            if on_step is not None:
                on_step(k, self)
            rows['x_true'][k] = self.plant.state
            z = self.plant.measure(t[k]) if self.plant.config.sensors_enabled else \
                Measurement(t=t[k])
            t0 = time.perf_counter()
            self.estimator.correct(z)
            x_hat, P = self.estimator.estimate()
            t1 = time.perf_counter()
            u, info = self.controller.compute(x_hat, t[k])
            t2 = time.perf_counter()
            self.estimator.predict(u, dt)
            t3 = time.perf_counter()
            rows['clearance'][k] = self.plant.step(u, dt)
            rows['x_hat'][k], rows['P'][k], rows['u'][k] = x_hat, P, u
            rows['reference'][k] = info.reference
            rows['solve_time'][k] = info.solve_time or (t2 - t1)
            rows['update_time'][k] = (t1 - t0) + (t3 - t2)
            rows['max_slack'][k] = info.max_slack
            fallback[k] = info.fallback_steps
            status.append(info.status)
        return SimResult(t=t, status=status, fallback_steps=fallback,
                         collisions=self.plant.collisions, **rows)

    @classmethod
    def feedforward(cls, shared: SharedConfig, **kwargs) -> 'Simulation':
        """Build a run of the reference controls open loop on the true state (no estimator)."""
        return cls(shared, Feedforward(make_trajectory(shared)), **kwargs)

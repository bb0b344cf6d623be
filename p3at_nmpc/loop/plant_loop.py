"""
The simulated P3-AT's loop: commands in, the true state integrated, samples out.

``plant_node`` (:mod:`p3at_nmpc.ros.plant_node`) and the in-process
:class:`~p3at_nmpc.loop.simulation.Simulation` run the same :class:`PlantLoop` around one
:class:`~p3at_nmpc.plant.Plant`:

- :meth:`PlantLoop.on_command` takes each ``cmd_vel`` (None: one that could not be read);
- :meth:`PlantLoop.tick`, at the integration rate ``rate``, integrates the true state since
  the last tick under the zero-order-held command (clipped to (15)) and returns the
  :class:`Sample` to publish when a sample time is reached, every ``dt``: ground truth, and
  the noisy heading and landmarks (7)-(10) unless ``sensors.enabled`` is false.

Watchdog: no valid command for ``cmd_vel_timeout`` seconds stops the robot (logged and
counted in ``watchdog_stops``).  A command that could not be read (NaN, Inf) is counted in
``cmd_vel_rejected`` and treated as a stop.  After a stall of the loop (a suspended process)
at most one second is integrated, so the robot does not jump.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .status import ERROR, Log, OK, Status, WARN
from ..interfaces import Measurement
from ..obstacles import clearance
from ..plant import Plant

__all__ = ['PlantLoop', 'Sample']

#: The longest interval one tick integrates [s] (a stalled loop does not make the robot jump).
MAX_STEP = 1.0


@dataclass
class Sample:
    """What the plant publishes at a sample time: ground truth and the sensors."""

    t: float  # [s] the sample's time (its stamp)
    pose: np.ndarray  # true [x, y, theta]
    velocity: np.ndarray  # true [v, w] over the last integration step
    measurement: Measurement | None  # None: the sensors are off
    clearance: float  # least obstacle clearance since the previous sample, this one's too [m]


class _NullLog:
    def info(self, text: str) -> None:
        pass

    def warning(self, text: str, every: float = 0.0) -> None:
        pass


class PlantLoop:
    """The plant behind the loop of the module text; times are seconds on one clock."""

    def __init__(self, plant: Plant, start: float, log: Log | None = None) -> None:
        """Integrate ``plant`` from time ``start`` [s]; the first sample is due at once."""
        self.plant = plant
        self.log = log or _NullLog()
        self.command = np.zeros(2)
        self.cmd_vel_rejected = 0
        self.watchdog_stops = 0
        self.start = float(start)
        self._last_tick = float(start)
        self._last_command: float | None = None
        self._stopped = True
        self._next_sample = float(start)
        self._rate_window = (float(start), 0)
        self.loop_rate = 0.0
        self._least = math.inf  # least clearance since the last sample [m]

    def on_command(self, u: np.ndarray | None, now: float, reason: str = '') -> None:
        """Take a command at ``now`` [s]; None (with ``reason``) is one that could not be read."""
        if u is None:
            self.cmd_vel_rejected += 1
            self.command = np.zeros(2)
            self.log.warning(f'rejected cmd_vel ({self.cmd_vel_rejected} so far): {reason}; '
                             'stopping', every=1.0)
            return
        self.command = np.asarray(u, dtype=float)
        self._last_command = float(now)
        self._stopped = False

    def held_command(self, now: float) -> np.ndarray:
        """Return the zero-order-held command, or zero once the watchdog has expired."""
        if self._last_command is None:
            return np.zeros(2)
        age = now - self._last_command
        timeout = self.plant.config.cmd_vel_timeout
        if age > timeout:
            if not self._stopped:
                self._stopped = True
                self.watchdog_stops += 1
                self.log.warning(f'no valid cmd_vel for {age:.2f} s (cmd_vel_timeout '
                                 f'{timeout:g} s): stopping the robot')
            self.command = np.zeros(2)
        return self.command

    def tick(self, now: float) -> Sample | None:
        """Integrate up to ``now`` [s]; return the sample if one is due (else None)."""
        elapsed = now - self._last_tick
        if elapsed <= 0.0:
            return None
        self._last_tick = now
        gap = self.plant.step(self.held_command(now), min(elapsed, MAX_STEP))
        self._least = min(self._least, gap)
        self.plant.t = now - self.start
        self._count_tick(now)
        if not self.sample_due(now):
            return None
        return self.sample(now)

    @property
    def least_since_sample(self) -> float:
        """Return the least obstacle clearance over the ticks since the last sample [m]."""
        return self._least

    def sample_due(self, now: float) -> bool:
        """Whether a tick at ``now`` [s] takes a sample."""
        return now + 1e-9 >= self._next_sample

    def sample(self, now: float) -> Sample:
        """Take the sample of time ``now`` (ground truth and, if on, the sensors)."""
        dt = self.plant.shared.dt
        self._next_sample += dt
        if self._next_sample <= now:
            self._next_sample = now + dt
        z = self.plant.measure(now) if self.plant.config.sensors_enabled else None
        here = float(clearance(self.plant.state[:2], self.plant.obstacles))
        least, self._least = min(self._least, here), math.inf
        return Sample(now, self.plant.state.copy(), self.plant.velocity(), z, least)

    def _count_tick(self, now: float) -> None:
        since, ticks = self._rate_window
        ticks += 1
        if now - since >= 1.0:
            self.loop_rate = ticks / (now - since)
            since, ticks = now, 0
        self._rate_window = (since, ticks)

    def status(self) -> Status:
        """Return the diagnostic status: counters, the loop rate and the true pose."""
        p = self.plant
        level, message = OK, 'running'
        if self._stopped and self._last_command is not None:
            level, message = WARN, 'stopped: no valid cmd_vel within cmd_vel_timeout'
        if p.min_clearance < 0.0:
            level, message = ERROR, f'collision: {p.collisions} obstacle entries'
        return Status(level, message, {
            'cmd_vel_rejected': self.cmd_vel_rejected, 'watchdog_stops': self.watchdog_stops,
            'collisions': p.collisions, 'min_clearance_m': round(p.min_clearance, 6),
            'loop_rate_hz': round(self.loop_rate, 2), 'sim_time_s': round(p.t, 3),
            'x': round(float(p.state[0]), 4), 'y': round(float(p.state[1]), 4),
            'theta': round(float(p.state[2]), 4)})

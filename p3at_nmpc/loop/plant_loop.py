"""
The simulated P3-AT's loop: commands in, the true state integrated, samples out.

``plant_node`` (:mod:`p3at_nmpc.ros.plant_node`) and the in-process
:class:`~p3at_nmpc.loop.simulation.Simulation` run the same :class:`PlantLoop` around one
:class:`~p3at_nmpc.plant.Plant`:

- :meth:`PlantLoop.on_command` takes each message of a command source (None: one that could
  not be read); the :class:`~.command_mux.CommandMux` decides which command is in effect (one
  commander: priorities, a contested or flooded source, the e-stop, the watchdog);
- :meth:`PlantLoop.tick`, at the integration rate ``rate``, integrates the true state since
  the last tick under the command in effect (clipped to (15)), in steps of at most
  ``1 / rate`` that land on every sample time, and returns the :class:`Sample` of each sample
  time passed, every ``dt``: ground truth, and the noisy heading and landmarks (7)-(10) unless
  ``sensors.enabled`` is false.  A late tick (a starved process) thus still integrates at
  ``rate`` and still samples every ``dt``, with the samples' own stamps: only their delivery
  is late.  After a stall of the loop (a suspended process) at most one second is integrated,
  so the robot does not jump;
- with a :class:`~p3at_nmpc.perception.laser.LaserConfig` (``laser``), the steps land on every
  scan time too, every ``1 / sensors.scan.rate`` from the start, and each tick keeps the
  :class:`~p3at_nmpc.perception.laser.Scan` of every scan time passed for
  :meth:`PlantLoop.drain_scans`: the laser cast from the true pose at that time against the
  obstacles where they are then (:meth:`Plant.scan <p3at_nmpc.plant.Plant.scan>`).  No scans
  while ``sensors.scan.enabled`` or ``sensors.enabled`` is false, or without ``laser``.

Watchdog: no valid command for ``cmd_vel_timeout`` seconds stops the robot (logged and
counted in ``watchdog_stops``); a command stamped longer ago than that is refused as stale
(``cmd_vel_stale``).  A command that could not be read (NaN, Inf) is counted in
``cmd_vel_rejected`` and treated as a stop.  The status is WARN while the ticks come at less
than :data:`RATE_MARGIN` of ``rate``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .command_mux import CommandConfig, CommandMux
from .status import Log, NullLog, Status, worst
from ..interfaces import Measurement
from ..obstacles import clearance
from ..perception.laser import LaserConfig, Scan
from ..plant import Plant

__all__ = ['PlantLoop', 'Sample']

#: The longest interval one tick integrates [s] (a stalled loop does not make the robot jump).
MAX_STEP = 1.0
#: Ticks slower than this fraction of ``rate`` make the status WARN.
RATE_MARGIN = 0.8


@dataclass
class Sample:
    """What the plant publishes at a sample time: ground truth and the sensors."""

    t: float  # [s] the sample's time (its stamp)
    pose: np.ndarray  # true [x, y, theta]
    velocity: np.ndarray  # true [v, w] over the last integration step
    measurement: Measurement | None  # None: the sensors are off
    clearance: float  # least obstacle clearance since the previous sample, this one's too [m]


class PlantLoop:
    """The plant behind the loop of the module text; times are seconds on one clock."""

    def __init__(self, plant: Plant, start: float, log: Log | None = None,
                 commands: CommandConfig = CommandConfig(),
                 laser: LaserConfig | None = None) -> None:
        """
        Integrate ``plant`` from time ``start`` [s]; the first sample is due at once.

        ``laser`` (None: no scans) may be replaced at run time; the first scan is due at once.
        """
        self.plant = plant
        self.laser = laser
        self._next_scan = float(start)
        self._scans: list[Scan] = []
        self.log = log or NullLog()
        self.mux = CommandMux(commands, plant.config.cmd_vel_timeout, self.log)
        self.start = float(start)
        self._last_tick = float(start)
        self._next_sample = float(start)
        self._rate_window = (float(start), 0)
        self.loop_rate = 0.0
        self._least = math.inf  # least clearance since the last sample [m]

    @property
    def cmd_vel_rejected(self) -> int:
        """Return how many commands could not be read."""
        return self.mux.commands_rejected

    @property
    def watchdog_stops(self) -> int:
        """Return how many times the watchdog stopped the robot."""
        return self.mux.watchdog_stops

    def on_command(self, u: np.ndarray | None, now: float, reason: str = '', source: int = 0,
                   sequence: int | None = None, stamp: float | None = None) -> None:
        """
        Take a command of ``source`` (an index of ``command.sources``) at ``now`` [s].

        None (with ``reason``) is one that could not be read; ``sequence`` is its DDS
        publication sequence number, if known, ``stamp`` its header stamp [s], if any: one
        older than ``cmd_vel_timeout`` is refused as stale (see :meth:`CommandMux.on_command`).
        """
        self.mux.timeout = self.plant.config.cmd_vel_timeout
        self.mux.on_command(source, u, now, reason, sequence, stamp)

    def held_command(self, now: float) -> np.ndarray:
        """Return the command in effect at ``now`` (zero once the watchdog has expired)."""
        self.mux.timeout = self.plant.config.cmd_vel_timeout
        return self.mux.select(now).u

    def tick(self, now: float) -> list[Sample]:
        """Integrate up to ``now`` [s]; return the samples of the sample times passed."""
        if now <= self._last_tick:
            return []
        t = max(self._last_tick, now - MAX_STEP)
        if self._next_sample < t:  # samples lost in a stall longer than MAX_STEP
            self._next_sample = t
        scanning = self.scanning
        if self._next_scan < t:  # scans lost in a stall, or while the laser was off
            self._next_scan = t
        h = 1.0 / self.plant.config.rate
        samples = []
        while t < now:
            end = min(t + h, now)
            if t < self._next_sample < end - 1e-9:
                end = self._next_sample  # land on the sample time
            if scanning and t < self._next_scan < end - 1e-9:
                end = self._next_scan  # and on the scan time
            gap = self.plant.step(self.held_command(end), end - t)
            self._least = min(self._least, gap)
            self.plant.t = end - self.start
            if self.sample_due(end):
                samples.append(self.sample(end))
            if scanning and end + 1e-9 >= self._next_scan:
                self._scans.append(self.scan(end))
            t = end
        self._last_tick = now
        self._count_tick(now)
        return samples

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
        here = float(clearance(self.plant.state[:2], self.plant.obstacles_now))
        least, self._least = min(self._least, here), math.inf
        return Sample(now, self.plant.state.copy(), self.plant.velocity(), z, least)

    @property
    def scanning(self) -> bool:
        """Whether the laser scans (a ``laser`` config, enabled, and the sensors on)."""
        return (self.laser is not None and self.laser.enabled
                and self.plant.config.sensors_enabled)

    def scan(self, now: float) -> Scan:
        """Take the scan of time ``now`` [s] (the laser must be configured)."""
        laser = self.laser
        if laser is None:
            raise ValueError('a scan needs a LaserConfig')
        self._next_scan += laser.period
        if self._next_scan <= now:
            self._next_scan = now + laser.period
        return Scan(now, self.plant.scan(laser), laser.angle_min, laser.angle_increment,
                    laser.range_min, laser.range_max)

    def on_peer(self, name: str, pose: np.ndarray, speed: float, stamp: float) -> None:
        """Take another robot's true pose and speed at ``stamp`` [s] (its ground truth)."""
        self.plant.peers.update(name, pose, speed, stamp - self.start)

    def drain_scans(self) -> list[Scan]:
        """Return the scans taken since the last call, oldest first, and forget them."""
        scans, self._scans = self._scans, []
        return scans

    def _count_tick(self, now: float) -> None:
        since, ticks = self._rate_window
        ticks += 1
        if now - since >= 1.0:
            self.loop_rate = ticks / (now - since)
            since, ticks = now, 0
        self._rate_window = (since, ticks)

    def status(self) -> Status:
        """Return the diagnostic status: the commands, counters, the loop rate, the true pose."""
        p = self.plant
        errors, warnings, values = self.mux.assess(self._last_tick)
        if p.min_clearance < 0.0:
            errors.insert(0, f'collision: {p.collisions} obstacle entries')
        if p.peers.collisions:
            errors.insert(0, f'robot collision: {p.peers.collisions} contacts with other robots')
        rate = p.config.rate
        if 0.0 < self.loop_rate < RATE_MARGIN * rate:
            warnings.append(f'ticking at {self.loop_rate:,.0f} Hz of rate {rate:,.0f} Hz: '
                            'each tick integrates the steps it missed')
        if self.mux.stopped and self.mux.watchdog_stops:
            warnings.append('stopped: no valid cmd_vel within cmd_vel_timeout')
        level, message = worst(errors, warnings, 'running')
        return Status(level, message, {
            'cmd_vel_rejected': self.cmd_vel_rejected, 'watchdog_stops': self.watchdog_stops,
            'collisions': p.collisions, 'min_clearance_m': round(p.min_clearance, 6),
            'loop_rate_hz': round(self.loop_rate, 2), 'sim_time_s': round(p.t, 3),
            'x': round(float(p.state[0]), 4), 'y': round(float(p.state[1]), 4),
            'theta': round(float(p.state[2]), 4), **values,
            **(p.peers.values() if p.peers.config.peers else {})})

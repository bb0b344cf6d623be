"""
A model of the DDS transport between the nodes, for the in-process simulation.

Over DDS a sample reaches the estimator a little after the plant took it, the estimate
reaches the controller a little later, the controller's timer fires at its own phase
relative to the plant's samples, and its command reaches the plant after the solve and the
transport, to be applied at the plant's next integration tick.  The loop's latency changes
what a lightly damped law does (the DFL's detour, the NMPC's first interval), so the
simulation models it.  Each link delays a message by ``delay`` plus an exponentially
distributed extra of mean ``jitter`` (DDS latency has a long right tail), keeps the order
of the messages (a reliable DDS reader delivers them in order) and may lose one with
probability ``drop``:

- ``sensors``: the plant's sample to the estimate published (transport and the estimator's
  update);
- ``odometry``: the estimate to the controller;
- ``cmd_vel``: the controller's tick to the plant (the solve and the transport).

The defaults were measured here over Fast DDS on one host (two cores shared with other work,
1-minute load about 1; ``p3at launch`` of MHE + NMPC and EKF + DFL at dt = 0.1 s, 30 s each) by
``python -m p3at_nmpc.benchmarks.transport BAG`` (the recorder stores every message's DDS
source timestamp beside its receive time): the 5th percentile as the delay, the mean above it
as the jitter; the cmd_vel link between the NMPC's 2.0 + 1.9 ms and the DFL's 1.0 + 1.9 ms. An
idle machine has less jitter, a loaded one more.  The controller's timer phase is drawn per run
from the seed (the nodes start at no particular time), unless ``transport.controller_phase``
fixes it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..config import param

__all__ = ['TransportConfig', 'Link']


@dataclass(frozen=True)
class TransportConfig:
    """The transport of the in-process simulation (read by ``p3at sim`` and ``p3at compare``)."""

    enabled: bool = param(True, 'model the DDS transport between the nodes; false: ideal '
                          '(no delay, the controller ticks right after each sample)',
                          name='transport.enabled')
    sensors_delay: float = param(
        0.0030, "sample to estimate: the estimator's update and the transport [s]",
        name='transport.sensors.delay', lo=0.0, hi=1.0)
    sensors_jitter: float = param(
        0.0022, 'mean extra delay of the sensors link (exponential) [s]',
        name='transport.sensors.jitter', lo=0.0, hi=1.0)
    odometry_delay: float = param(
        0.0004, 'estimate to controller [s]', name='transport.odometry.delay', lo=0.0, hi=1.0)
    odometry_jitter: float = param(
        0.0017, 'mean extra delay of the odometry link [s]', name='transport.odometry.jitter',
        lo=0.0, hi=1.0)
    cmd_vel_delay: float = param(
        0.0015, 'controller tick to plant: the solve and the transport [s]',
        name='transport.cmd_vel.delay', lo=0.0, hi=1.0)
    cmd_vel_jitter: float = param(
        0.0019, 'mean extra delay of the cmd_vel link [s]', name='transport.cmd_vel.jitter',
        lo=0.0, hi=1.0)
    drop: float = param(0.0, 'probability that a link loses a message', name='transport.drop',
                        lo=0.0, hi=1.0)
    controller_phase: float = param(
        -1.0, "the controller's ticks after the plant's samples, as a fraction of dt; "
        '-1: drawn per run from the seed', name='transport.controller_phase', lo=-1.0,
        hi=0.999)


class Link:
    """One link of the module text: delay, jitter, loss; deliveries keep their order."""

    def __init__(self, delay: float, jitter: float, drop: float,
                 rng: np.random.Generator) -> None:
        """Delay by ``delay`` + Exp(``jitter``) [s]; lose with probability ``drop``."""
        self.delay = float(delay)
        self.jitter = float(jitter)
        self.drop = float(drop)
        self._rng = rng
        self._last = -math.inf

    def arrival(self, sent: float) -> float | None:
        """Return when a message sent at ``sent`` arrives (None: lost)."""
        if self.drop and self._rng.random() < self.drop:
            return None
        extra = self._rng.exponential(self.jitter) if self.jitter > 0.0 else 0.0
        self._last = max(self._last, sent + self.delay + extra)
        return self._last

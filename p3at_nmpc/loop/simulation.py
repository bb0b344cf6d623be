"""
The in-process closed loop: the nodes' very loops, with a model of DDS between them.

A :class:`Simulation` runs the objects the nodes run -- :class:`~.plant_loop.PlantLoop`
round the :class:`~p3at_nmpc.plant.Plant`, :class:`~.estimator_loop.EstimatorLoop` round
the estimator, :class:`~.control_loop.ControlLoop` round the controller -- as events on one
simulated clock, with the transport between them (:mod:`.transport`):

- the plant ticks at its integration rate ``rate`` and takes a sample every ``dt``; the
  heading, the landmarks and the ground truth leave with that stamp;
- the sensor messages reach the estimator over the ``sensors`` link; an estimate it
  publishes reaches the controller over the ``odometry`` link;
- the controller ticks every ``dt`` at its own phase after the plant's samples; its command
  reaches the plant (applied from its next tick) and the estimator over the ``cmd_vel``
  link.

Seeded (the plant's noise, the links' draws and the controller's phase all come from
``seed``), it reproduces what ``p3at launch`` does, far faster than real time, for
experiments, Monte Carlo studies (``p3at compare``) and benchmarks.  The run is recorded as
the bag would hold it (:class:`~p3at_nmpc.evaluation.run_log.RunLog`) and returned as
samples by the same function that reads a bag.

Without an estimator (``estimator=None``) the controller receives the true pose of every
sample (while the sensors are on) over the same links, with a zero covariance: a controller
studied on its own.

Several robots share one world in :class:`Fleet`: their simulations run on one clock (one
:class:`Events`), and each one's messages reach the others as the nodes' do over DDS
(``world.peers``): its ground truth reaches their plants (their scans see it, their plants
count the contacts), its estimate and its controller's plan (``controller/predicted_path``,
poses stamped ``predicted_dt`` apart) reach their controllers, over the ``odometry`` link's
delays.
"""

from __future__ import annotations

import heapq
import itertools
import math
from typing import Any, Callable

import numpy as np

from .control_loop import ControlLoop, ControlLoopConfig
from .estimator_loop import Estimate, EstimatorLoop, EstimatorLoopConfig, NS
from .path_follower import PathFollower
from .perception_loop import PerceptionLoop
from .plant_loop import PlantLoop, Sample
from .transport import Link, TransportConfig
from ..config import SharedConfig
from ..evaluation.run_log import RunLog, SimResult
from ..interfaces import ControlInfo, Controller, Estimator
from ..perception.laser import LaserConfig
from ..plant import Plant, PlantConfig
from ..trajectory import Trajectory

__all__ = ['Simulation', 'Feedforward', 'SimResult', 'Events', 'Fleet']

#: Event priorities at equal times: plant first, then deliveries, then the controller.
_PLANT, _DELIVERY, _CONTROL, _POLL = 0, 1, 2, 3


class Feedforward:
    """
    A :class:`~p3at_nmpc.interfaces.Controller` that commands the reference's ``(vr, wr)``.

    Open loop: it ignores the estimate.  It stands in for a tracking controller in tests of
    the plant and the estimators.
    """

    def __init__(self, trajectory: Trajectory) -> None:
        """Follow ``trajectory`` open loop."""
        self.trajectory = trajectory
        self.obstacles: tuple = ()
        self.config = None

    def set_obstacles(self, obstacles: Any) -> None:
        """Keep the obstacles (the loop's safety check avoids them; the command does not)."""
        self.obstacles = tuple(obstacles)

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Follow ``trajectory`` from now on."""
        self.trajectory = trajectory

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Return the reference controls at ``t``."""
        ref = self.trajectory(t)
        reference = np.array([ref.x, ref.y, ref.theta, ref.v, ref.w], dtype=float)
        return reference[3:].copy(), ControlInfo(reference=reference)


class Events:
    """The simulated clock's events in time order (priority, then order of arrival)."""

    def __init__(self) -> None:
        """Start with none."""
        self._queue: list = []
        self._order = itertools.count()

    def push(self, t: float, priority: int, action: Callable[[float], None]) -> None:
        """Run ``action(t)`` at ``t``."""
        heapq.heappush(self._queue, (t, priority, next(self._order), action))

    def run(self) -> None:
        """Run every event, those they push too, until none is left."""
        while self._queue:
            t, _, _, action = heapq.heappop(self._queue)
            action(t)


class Simulation:
    """The closed loop of the module text for ``duration`` seconds of ``shared``'s scenario."""

    def __init__(self, shared: SharedConfig, controller: Controller,
                 estimator: Estimator | None = None, duration: float = 60.0,
                 plant_config: PlantConfig = PlantConfig(),
                 loop_config: ControlLoopConfig = ControlLoopConfig(),
                 estimator_config: EstimatorLoopConfig = EstimatorLoopConfig(),
                 transport: TransportConfig = TransportConfig(),
                 estimator_shared: SharedConfig | None = None,
                 follower: PathFollower | None = None, laser: LaserConfig | None = None,
                 perception: PerceptionLoop | None = None) -> None:
        """
        Set up the run; ``transport`` says how the nodes' messages travel.

        ``shared`` is the plant's world; the estimator's loop reads ``estimator_shared``
        (default: the same), as each node reads its own parameters.  A ``follower`` makes
        the controller's loop follow the paths given to ``self.loop.on_path``; with a
        ``laser`` the plant scans, and the scans reach the controller's ``perception`` over
        the ``sensors`` link.
        """
        self.shared = shared
        self.duration = float(duration)
        self.plant = Plant(shared, plant_config)
        self.plant_loop = PlantLoop(self.plant, 0.0, laser=laser)
        self.controller = controller
        self.loop = ControlLoop(controller, loop_config, shared.dt, follower=follower,
                                perception=perception)
        self.estimator = estimator
        self.estimator_loop = (EstimatorLoop(estimator, estimator_shared or shared,
                                             estimator_config)
                               if estimator is not None else None)
        self.transport = transport
        streams = np.random.SeedSequence(shared.seed).spawn(6)
        rng = np.random.default_rng(streams[2])
        scan_rng = np.random.default_rng(streams[4])  # scans leave the other links' draws
        t = transport if transport.enabled else TransportConfig(
            sensors_delay=0.0, sensors_jitter=0.0, odometry_delay=0.0, odometry_jitter=0.0,
            cmd_vel_delay=0.0, cmd_vel_jitter=0.0, drop=transport.drop, controller_phase=0.0)
        self._links = {
            'heading': Link(t.sensors_delay, t.sensors_jitter, t.drop, rng),
            'landmarks': Link(t.sensors_delay, t.sensors_jitter, t.drop, rng),
            'odometry': Link(t.odometry_delay, t.odometry_jitter, t.drop, rng),
            'cmd_plant': Link(t.cmd_vel_delay, t.cmd_vel_jitter, t.drop, rng),
            'cmd_estimator': Link(t.cmd_vel_delay, t.cmd_vel_jitter, t.drop, rng),
            'scan': Link(t.sensors_delay, t.sensors_jitter, t.drop, scan_rng),
            # to the other robots of a Fleet; a stream of its own, so one robot alone
            # draws what it drew before fleets existed
            'peers': Link(t.odometry_delay, t.odometry_jitter, t.drop,
                          np.random.default_rng(streams[5])),
        }
        phase = t.controller_phase if t.controller_phase >= 0.0 else rng.random()
        self.controller_phase = float(phase) * shared.dt
        self.log = RunLog()
        self.events = Events()
        #: This robot's namespace and the other robots of its world (set by :class:`Fleet`).
        self.name = ''
        self.peers: list[Simulation] = []
        self._sample_index = 0
        self._on_step: Callable[[int, 'Simulation'], None] | None = None
        self._open: float | None = None  # the time of the sample whose clearance is open

    def set_obstacles(self, obstacles: Any) -> None:
        """Change the world's and the controller's obstacles alike (a runtime change)."""
        self.plant.set_obstacles(obstacles)
        self.loop.set_obstacles(obstacles)

    # --- the event queue -----------------------------------------------------------------

    def _at(self, t: float | None, priority: int, action: Callable[[float], None]) -> None:
        # Messages on their way at the end are still delivered (within one period).
        if t is not None and t <= self.duration + (self.shared.dt if priority == _DELIVERY
                                                   else 1e-9):
            self.events.push(t, priority, action)

    def _send(self, link: str, sent: float, action: Callable[[float], None]) -> None:
        self._at(self._links[link].arrival(sent), _DELIVERY, action)

    def _to_peers(self, sent: float, action: Callable[['Simulation'], None]) -> None:
        """Deliver ``action(peer)`` to every other robot of the fleet over the peers' link."""
        for peer in self.peers:
            self._send('peers', sent, lambda now, peer=peer: action(peer))

    def run(self, on_step: Callable[[int, 'Simulation'], None] | None = None) -> SimResult:
        """Run to the end; ``on_step(k, sim)`` is called before each sample k (faults)."""
        self.start(on_step)
        self.events.run()
        return self.finish()

    def start(self, on_step: Callable[[int, 'Simulation'], None] | None = None) -> None:
        """Put the run's ticks on :attr:`events` and take the first sample (see :meth:`run`)."""
        self._on_step = on_step
        h = 1.0 / self.plant.config.rate
        steps = int(math.floor(self.duration / h + 1e-9))
        for j in range(1, steps + 1):
            self._at(j * h, _PLANT, self._plant_tick)
        self._before_sample()
        self._sample(self.plant_loop.sample(0.0))
        dt = self.shared.dt
        ticks = int(math.floor((self.duration - self.controller_phase) / dt + 1e-9))
        for k in range(ticks + 1):
            self._at(self.controller_phase + k * dt, _CONTROL, self._control_tick)
        timeout = (self.estimator_loop.config.pair_timeout if self.estimator_loop else 0.0)
        if timeout > 0.0:
            period = 0.5 * timeout
            for k in range(1, int(self.duration / period) + 1):
                self._at(k * period, _POLL, self._poll)

    def finish(self) -> SimResult:
        """Return the run's samples once :attr:`events` ran out (see :meth:`run`)."""
        self._close_sample(self.plant_loop.least_since_sample)
        self.log.collisions = self.plant.collisions
        return self.log.samples(self.plant.obstacles)

    def _before_sample(self) -> None:
        if self._on_step is not None:
            self._on_step(self._sample_index, self)

    # --- the plant -----------------------------------------------------------------------

    def _plant_tick(self, t: float) -> None:
        if self.plant_loop.sample_due(t):
            self._before_sample()
        for sample in self.plant_loop.tick(t):
            self._sample(sample)
        for scan in self.plant_loop.drain_scans():  # taken or not, never kept
            if self.loop.perception is not None:
                self._send('scan', scan.t, lambda now, scan=scan: self.loop.on_scan(scan))

    def _sample(self, sample: Sample) -> None:
        t = _seconds(_ns(sample.t))  # the stamp, as the estimates carry it
        self._close_sample(sample.clearance)
        self._open = t
        self.log.truth.add(t, sample.pose)
        self._sample_index += 1
        pose, speed = sample.pose.copy(), float(sample.velocity[0])
        self._to_peers(t, lambda peer: peer.plant_loop.on_peer(self.name, pose, speed, t))
        z = sample.measurement
        if z is None:  # the sensors are off: no estimate either
            return
        if self.estimator_loop is None:
            estimate = Estimate(_ns(t), sample.pose.copy(), np.zeros((3, 3)), 0.0, 0.0)
            self._send('heading', t, lambda now: self._publish([estimate], now))
            return
        stamp = _ns(t)
        self._send('heading', t, lambda now: self._publish(
            self.estimator_loop.on_heading(stamp, z.heading, _ns(now)), now))
        landmarks = (z.landmark_ids, z.ranges, z.bearings)
        self._send('landmarks', t, lambda now: self._publish(
            self.estimator_loop.on_landmarks(stamp, landmarks, 0, _ns(now)), now))

    def _close_sample(self, least: float) -> None:
        """Record the open sample's least clearance (known once the next one is taken)."""
        if self._open is not None:
            self.log.clearances.add(self._open, least)
            self._open = None

    # --- the estimator -------------------------------------------------------------------

    def _publish(self, estimates: list[Estimate], now: float) -> None:
        if self.estimator_loop is not None and estimates:
            self.log.updates.add(now, self.estimator_loop.update_time)
        for e in estimates:
            t = _seconds(e.stamp)
            self.log.estimates.add(t, (e.pose, e.covariance))
            self._to_peers(now, lambda peer, pose=e.pose, stamp=t, v=e.v:
                           peer.loop.on_peer_estimate(self.name, stamp, pose, v))
            self._send('odometry', now,
                       lambda arrived, pose=e.pose, stamp=t: self.loop.on_estimate(
                           pose, stamp, arrived))

    def _poll(self, t: float) -> None:
        self._publish(self.estimator_loop.poll(_ns(t)), t)

    # --- the controller ------------------------------------------------------------------

    def _control_tick(self, t: float) -> None:
        tick = self.loop.tick(t)
        u = tick.u.copy()
        self.log.commands.add(t, u)
        if tick.info is not None:
            info = tick.info
            self.log.steps.add(t, (info.solve_time, info.max_slack, info.fallback_steps,
                                   info.status))
            self.log.compute.add(t, info.solve_time)
            if info.mode:
                self.log.modes.add(t, info.mode)
        if tick.reference is not None:
            self.log.references.add(t, tick.reference)
        plan = tick.predicted
        if len(plan) and tick.info.predicted_dt > 0.0:
            times = t + tick.info.predicted_dt * np.arange(len(plan))
            self._to_peers(t, lambda peer: peer.loop.on_peer_plan(self.name, times, plan))
        self._send('cmd_plant', t, lambda now: self.plant_loop.on_command(u, now))
        if self.estimator_loop is not None:
            self._send('cmd_estimator', t,
                       lambda now: self.estimator_loop.on_command(u, None, _ns(now)))


#: The simulated clock's reading at the run's t = 0 [s]: a ROS stamp of 0 means "not set".
EPOCH = 1000.0


def _ns(t: float) -> int:
    """Return simulated seconds as the integer-nanosecond stamp the estimator loop sees."""
    return int(round((t + EPOCH) * NS))


def _seconds(ns: int) -> float:
    """Return a stamp of :func:`_ns` as simulated seconds."""
    return (ns - int(EPOCH * NS)) / NS


class Fleet:
    """Robots in one world on one clock (module text): namespace -> its :class:`Simulation`."""

    def __init__(self, robots: dict[str, Simulation]) -> None:
        """Join ``robots`` (built for the same duration) into one world."""
        self.robots = robots
        self.events = Events()
        for name, sim in robots.items():
            sim.name, sim.events = name, self.events
            sim.peers = [other for other in robots.values() if other is not sim]

    def run(self) -> dict[str, SimResult]:
        """Run every robot to the end; return each one's samples."""
        for sim in self.robots.values():
            sim.start()
        self.events.run()
        return {name: sim.finish() for name, sim in self.robots.items()}

"""
The simulated P3-AT: true state, actuator noise (11)-(14), sensors (7)-(10), collisions.

The plant integrates the unicycle (1) with RK4 at its own rate under a zero-order hold of the
commanded control, clipped to the P3-AT's bounds (15).  The real control deviates from the
command as in (11)-(14): a standard-normal draw is held for one sample ``dt`` and scaled by
the standard deviations of (14) at the current command, so the noise matches the model the
estimators use whatever the integration rate.  Sensors give the heading and, for every
configured landmark within range and field of view, range and bearing with Table I noise;
with ``sensors.clutter`` a fraction of those returns is clutter: half of it a wrong range
(uniform from 0 to twice the true one), half another landmark's id (a wrong association).

Obstacles (18) move at their constant velocities: obstacle ``i`` listed at ``p_o,i`` is at
``p_o,i + v_o,i (t - t_0)`` at plant time ``t``, where ``t_0`` is when the list was set (0 at
the start; the time of a runtime change after one, so a moved obstacle moves on from where it
was put).  Collisions and clearances are taken against the obstacles where they are at each
integration step, so an obstacle that runs into a standing robot is a collision too.  The
laser (:mod:`p3at_nmpc.perception.laser`) casts its rays at them there as well, and at the
other robots of a shared world (:mod:`p3at_nmpc.peers`, ``world.peers``), whose contacts
with this one are counted apart (``robot_collisions``).

Independent random streams (actuator, sensors, laser, clutter) are spawned from one seed, so that
changing what is measured never changes the path the robot's wheels take (common random
numbers across the paper's four cases), and turning the laser on or off changes no other
draw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import param, SharedConfig
from .interfaces import Measurement
from .model import landmark_measurement_np, MotionNoise, rk4_np, wrap_angle
from .obstacles import clearance, Obstacle, obstacles_from_config
from .peers import Peers
from .perception.laser import laser_pose, LaserConfig, ray_distances, scan_ranges

__all__ = ['PlantConfig', 'ClockConfig', 'Plant']

#: The children of ``SeedSequence(seed)`` and what they draw: 0 actuator, 1 sensors, 2 the
#: in-process transport (:mod:`p3at_nmpc.loop.simulation`), 3 the laser, 4 the in-process
#: transport of the scans, 5 the clutter (``sensors.clutter``).
_ACTUATOR, _SENSORS, _LASER, _CLUTTER = 0, 1, 3, 5


@dataclass(frozen=True)
class PlantConfig:
    """Parameters of the simulated P3-AT that only the plant reads."""

    rate: float = param(100.0, 'integration rate of the true state [Hz]; at most 1 kHz, what '
                        'the node sustains beside the whole system on 2 cores (measured '
                        '81-99 % of 1 kHz, 57-99 % of 2 kHz)', lo=1.0, hi=1000.0,
                        runtime=False)
    cmd_vel_timeout: float = param(
        0.5, 'no valid cmd_vel for this long stops the robot [s] (a P3-AT driver watchdog)',
        lo=0.0, lo_open=True, hi=60.0)
    max_range: float = param(0.0, 'landmarks farther than this are not seen [m]; 0: no limit',
                             name='sensors.max_range', lo=0.0, hi=1e4)
    field_of_view: float = param(
        6.283185307179586, 'landmarks outside +-fov/2 of the heading are not seen [rad]',
        name='sensors.field_of_view', lo=0.0, lo_open=True, hi=6.283185307179586)
    sensors_enabled: bool = param(True, 'publish sensor data (false: the sensors fall silent)',
                                  name='sensors.enabled')
    clutter: float = param(
        0.0, 'fault injection: this fraction of the landmark returns is clutter, half a wrong '
        'range (uniform in 0 to twice the true one), half the id of another landmark',
        name='sensors.clutter', lo=0.0, hi=1.0)
    actuator_scale: tuple[float, ...] = param(
        (1.0, 1.0), 'fault injection: the real [v, w] is scaled by this (a slipping wheel)',
        name='faults.actuator_scale', length=2, lo=-10.0, hi=10.0)
    actuator_bias: tuple[float, ...] = param(
        (0.0, 0.0), 'fault injection: and offset by this [m/s, rad/s]',
        name='faults.actuator_bias', length=2, lo=-5.0, hi=5.0)

    def substeps(self, dt: float) -> int:
        """Integration steps per sample ``dt`` at :attr:`rate` (at least one)."""
        return max(1, int(round(dt * self.rate)))


@dataclass(frozen=True)
class ClockConfig:
    """How the plant keeps time."""

    publish: bool = param(False, 'publish /clock and run on simulated time (others then set '
                                 'use_sim_time: true)', name='clock.publish', runtime=False)
    real_time_factor: float = param(1.0, 'simulated seconds per wall-clock second when '
                                         'clock.publish is true', name='clock.real_time_factor',
                                    lo=0.01, hi=100.0, runtime=False)


class Plant:
    """
    The true P3-AT of one run: seeded, deterministic for a given seed and command sequence.

    The same object serves :mod:`p3at_nmpc.loop.simulation` and ``plant_node``.
    """

    def __init__(self, shared: SharedConfig, config: PlantConfig = PlantConfig()) -> None:
        """Place the robot at ``shared.initial_pose`` with generators seeded by ``shared.seed``."""
        self.shared = shared
        self.config = config
        self.state = np.array(shared.initial_pose, dtype=float)
        self.t = 0.0
        self.landmarks = np.column_stack([shared.landmarks_x, shared.landmarks_y]).reshape(-1, 2)
        self.obstacles: tuple[Obstacle, ...] = obstacles_from_config(shared)
        self._obstacles_since = 0.0  # t_0 of the module text [s]
        self.noise = MotionNoise(tuple(shared.alpha))
        seeds = np.random.SeedSequence(shared.seed).spawn(_CLUTTER + 1)
        self._actuator_rng = np.random.default_rng(seeds[_ACTUATOR])
        self._sensor_rng = np.random.default_rng(seeds[_SENSORS])
        self._laser_rng = np.random.default_rng(seeds[_LASER])
        self._clutter_rng = np.random.default_rng(seeds[_CLUTTER])
        self._held_draw = np.zeros(2)
        self._draw_age = np.inf  # time since the held draw was taken [s]
        self.real_control = np.zeros(2)
        self.collisions = 0
        #: The other robots in this world (world.peers; none by default).
        self.peers = Peers(radius=shared.robot_radius)
        self.min_clearance = float(clearance(self.state[:2], self.obstacles))
        self._inside = self.min_clearance < 0.0

    def set_obstacles(self, obstacles: tuple[Obstacle, ...]) -> None:
        """
        Replace the obstacles (a runtime parameter change): they are there now, and move on.

        The same list again changes nothing (a change of another parameter does not put the
        moving obstacles back).
        """
        obstacles = tuple(obstacles)
        if obstacles != self.obstacles:
            self.obstacles = obstacles
            self._obstacles_since = self.t

    def obstacles_at(self, t: float) -> tuple[Obstacle, ...]:
        """Return the obstacles where they are at plant time ``t`` [s] (module text)."""
        if not self.obstacles_moving:
            return self.obstacles
        return tuple(o.moved(t - self._obstacles_since) for o in self.obstacles)

    @property
    def obstacles_now(self) -> tuple[Obstacle, ...]:
        """Return the obstacles where they are at the current plant time."""
        return self.obstacles_at(self.t)

    @property
    def obstacles_moving(self) -> bool:
        """Whether any obstacle moves."""
        return any(o.moving for o in self.obstacles)

    def clip(self, u_cmd: np.ndarray) -> np.ndarray:
        """Clip the command to the bounds (15); a non-finite command is refused."""
        u = np.asarray(u_cmd, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f'plant command must be two finite numbers, got {u_cmd!r}')
        s = self.shared
        return np.array([np.clip(u[0], s.v_min, s.v_max), np.clip(u[1], -s.w_max, s.w_max)])

    def step(self, u_cmd: np.ndarray, duration: float) -> float:
        """
        Advance the true state by ``duration`` [s] under the held command.

        Integrates at :attr:`PlantConfig.rate`; returns the minimum obstacle clearance [m]
        over the integration sub-steps (negative: inside an obstacle) and counts every entry
        into an obstacle as a collision.  The noise (14) vanishes with the command, so a
        stopped P3-AT does not creep.
        """
        u = self.clip(u_cmd)
        steps = self.config.substeps(duration)
        h = duration / steps
        worst = np.inf
        for _ in range(steps):
            self.real_control = self._real_control(u, h)
            self.state = rk4_np(self.state, self.real_control, h)
            self.state[2] = wrap_angle(self.state[2])
            self.t += h
            worst = min(worst, self._track_clearance())
        return float(worst)

    def _real_control(self, u: np.ndarray, h: float) -> np.ndarray:
        """Return the real control (11)-(12) for one integration step, with injected faults."""
        if self._draw_age >= self.shared.dt - 1e-9:
            self._held_draw = self._actuator_rng.standard_normal(2)
            self._draw_age = 0.0
        self._draw_age += h
        real = u + np.sqrt(self.noise.variances(u)) * self._held_draw
        return real * np.asarray(self.config.actuator_scale) + np.asarray(
            self.config.actuator_bias)

    def _track_clearance(self) -> float:
        d = float(clearance(self.state[:2], self.obstacles_now))
        inside = d < 0.0
        if inside and not self._inside:
            self.collisions += 1
        self._inside = inside
        self.min_clearance = min(self.min_clearance, d)
        self.peers.track(self.state, self.t)
        return d

    def measure(self, t: float | None = None) -> Measurement:
        """Take a noisy sensor sample (7)-(10) of the current true state, stamped ``t``."""
        s = self.shared
        t = self.t if t is None else t
        heading = wrap_angle(self.state[2] + s.sigma_heading * self._sensor_rng.standard_normal())
        if len(self.landmarks) == 0:
            return Measurement(t=t, heading=heading)
        true = landmark_measurement_np(self.state, self.landmarks)
        n = len(self.landmarks)
        ranges = true[:, 0] + s.sigma_range * self._sensor_rng.standard_normal(n)
        bearings = wrap_angle(true[:, 1] + s.sigma_bearing * self._sensor_rng.standard_normal(n))
        seen = self._visible(true) & (ranges > 0.0)
        ids, ranges, bearings = np.flatnonzero(seen), ranges[seen], bearings[seen]
        if self.config.clutter > 0.0:
            ids, ranges = self._clutter(ids, ranges, n)
        return Measurement(t=t, heading=heading, landmark_ids=ids, ranges=ranges,
                           bearings=bearings)

    def _clutter(self, ids: np.ndarray, ranges: np.ndarray,
                 n: int) -> tuple[np.ndarray, np.ndarray]:
        """Return the returns with a ``sensors.clutter`` fraction made wrong (module text)."""
        rng, k = self._clutter_rng, len(ids)
        hit = rng.random(k) < self.config.clutter  # as many draws whatever is hit
        wrong_id = hit & (rng.random(k) < 0.5) & (n > 1)
        scale = rng.uniform(0.0, 2.0, k)
        other = (ids + rng.integers(1, max(n, 2), k)) % max(n, 1)
        return np.where(wrong_id, other, ids), np.where(hit & ~wrong_id, scale * ranges, ranges)

    def scan(self, laser: LaserConfig) -> np.ndarray:
        """
        Return the laser's ranges (REP-117) from the true pose, at the obstacles where they are.

        The laser is at ``sensors.scan.mount`` on the robot; the other robots of the world
        (:attr:`peers`) are discs of their footprint where they are; the noise comes from the
        laser's own stream (module text).
        """
        origin = laser_pose(self.state, self.shared.laser_mount)
        distances = ray_distances(origin, laser.angles,
                                  self.obstacles_now + self.peers.at(self.t))
        return scan_ranges(distances, laser, self._laser_rng)

    def _visible(self, true_range_bearing: np.ndarray) -> np.ndarray:
        c = self.config
        seen = np.abs(true_range_bearing[:, 1]) <= 0.5 * c.field_of_view + 1e-12
        if c.max_range > 0.0:
            seen &= true_range_bearing[:, 0] <= c.max_range
        return seen

    def velocity(self) -> np.ndarray:
        """Return the true body velocity ``[v, w]`` over the last integration step."""
        return self.real_control.copy()

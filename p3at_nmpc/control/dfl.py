"""
Dynamic feedback linearisation (24) with the obstacle detour of Fig. 2 (section IV.B).

The law (24) on the reference position ``(xr, yr)`` and its derivatives::

    nu1 = xr'' + kp (xr - x) + kd (xr' - x'),   nu2 = yr'' + kp (yr - y) + kd (yr' - y')
    xi' = nu1 cos(theta) + nu2 sin(theta),      v = xi,
    w = (nu2 cos(theta) - nu1 sin(theta)) / xi

with the robot's velocity ``(x', y') = xi (cos theta, sin theta)`` and the compensator state
``xi`` started at the reference speed ``vr`` of the first sample (``xi(0) = vr(0)``).  The
compensator is integrated with the time that really passed between samples (explicit Euler,
``xi'`` held over the sample).  Guard and bounds: ``xi`` is kept in
``[max(v_min, xi_min), v_max]`` (which also stops it winding up against the bound), so the
division never comes near zero and ``v`` meets (15); ``w`` is clipped to ``+-w_max``.  The
law drives forward only, as the paper's bounds ``0 <= v`` do.  A pose or time that is not
finite or out of range (:func:`.guards.valid_input`) gets zero velocity and the status
``invalid_input``.

Near an obstacle the reference is replaced by the detour of Fig. 2, planned from the robot's
state (:mod:`.detour`): when the robot comes within ``r_o + d1 + d2`` of an obstacle that
stands in its way, the law tracks a path from where the robot is, with its velocity, in to the
circle of radius ``r_o + d1`` (never inside the inflated obstacle ``r_o (1 + eps)`` that the
loop's safety check keeps the robot out of), round it and out to the nominal reference, which
it rejoins on time.  One detour is followed at a time; it is planned again from the robot's
state when the robot, lagging (slowed by the safety check, say), has the obstacle between
itself and the detour's point.  ``ControlInfo.reference`` stays the nominal reference
(docs/design.md, section 4); ``active_detour`` says when the detour is tracked.  With the
paper's gains the loop is lightly damped (damping ratio kd / (2 sqrt(kp)) = 0.29), so the robot
overshoots the detour circle inwards by some centimetres.

The loop's safety check may slow a command (:mod:`.safety`); :meth:`DflController.applied`
then sets ``xi`` to the speed really sent, so that the compensator does not wind up.

For the hybrid (:mod:`.hybrid`): :meth:`DflController.take_over` continues from the command
another controller sent (``xi`` = its speed, no step in ``v``) along a rejoin path from the
robot's state to the nominal (:class:`.detour.Rejoin`; a detour, if one becomes due, comes
first), and
:meth:`DflController.predict` simulates the DFL-controlled robot over a horizon (the NMPC's
warm start), leaving the controller as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Sequence

import numpy as np

from .detour import Detour, needs_detour, plan_detour, plan_rejoin, Rejoin, segment_distance
from .guards import valid_input
from ..config import param, SharedConfig
from ..interfaces import ControlInfo
from ..model import rk4_np
from ..obstacles import Obstacle, obstacles_from_config, same_obstacles
from ..trajectory import make_trajectory, Trajectory

__all__ = ['DflConfig', 'DflController']


@dataclass(frozen=True)
class DflConfig:
    """Parameters of the DFL law (24) and of the detour of Fig. 2."""

    kp: float = param(1.5, 'proportional gain kp1 = kp2 of (24)', lo=0.0, lo_open=True,
                      hi=1000.0)
    kd: float = param(0.7, 'derivative gain kd1 = kd2 of (24)', lo=0.0, hi=1000.0)
    xi_min: float = param(0.05, 'guard: the compensator state xi (= v) stays above this, '
                          'since w divides by it [m/s]: from 1 mm/s (below, w overflowed at '
                          'large gains)', lo=1e-3, hi=1.0)
    detour_d1: float = param(0.2, 'd1 of Fig. 2: the detour circle lies this far outside '
                             'the obstacle surface [m]', lo=0.0, hi=100.0)
    detour_d2: float = param(0.5, 'd2 of Fig. 2: the detour starts where the robot comes '
                             'within r_o + d1 + d2 of the centre of an obstacle in its way [m]',
                             lo=0.0, lo_open=True, hi=100.0)


class DflController:
    """The DFL law (24) with the Fig. 2 detour: ``compute(x_hat, t) -> (u, info)``."""

    def __init__(self, config: DflConfig, trajectory: Trajectory,
                 obstacles: Sequence[Obstacle] = (),
                 limits: tuple[float, float, float] = (0.0, 2.0, 2.0)) -> None:
        """Track ``trajectory`` round ``obstacles`` within ``limits`` (v_min, v_max, w_max)."""
        self.config = config
        self.trajectory = trajectory
        self.limits = tuple(float(v) for v in limits)
        self.obstacles: tuple[Obstacle, ...] = tuple(obstacles)
        self.reset()

    @classmethod
    def from_shared(cls, config: DflConfig, shared: SharedConfig) -> 'DflController':
        """Build from the shared configuration: its trajectory, obstacles and limits."""
        return cls(config, make_trajectory(shared), obstacles_from_config(shared),
                   (shared.v_min, shared.v_max, shared.w_max))

    def reset(self) -> None:
        """Restart: ``xi`` is set from the reference speed at the next sample."""
        self._xi: float | None = None
        self._xi_dot = 0.0
        self._t: float | None = None
        self.detour: Detour | None = None
        self._detoured: Obstacle | None = None  # the obstacle of the detour
        self.rejoin: Rejoin | None = None

    def update_config(self, config: DflConfig) -> None:
        """Apply a runtime change of the gains, the guard or the detour sizes."""
        if (config.detour_d1, config.detour_d2) != (self.config.detour_d1,
                                                    self.config.detour_d2):
            self.detour = None
        self.config = config

    def summary(self) -> str:
        """One line for the log: gains and detour sizes."""
        c = self.config
        return (f'DFL kp = {c.kp:g}, kd = {c.kd:g}, detour d1 = {c.detour_d1:g} m, '
                f'd2 = {c.detour_d2:g} m, {len(self.obstacles)} obstacles')

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Track ``trajectory`` from the next sample on: ``xi`` (the speed) is kept."""
        self.trajectory = trajectory
        self._t = None  # its time starts afresh
        self.detour = None
        self._detoured = None
        self.rejoin = None

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """
        Replace the obstacles; a detour in progress is dropped unless its obstacle stays.

        It stays when it is still there, moved a little (a perceived obstacle refined from
        scan to scan, a moving one on its way).
        """
        self.obstacles = tuple(obstacles)
        kept = None
        if self.detour is not None and self._detoured is not None:
            kept = next((o for o in self.obstacles
                         if same_obstacles((self._detoured,), (o,))), None)
        if kept is None:
            self.detour = None
        self._detoured = kept

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Return the command ``[v, w]`` for pose ``x_hat`` at trajectory time ``t`` [s]."""
        start = time.perf_counter()
        x_hat = np.asarray(x_hat, dtype=float).reshape(-1)
        if not valid_input(x_hat, t):
            info = ControlInfo(status='invalid_input')
            info.solve_time = time.perf_counter() - start
            return np.zeros(2), info
        ref = self.trajectory(t)
        reference = np.array([ref.x, ref.y, ref.theta, ref.v, ref.w], dtype=float)
        v_min, v_max, w_max = self.limits
        lo = max(v_min, self.config.xi_min)
        if self._xi is None:
            self._xi = float(ref.v)
        elif self._t is not None and t > self._t:
            self._xi += (t - self._t) * self._xi_dot
        self._xi = min(max(self._xi, lo), v_max)
        self._t = t
        position, velocity, acceleration = self._target(t, ref, x_hat)
        x, y, theta = x_hat
        c, s = np.cos(theta), np.sin(theta)
        kp, kd = self.config.kp, self.config.kd
        nu1 = acceleration[0] + kp * (position[0] - x) + kd * (velocity[0] - self._xi * c)
        nu2 = acceleration[1] + kp * (position[1] - y) + kd * (velocity[1] - self._xi * s)
        xi_dot = nu1 * c + nu2 * s
        w = (nu2 * c - nu1 * s) / self._xi
        status = 'ok'
        if math.isfinite(xi_dot) and math.isfinite(w):
            self._xi_dot = xi_dot
            u = np.array([self._xi, min(max(w, -w_max), w_max)])
        else:  # cannot happen for poses within range; never pass a NaN on
            self._xi_dot = 0.0
            status, u = 'nonfinite', np.zeros(2)
        info = ControlInfo(status=status, reference=reference,
                           active_detour=self.detour is not None)
        info.solve_time = time.perf_counter() - start
        return u, info

    def applied(self, u: np.ndarray) -> None:
        """Take the command the loop really sent (the safety check slowed it): ``xi = v``."""
        v_min, v_max, _ = self.limits
        self._xi = min(max(float(u[0]), v_min, self.config.xi_min), v_max)

    def take_over(self, u: np.ndarray, pose: np.ndarray, t: float, rejoin: float) -> None:
        """
        Continue from the command ``u`` another controller sent at ``t``: ``xi = v``.

        The compensator starts at rest (``xi' = 0`` until the next sample), without a detour,
        and tracks a :class:`.detour.Rejoin` from ``pose`` at that speed to the nominal
        ``rejoin`` seconds on (0: the nominal at once), so that the next :meth:`compute` at
        ``t`` commands the same ``v`` and starts on its target.
        """
        self.applied(u)
        self._xi_dot = 0.0
        self._t = float(t)
        self.detour = None
        self._detoured = None
        self.rejoin = None
        if rejoin > 0.0:
            heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
            self.rejoin = plan_rejoin(np.asarray(pose[:2], dtype=float), self._xi * heading,
                                      self._nominal, t, rejoin)

    def predict(self, pose: np.ndarray, t: float, h: float,
                steps: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Simulate the DFL-controlled robot (1) from ``pose`` at ``t``, ``steps`` intervals of ``h``.

        The law (its detour included: a warm start that goes round the obstacle) is sampled
        once an interval, its command held over it (RK4, two steps).  Returns the poses at the
        interval ends (``steps + 1``, 3), heading unwrapped, and the commands (``steps``, 2);
        the controller's state is the same afterwards as before.  (Sampled at the control
        period instead, the prediction of 5 s cost three times as much for an NMPC start no
        closer to the DFL's command.)
        """
        saved = (self._xi, self._xi_dot, self._t, self.detour, self._detoured, self.rejoin)
        poses = np.empty((steps + 1, 3))
        controls = np.empty((steps, 2))
        x = np.array(pose, dtype=float).reshape(3)
        poses[0] = x
        try:
            for k in range(steps):
                controls[k], _ = self.compute(x, t + k * h)
                x = rk4_np(x, controls[k], h, 2)
                poses[k + 1] = x
        finally:
            (self._xi, self._xi_dot, self._t, self.detour, self._detoured,
             self.rejoin) = saved
        return poses, controls

    def _target(self, t: float, ref, pose: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the point (24) tracks at ``t``: the detour's, the rejoin's or the nominal."""
        d1, d2 = self.config.detour_d1, self.config.detour_d2
        robot = pose[:2]
        heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
        if self.detour is not None and t > self.detour.t2:
            self.detour = None
        if self.detour is not None:
            target = self.detour.point(t)
            o = self._detoured
            if segment_distance(robot, target[0], o.center) < o.radius + 0.5 * max(
                    d1, o.backoff):
                self.detour = None  # the robot lags: plan again from where it is
            else:
                return target
        if self.rejoin is not None and t > self.rejoin.t2:
            self.rejoin = None
        rejoining = self.rejoin.point(t) if self.rejoin is not None else None
        nominal = (rejoining[0] if rejoining is not None else
                   np.array([ref.x, ref.y], dtype=float))
        speed = max(float(ref.v), self.config.xi_min)
        for obstacle in sorted(self.obstacles, key=lambda o: np.hypot(*(robot - o.center))):
            gap = max(d1, obstacle.backoff)  # never inside the inflated obstacle
            if needs_detour(obstacle, robot, nominal, self._nominal, t, gap, d2, speed):
                self.detour = plan_detour(obstacle, robot, self._xi * heading, self._nominal,
                                          t, gap, d2, speed)
                if self.detour is not None:
                    self._detoured = obstacle
                    self.rejoin = None
                    return self.detour.point(t)
        if rejoining is not None:
            return rejoining
        return (nominal, np.array([ref.dx, ref.dy], dtype=float),
                np.array([ref.ddx, ref.ddy], dtype=float))

    def _nominal(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal reference positions and velocities (K, 2) at ``times``."""
        r = self.trajectory(times)
        return np.stack([r.x, r.y], axis=-1), np.stack([r.dx, r.dy], axis=-1)

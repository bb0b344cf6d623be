"""
The paper's proposed hybrid: DFL (24) in free space, NMPC (23) near obstacles, bumpless.

The conclusion of the paper: "the fast DFL approach can be used for no-obstacle environment
and the control law can be switched to smooth NMPC in the presence of obstacles".  The
:class:`HybridController` holds one of each, built at start-up (the NMPC's solver compiled,
and called once, so that the first switch costs what every other sample does), and at every
sample:

1. judges by the rule of :mod:`.switching` whether an obstacle -- known, perceived in the
   scan, or a peer robot, whatever the loop gives it -- matters within the NMPC's horizon,
   with hysteresis in distance and time;
2. on a switch, hands over without a bump:

   - DFL -> NMPC: the NMPC's iteration is warm-started from the DFL-controlled robot predicted
     over the horizon (:meth:`.DflController.predict`, :meth:`.NmpcController.warm_start`), not
     from the reference or from zero, so that its first plan continues what the robot does;
   - NMPC -> DFL: the DFL's compensator state ``xi`` is set from the speed just commanded
     (:meth:`.DflController.take_over`), so that ``v`` continues, and the DFL first tracks a
     path from the robot's state back to its reference (``hybrid.rejoin_time``; the NMPC
     leaves the robot some decimetres behind its reference past an obstacle, which the
     lightly damped DFL would otherwise take up in an overshooting transient of seconds);

3. runs the controller of the mode, and, from a switch until the new controller's command is
   reached, limits the command's change per sample to ``limits.a_max dt`` in ``v`` and
   ``hybrid.w_accel_max dt`` in ``w`` (the P3-AT's TransAccel and RotAccel; both commands meet
   the bounds (15), and so does every step between them).  With the warm start and ``xi`` the
   limit rarely acts (it is there for what they cannot hand over: the DFL's ``w`` follows its
   own law).  While it acts in DFL mode the DFL is told the command sent (``xi = v``).

Both controllers always have the obstacles and the trajectory.  ``ControlInfo`` is the
controller's of the mode with ``mode`` set (``dfl`` or ``nmpc``) and ``solve_time`` the
whole step (the rule included); the loop counts the switches and the time in each mode
(:mod:`p3at_nmpc.loop.modes`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Any, Sequence

import numpy as np

from .dfl import DflConfig, DflController
from .nmpc import NmpcConfig, NmpcController
from .switching import DFL, ModeSwitch, NMPC, ObstacleGap, Thresholds
from ..config import ConfigError, param, SharedConfig
from ..interfaces import ControlInfo
from ..obstacles import Obstacle
from ..trajectory import Trajectory

__all__ = ['HybridConfig', 'HybridController', 'TransferLimit']


@dataclass(frozen=True)
class HybridConfig:
    """The switching rule of :mod:`.switching` and the bumpless transfer."""

    lookahead: float = param(
        2.0, 'an obstacle matters when the reference, or the robot carried along with it, '
        'comes within engage_distance of its inflated circle within this time ahead (within '
        "the NMPC's horizon T_H = 5 s: its plan sees the rest at once) [s]",
        name='hybrid.lookahead', lo=0.0, hi=60.0)
    engage_distance: float = param(
        0.2, 'DFL -> NMPC as soon as an obstacle matters: the gap to its inflated circle '
        'r_o (1 + eps) within the lookahead below this [m]', name='hybrid.engage_distance',
        lo=0.0, hi=100.0)
    release_distance: float = param(
        0.4, 'NMPC -> DFL only once the gap is above this (>= engage_distance: the '
        'hysteresis band) [m]', name='hybrid.release_distance', lo=0.0, hi=100.0)
    rejoin_time: float = param(
        2.0, 'NMPC -> DFL: the DFL first tracks a path from the robot to its reference this '
        'long (the NMPC leaves the robot behind it past an obstacle); 0: the reference at '
        'once [s]', name='hybrid.rejoin_time', lo=0.0, hi=60.0)
    min_dwell: float = param(
        2.0, 'NMPC -> DFL only after the NMPC ran this long (at most 120 / min_dwell '
        'switches a minute) [s]', name='hybrid.min_dwell', lo=0.0, hi=3600.0)
    w_accel_max: float = param(
        1.745, "from a switch until the new controller's command is reached, w changes by at "
        "most this per second (the P3-AT's RotAccel, 100 deg/s^2; v by limits.a_max) "
        '[rad/s^2]', name='hybrid.w_accel_max', lo=0.0, lo_open=True, hi=100.0)

    def __post_init__(self) -> None:
        """Check that the hysteresis band is not inverted."""
        if self.release_distance < self.engage_distance:
            raise ConfigError(
                f"parameter 'hybrid.release_distance' = {self.release_distance:g} is below "
                f"'hybrid.engage_distance' = {self.engage_distance:g}: allowed at least "
                'engage_distance')


class TransferLimit:
    """The command's rate limit from a switch until the new controller's command is reached."""

    def __init__(self, dv: float, dw: float) -> None:
        """Allow ``dv`` [m/s] and ``dw`` [rad/s] of change per sample."""
        self.step = np.array([dv, dw], dtype=float)
        self.active = False
        self.limited_steps = 0  # samples on which the limit changed the command

    def __call__(self, last: np.ndarray | None, u: np.ndarray) -> np.ndarray:
        """Return ``u``, or, while active, ``u`` within a step of ``last``."""
        if not self.active or last is None:
            self.active = False
            return u
        change = u - last
        if np.all(np.abs(change) <= self.step):
            self.active = False  # reached: the new controller runs on its own
            return u
        self.limited_steps += 1
        return last + np.clip(change, -self.step, self.step)


class HybridController:
    """DFL (24) in free space, NMPC (23) near obstacles: ``compute(x_hat, t) -> (u, info)``."""

    def __init__(self, config: HybridConfig, nmpc: NmpcController, dfl: DflController,
                 dt: float, a_max: float) -> None:
        """
        Switch between ``nmpc`` and ``dfl`` (which share a trajectory) sampled every ``dt``.

        ``a_max`` [m/s^2] limits the speed's change after a switch.  The NMPC is called once
        here (from its reference, then reset), so that its first real sample is not slower.
        """
        self.nmpc = nmpc
        self.dfl = dfl
        self.dt = float(dt)
        self.a_max = float(a_max)
        self.trajectory = nmpc.trajectory
        self.obstacles: tuple[Obstacle, ...] = nmpc.obstacles
        self.switch = ModeSwitch(self._thresholds(config))
        self.gap = ObstacleGap(self.switch.thresholds.lookahead, self.switch.thresholds.step)
        self.gap.set_obstacles(self.obstacles)
        self.limit = TransferLimit(self.a_max * self.dt, config.w_accel_max * self.dt)
        self.config = config
        start = self.trajectory(0.0)
        nmpc.compute(np.array([start.x, start.y, start.theta]), 0.0)
        self.reset()

    @classmethod
    def from_shared(cls, config: HybridConfig, shared: SharedConfig, nmpc: NmpcConfig,
                    dfl: DflConfig) -> 'HybridController':
        """Build both controllers from the shared configuration (trajectory, obstacles, limits)."""
        return cls(config, NmpcController.from_shared(nmpc, shared),
                   DflController.from_shared(dfl, shared), shared.dt, shared.a_max)

    def _thresholds(self, config: HybridConfig) -> Thresholds:
        lookahead = min(config.lookahead, 1e3)
        return Thresholds(lookahead, min(self.dt, self.nmpc.ocp.spec.horizon_dt),
                          config.engage_distance, config.release_distance, config.min_dwell)

    # --- what the loop asks of a controller ------------------------------------------------

    @property
    def mode(self) -> str | None:
        """Return the law of the last sample, ``dfl`` or ``nmpc`` (None before the first)."""
        return self.switch.mode

    @property
    def max_obstacles(self) -> int:
        """Return how many obstacles the NMPC takes (the hybrid takes as many)."""
        return self.nmpc.max_obstacles

    @property
    def max_fallback_steps(self) -> int | None:
        """Return the NMPC's limit in NMPC mode (None in DFL mode: no fallback there)."""
        return self.nmpc.max_fallback_steps if self.mode == NMPC else None

    @property
    def blocked(self) -> Any:
        """Return why the NMPC stopped the robot (None in DFL mode)."""
        return self.nmpc.blocked if self.mode == NMPC else None

    def slack_beyond_backoff(self) -> tuple[float, float, int]:
        """Return the NMPC's last slack beyond its back-off (:meth:`.NmpcController`'s)."""
        return self.nmpc.slack_beyond_backoff()

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Give both controllers the obstacles (ValueError beyond the NMPC's slots)."""
        self.nmpc.set_obstacles(obstacles)
        self.dfl.set_obstacles(obstacles)
        self.obstacles = self.nmpc.obstacles
        self.gap.set_obstacles(self.obstacles)

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Give both controllers a new reference from the next sample on."""
        self.trajectory = trajectory
        self.nmpc.set_trajectory(trajectory)
        self.dfl.set_trajectory(trajectory)

    def update_config(self, config: HybridConfig | NmpcConfig | DflConfig) -> None:
        """Apply a runtime change of the rule, of the NMPC's or of the DFL's parameters."""
        if isinstance(config, NmpcConfig):
            self.nmpc.update_config(config)
        elif isinstance(config, DflConfig):
            self.dfl.update_config(config)
        else:
            self.switch.thresholds = th = self._thresholds(config)
            self.gap.set_grid(th.lookahead, th.step)
            self.limit.step[1] = config.w_accel_max * self.dt
            self.config = config

    def reset(self) -> None:
        """Restart both controllers; the next sample chooses the mode afresh."""
        self.nmpc.reset()
        self.dfl.reset()
        self.switch.reset()
        self.limit.active = False
        self._last: np.ndarray | None = None
        self._t: float | None = None

    def applied(self, u: np.ndarray) -> None:
        """Take the command the loop really sent (slowed by the safety check)."""
        self._last = np.array(u, dtype=float)
        if self.mode == DFL:
            self.dfl.applied(u)

    def summary(self) -> str:
        """One line for the log: both controllers and the rule."""
        c = self.config
        return (f'hybrid: {self.dfl.summary()} in free space, {self.nmpc.summary()} within '
                f'{c.lookahead:g} s of an obstacle (engage {c.engage_distance:g} m, release '
                f'{c.release_distance:g} m after {c.min_dwell:g} s, rejoining in '
                f'{c.rejoin_time:g} s)')

    # --- the step ------------------------------------------------------------------------

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Return the command ``[v, w]`` for pose ``x_hat`` at trajectory time ``t`` [s]."""
        start = time.perf_counter()
        pose = np.asarray(x_hat, dtype=float).reshape(-1)
        if pose.shape == (3,) and np.all(np.isfinite(pose)) and math.isfinite(t):
            self._choose(pose, float(t))
        active = self.nmpc if self.mode == NMPC else self.dfl
        u, info = active.compute(x_hat, t)
        if info.status != 'invalid_input':
            u = self.limit(self._last, np.asarray(u, dtype=float))
            if self.mode == DFL and self.limit.active:
                self.dfl.applied(u)
            self._last = u.copy()
        info.mode = self.mode or DFL
        info.solve_time = time.perf_counter() - start
        return u, info

    def _choose(self, pose: np.ndarray, t: float) -> None:
        """Move the mode by the rule; hand over on a switch (module text, step 2)."""
        gap = self.gap(self.trajectory, pose, t)
        elapsed = t - self._t if self._t is not None else 0.0
        self._t = t
        if not self.switch.update(gap, elapsed):
            return
        self.limit.active = self._last is not None
        if self.mode == NMPC:
            spec = self.nmpc.ocp.spec
            X, U = self.dfl.predict(pose, t, spec.horizon_dt, spec.horizon_steps)
            self.nmpc.warm_start(X, U, t)
        else:
            self.dfl.take_over(self._last if self._last is not None else np.zeros(2), pose, t,
                               self.config.rejoin_time)

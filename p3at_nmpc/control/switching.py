"""
The hybrid's switching rule: when an obstacle matters, and the hysteresis that keeps it calm.

The paper's conclusion: run the fast DFL (24) where there is no obstacle and the NMPC (23)
in the presence of obstacles.  "Presence" is read as *within the NMPC's horizon*: the NMPC
must see an obstacle a whole horizon ahead to plan round it smoothly, and beyond that it
plans exactly what the DFL does, the reference.

What matters.  At a sample ``t`` the rule looks at the points where the robot will be over
``lookahead`` seconds (by default the NMPC's horizon T_H), on a grid of ``step`` seconds:

- the nominal reference ``r(t + tau)`` (the DFL's detour is not looked at: with the rule, the
  DFL never comes near enough to an obstacle to start one);
- the robot carried along with it, ``p + r(t + tau) - r(t)``, so that a robot off its
  reference (the start, a lag after a stop) is judged where it is, not where it should be.

Each obstacle is taken where it will be at ``t + tau`` (a moving one, perceived or a peer
robot, at its constant velocity).  The *gap* is the least distance of those points from the
inflated circles ``r_o (1 + eps)`` that (19) keeps the robot out of (negative inside).

Hysteresis (:class:`ModeSwitch`), in distance and in time:

- DFL -> NMPC as soon as the gap is below ``engage_distance``; never delayed, since the NMPC
  is the one that avoids;
- NMPC -> DFL once the gap is above ``release_distance`` (>= ``engage_distance``) and the NMPC
  has run for ``min_dwell`` seconds.

So a robot whose gap wanders within the band ``[engage_distance, release_distance]`` never
switches, and one whose gap crosses the whole band back and forth hands back to the DFL at
most once per ``min_dwell``: at most ``120 / min_dwell`` switches a minute whatever the noise.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from ..obstacles import Obstacle
from ..trajectory import Trajectory

__all__ = ['DFL', 'NMPC', 'MODES', 'Thresholds', 'ObstacleGap', 'ModeSwitch']

DFL, NMPC = 'dfl', 'nmpc'
#: The modes, as the diagnostics name them.
MODES = (DFL, NMPC)


@dataclass(frozen=True)
class Thresholds:
    """The rule's numbers (module text); distances [m], times [s]."""

    lookahead: float
    step: float
    engage_distance: float
    release_distance: float
    min_dwell: float


class ObstacleGap:
    """
    The gap of the module text, on a grid of ``step`` seconds over ``lookahead``.

    The obstacles' centres, velocities and inflated radii are kept as arrays between samples
    (:meth:`set_obstacles`), so that a sample costs one evaluation of the reference and a
    few array operations.
    """

    def __init__(self, lookahead: float, step: float) -> None:
        """Look ``lookahead`` seconds ahead every ``step`` seconds (0: at the sample only)."""
        self.set_grid(lookahead, step)
        self.set_obstacles(())

    def set_grid(self, lookahead: float, step: float) -> None:
        """Take a new lookahead and step [s]."""
        self.taus = (np.arange(0.0, lookahead + 0.5 * step, step) if lookahead > 0.0
                     else np.zeros(1))
        self._taus = np.concatenate([self.taus, self.taus])[:, None]  # reference, robot

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Take the obstacles (each where it is now, with its velocity or its path)."""
        self._obstacles = tuple(obstacles)
        self._centres = np.array([[o.x, o.y] for o in obstacles]).reshape(-1, 2)
        self._velocities = np.array([[o.vx, o.vy] for o in obstacles]).reshape(-1, 2)
        self._radii = np.array([o.inflated_radius for o in obstacles])
        self._moving = bool(np.any(self._velocities != 0.0))
        self._paths = any(o.path for o in obstacles)  # another robot's plan

    def __call__(self, trajectory: Trajectory, pose: np.ndarray, t: float) -> float:
        """
        Return the gap at ``t`` for the robot at ``pose`` on ``trajectory`` [m].

        ``inf`` without obstacles; NaN for a reference that is not finite.
        """
        if not len(self._radii):
            return math.inf
        xr, yr = trajectory.positions(t + self.taus)
        x = np.concatenate([xr, xr + (float(pose[0]) - float(xr[0]))])[:, None]
        y = np.concatenate([yr, yr + (float(pose[1]) - float(yr[0]))])[:, None]
        cx, cy = self._centres[:, 0], self._centres[:, 1]
        if self._paths:  # (2 K, obstacles): each where its path or velocity takes it
            centres = np.stack([o.centres(self._taus[:, 0]) for o in self._obstacles], axis=1)
            cx, cy = centres[..., 0], centres[..., 1]
        elif self._moving:  # (2 K, obstacles): each where it will be
            cx = cx + self._taus * self._velocities[:, 0]
            cy = cy + self._taus * self._velocities[:, 1]
        return float((np.hypot(x - cx, y - cy) - self._radii).min())


class ModeSwitch:
    """The mode of the hybrid, moved by the gap with hysteresis (module text)."""

    def __init__(self, thresholds: Thresholds) -> None:
        """Start without a mode: the first :meth:`update` chooses one by the gap alone."""
        self.thresholds = thresholds
        self.mode: str | None = None
        self._since = 0.0  # time spent in the mode [s]

    def reset(self) -> None:
        """Forget the mode: the next update chooses afresh."""
        self.mode = None
        self._since = 0.0

    def update(self, gap: float, elapsed: float) -> bool:
        """
        Take the sample's gap, ``elapsed`` seconds after the last; True: switched.

        The first sample chooses NMPC if the gap is below ``engage_distance`` (not a switch).
        A NaN gap (no finite reference) keeps the mode (DFL at the start).
        """
        th = self.thresholds
        if self.mode is None:
            self.mode = NMPC if gap < th.engage_distance else DFL
            self._since = 0.0
            return False
        self._since += max(elapsed, 0.0)
        if self.mode == DFL:
            switch = gap < th.engage_distance
        else:
            switch = gap > th.release_distance and self._since >= th.min_dwell
        if switch:
            self.mode = NMPC if self.mode == DFL else DFL
            self._since = 0.0
        return switch

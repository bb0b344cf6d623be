"""
The safety check that every controller's command passes: (19) over a short lookahead.

Whatever a controller asks for, the loop (:mod:`p3at_nmpc.loop.control_loop`) gives the
command to :meth:`SafetyCheck.check` before it is sent.  The check follows the arc that the
command ``(v, w)`` drives from the pose of the tick for ``lookahead`` seconds (the unicycle
(1) at a constant command: a segment, or an arc of a circle, whose least distance to each
obstacle's centre is found exactly) and asks (19) -- through
:func:`p3at_nmpc.obstacles.penetration` for the robot's own depth -- whether the arc takes
the robot into an inflated
obstacle ``r_o (1 + eps)`` by more than a tolerance (a quarter of that obstacle's back-off
``eps r_o``: the NMPC's plans run along the inflated circle, and the arc of a constant
command sags into it by millimetres while the plan turns), or, for a robot already deeper
than that, any deeper than it is: so no sequence of commands creeps into the obstacle.

If it does, the command is changed: its linear speed is scaled down, the angular rate kept,
to the largest of the scales 1, 0.8, ..., 0.2, 0.1, 0 whose arc passes the check.  Scale 0
always passes (turning on the spot moves no point of the robot's position), so a command is
never refused outright: the robot stops and turns, and drives on as soon as its heading
lets it.  The loop reports each change (``safety_interventions``, WARN with the obstacle and
the time to it) and tells the controller the command it really sent, so that a compensator
(the DFL's ``xi``) does not wind up against the check.

``lookahead`` covers the control period, the loop's latency and the stopping distance: at the
default 0.3 s and 0.5 m/s the robot would travel 15 cm, three times what it moves in one
period at dt = 0.1 s.  0 turns the check off.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from ..obstacles import Obstacle, penetration

__all__ = ['SafetyCheck', 'Intervention', 'SCALES']

#: The linear-speed scales tried, in order; the last (0) always passes.
SCALES = np.array([1.0, 0.8, 0.6, 0.4, 0.2, 0.1, 0.0])

#: Share of an obstacle's back-off ``eps r_o`` by which an arc may dip into it.
TOLERANCE_SHARE = 0.25


@dataclass(frozen=True)
class Intervention:
    """A command the check changed: why, and to what."""

    index: int  # in the check's obstacle list
    obstacle: Obstacle
    ahead: float  # when the unchanged arc would have gone too deep [s from now]
    scale: float  # the linear-speed scale applied

    def describe(self) -> str:
        """One line for a diagnostic message."""
        o = self.obstacle
        return (f'safety check slowed the command to {self.scale:g} of its speed: it would '
                f'enter obstacle {self.index} at ({o.x:.2f}, {o.y:.2f}) in {self.ahead:.2f} s')


class SafetyCheck:
    """Scale a command's speed until its arc keeps out of the inflated obstacles."""

    def __init__(self, lookahead: float, obstacles: Sequence[Obstacle] = ()) -> None:
        """Check arcs of ``lookahead`` seconds (0: off) against ``obstacles``."""
        self.lookahead = float(lookahead)
        self.set_obstacles(obstacles)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Take a new list of obstacles."""
        self.obstacles = tuple(obstacles)
        self._tolerance = np.array([TOLERANCE_SHARE * o.backoff for o in self.obstacles])
        self._inflated = np.array([o.inflated_radius for o in self.obstacles])
        self._centres = np.array([[o.x, o.y] for o in self.obstacles]).reshape(-1, 2)
        self._velocities = np.array([[o.vx, o.vy] for o in self.obstacles]).reshape(-1, 2)
        self._moving = np.flatnonzero(np.any(self._velocities != 0.0, axis=1))

    def check(self, pose: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, Intervention | None]:
        """Return the command to send for ``u`` at ``pose``, and the change made (None: none)."""
        v, w = float(u[0]), float(u[1])
        if self.lookahead <= 0.0 or not self.obstacles or v == 0.0:
            return u, None
        allowed = np.maximum(penetration(pose[:2], self.obstacles), self._tolerance)
        # The arc keeps out of depth `allowed` if it keeps (19) at the radius R - allowed.
        keep = self._inflated - allowed
        closest, when = _closest(pose, v * SCALES, w, self.lookahead, self._centres)
        if len(self._moving):
            j = self._moving
            closest[:, j], when[:, j] = _closest_moving(
                pose, v * SCALES, w, self.lookahead, self._centres[j], self._velocities[j])
        bad = closest < keep - 1e-12  # (scales, obstacles)
        if not bad[0].any():
            return u, None
        bad[-1] = False  # turning on the spot moves no point: it passes (whatever round-off)
        k = int(np.argmin(bad.any(axis=1)))  # the first scale that passes
        i = int(np.argmax(np.where(bad[0], keep - closest[0], -np.inf)))
        out = np.array([v * SCALES[k], w])
        return out, Intervention(i, self.obstacles[i], float(when[0, i]), float(SCALES[k]))


#: Instants of the lookahead at which an arc is checked against a moving obstacle.
MOVING_SAMPLES = 16


def _closest_moving(pose: np.ndarray, speeds: np.ndarray, w: float, lookahead: float,
                    centres: np.ndarray, velocities: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the least distance from each moving obstacle to each arc, and when, (S, n) each.

    The robot on the arc of ``(speeds[s], w)`` and the obstacle on its line, both at the same
    instants (:data:`MOVING_SAMPLES` over the lookahead): where they are at one time, not
    where their paths cross at different ones.
    """
    x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
    tau = np.linspace(0.0, lookahead, MOVING_SAMPLES)  # (T,)
    v = speeds[:, None]  # (S, 1)
    if abs(w) <= 1e-9:
        px = x + v * tau * math.cos(theta)  # (S, T)
        py = y + v * tau * math.sin(theta)
    else:
        phi = theta + w * tau
        px = x + v / w * (np.sin(phi) - math.sin(theta))
        py = y - v / w * (np.cos(phi) - math.cos(theta))
    ox = centres[:, 0, None] + velocities[:, 0, None] * tau  # (n, T)
    oy = centres[:, 1, None] + velocities[:, 1, None] * tau
    d = np.hypot(px[:, None, :] - ox[None], py[:, None, :] - oy[None])  # (S, n, T)
    k = np.argmin(d, axis=2)
    return np.take_along_axis(d, k[..., None], axis=2)[..., 0], tau[k]


def _closest(pose: np.ndarray, speeds: np.ndarray, w: float, lookahead: float,
             centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the least distance from each centre (n, 2) to each arc, and when, (S, n) each.

    The arc of ``(speeds[s], w)`` over ``[0, lookahead]`` from ``pose`` (1): a segment for
    ``w = 0``, else an arc of the circle of radius ``|v / w|``, exactly.
    """
    x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
    v = speeds[:, None]  # (S, 1)
    ox, oy = centres[:, 0], centres[:, 1]  # (n,)
    if abs(w) <= 1e-9:
        c, s = math.cos(theta), math.sin(theta)
        along = (ox - x) * c + (oy - y) * s  # (n,)
        moving = np.abs(v) > 1e-12  # slower, it covers nothing in any lookahead
        tau = np.clip(np.where(moving, along / np.where(moving, v, 1.0), 0.0), 0.0, lookahead)
        px, py = x + v * tau * c, y + v * tau * s
        return np.hypot(px - ox, py - oy), tau
    k = v / w  # (S, 1): signed radius; the arc is C + k (sin phi, -cos phi), phi = theta + w t
    cx, cy = x - k * math.sin(theta), y + k * math.cos(theta)
    # Candidates: both ends, and the circle's point nearest the centre if the arc sweeps it.
    phi_near = np.arctan2(-(ox - cx) * np.sign(k), (oy - cy) * np.sign(k)) + np.pi
    t_near = np.mod((phi_near - theta) / w, 2.0 * math.pi / abs(w))
    candidates = [np.zeros_like(t_near), np.full_like(t_near, lookahead),
                  np.minimum(t_near, lookahead)]
    best = np.full(t_near.shape, np.inf)
    when = np.zeros(t_near.shape)
    for tau in candidates:
        phi = theta + w * tau
        d = np.hypot(cx + k * np.sin(phi) - ox, cy - k * np.cos(phi) - oy)
        better = d < best
        best = np.where(better, d, best)
        when = np.where(better, tau, when)
    return best, when

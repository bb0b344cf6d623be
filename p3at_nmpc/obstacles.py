"""
Circular obstacles (18) and the avoidance constraint (19), written once.

An obstacle ``i`` is a disc at ``p_o,i`` with radius ``r_o,i`` and relative back-off
``eps_i``.  The NMPC keeps ``||p_o,i - p||^2 / (r_o,i^2 (1 + eps_i)^2) - 1 + S_i >= 0``
(19).  :func:`constraint_19` is that left side without the slack, for numpy arrays and
CasADi expressions alike; everything else that asks how close a point is to an obstacle --
the OCP, the NMPC's infeasibility check, the safety check of every command, the metrics and
the diagnostics -- goes through it:

- :func:`penetration`: how far [m] each point lies inside each (inflated) obstacle, the
  depth ``R (1 - sqrt(1 + c))`` that the value ``c`` of (19) at radius ``R`` means;
- :func:`clearance`: the distance [m] from each point to the nearest real obstacle surface
  (negative inside: a collision), (19) at the real radius ``r_o`` (``eps = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Any, Sequence

import numpy as np

from .config import SharedConfig

__all__ = ['Obstacle', 'on_path', 'obstacles_from_config', 'constraint_19', 'penetration',
           'clearance', 'same_obstacles', 'TRACK_TOLERANCE']

#: Two obstacle lists are the same obstacles, moved, when each keeps its place in the list
#: within this distance and radius [m] (a perceived obstacle refined from scan to scan).
TRACK_TOLERANCE = 0.3


@dataclass(frozen=True)
class Obstacle:
    """
    A circular obstacle: centre ``(x, y)`` [m], radius [m], relative back-off ``epsilon``.

    It moves at the constant velocity ``(vx, vy)`` [m/s] (zero: it stands), or, with a
    ``path``, along that time-indexed path (another robot's plan): rows ``(t, x, y)``, ``t``
    [s] from now, increasing, the centre in between interpolated, before the first row held
    at it, and after the last carried on at the last segment's velocity; ``(x, y)`` and
    ``(vx, vy)`` are then the path's point and velocity now.  :meth:`moved` is the obstacle
    ``dt`` seconds on, :meth:`centres` where it is at given times.
    """

    x: float
    y: float
    radius: float
    epsilon: float = 0.1
    vx: float = 0.0
    vy: float = 0.0
    path: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        """Refuse a non-finite centre or a non-positive radius."""
        if not (np.isfinite(self.x) and np.isfinite(self.y)):
            raise ValueError(f'obstacle centre must be finite, got ({self.x}, {self.y})')
        if not (np.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f'obstacle radius must be positive, got {self.radius}')
        if not (np.isfinite(self.epsilon) and self.epsilon >= 0.0):
            raise ValueError(f'obstacle back-off must be >= 0, got {self.epsilon}')
        if not (np.isfinite(self.vx) and np.isfinite(self.vy)):
            raise ValueError(f'obstacle velocity must be finite, got ({self.vx}, {self.vy})')
        if self.path:
            rows = np.asarray(self.path, dtype=float)
            if (rows.ndim != 2 or rows.shape[1] != 3 or len(rows) < 2
                    or not np.all(np.isfinite(rows)) or np.any(np.diff(rows[:, 0]) <= 0.0)):
                raise ValueError('obstacle path must be two or more finite (t, x, y) rows at '
                                 'increasing times')

    @property
    def moving(self) -> bool:
        """Whether the obstacle moves."""
        return bool(self.path) or self.vx != 0.0 or self.vy != 0.0

    def moved(self, dt: float) -> 'Obstacle':
        """Return the obstacle ``dt`` seconds on (itself if it stands)."""
        if self.path:
            return on_path(self.path, self.radius, self.epsilon, dt)
        if not self.moving:
            return self
        return replace(self, x=self.x + self.vx * dt, y=self.y + self.vy * dt)

    def centres(self, times: np.ndarray) -> np.ndarray:
        """Return the centre at each of ``times`` (..., [s] from now), shape (..., 2)."""
        t = np.asarray(times, dtype=float)
        if not self.path:
            return np.stack([self.x + t * self.vx, self.y + t * self.vy], axis=-1)
        rows = np.asarray(self.path, dtype=float)
        (t0, x0, y0), (t1, x1, y1) = rows[-2], rows[-1]
        beyond = np.maximum(t - t1, 0.0) / (t1 - t0)
        return np.stack([np.interp(t, rows[:, 0], rows[:, 1]) + beyond * (x1 - x0),
                         np.interp(t, rows[:, 0], rows[:, 2]) + beyond * (y1 - y0)], axis=-1)

    @property
    def center(self) -> np.ndarray:
        """Return the centre ``p_o`` as a (2,) array."""
        return np.array([self.x, self.y])

    @property
    def inflated_radius(self) -> float:
        """``r_o (1 + eps)``: the radius that (19) keeps the robot outside of."""
        return self.radius * (1.0 + self.epsilon)

    @property
    def backoff(self) -> float:
        """``eps r_o``: the width of the ring between the obstacle and its inflated radius [m]."""
        return self.radius * self.epsilon


def on_path(path: Sequence[Sequence[float]], radius: float, epsilon: float = 0.1,
            now: float = 0.0) -> Obstacle:
    """
    Return the obstacle of ``radius`` that follows ``path`` (rows ``(t, x, y)``), at ``now``.

    Its ``path`` is re-timed from ``now``; its centre and velocity are the path's then
    (ValueError for a path that is not two or more finite rows at increasing times).
    """
    rows = np.asarray(path, dtype=float)
    probe = Obstacle(0.0, 0.0, radius, epsilon, path=tuple(map(tuple, rows)))
    shifted = rows - np.array([now, 0.0, 0.0])
    (x, y), ahead = probe.centres(np.array([now, now + _VELOCITY_STEP]))
    vx, vy = (ahead - (x, y)) / _VELOCITY_STEP
    return Obstacle(float(x), float(y), float(radius), float(epsilon), float(vx), float(vy),
                    tuple(tuple(float(v) for v in row) for row in shifted))


#: The time step over which :func:`on_path` takes the velocity of a path [s] (a difference
#: quotient: exact on the path's linear segments, away from their corners).
_VELOCITY_STEP = 1e-3


def obstacles_from_config(config: SharedConfig) -> tuple[Obstacle, ...]:
    """Return the obstacles listed in the shared configuration (empty lists: none)."""
    n = len(config.obstacles_x)
    eps = config.obstacles_epsilon or (config.obstacle_epsilon,) * n
    vx = config.obstacles_velocity_x or (0.0,) * n
    vy = config.obstacles_velocity_y or (0.0,) * n
    return tuple(Obstacle(*values) for values in
                 zip(config.obstacles_x, config.obstacles_y, config.obstacles_radius, eps, vx,
                     vy))


def constraint_19(dx: Any, dy: Any, radius: Any) -> Any:
    """
    Return the left side of (19) without the slack: ``(dx^2 + dy^2) / radius^2 - 1``.

    ``(dx, dy) = p - p_o`` and ``radius = r_o (1 + eps)``; numpy arrays (broadcast) or
    CasADi expressions.  Zero on the circle of ``radius``, negative inside it.
    """
    return (dx * dx + dy * dy) / (radius * radius) - 1.0


def _geometry(obstacles: Sequence[Obstacle], inflated: bool
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centres = np.array([[o.x, o.y] for o in obstacles], dtype=float).reshape(-1, 2)
    velocities = np.array([[o.vx, o.vy] for o in obstacles], dtype=float).reshape(-1, 2)
    radii = np.array([o.inflated_radius if inflated else o.radius for o in obstacles],
                     dtype=float)
    return centres, velocities, radii


def penetration(points: np.ndarray, obstacles: Sequence[Obstacle], inflated: bool = True,
                times: np.ndarray | None = None) -> np.ndarray:
    """
    Return how deep each point (..., 2) lies inside each obstacle, shape (..., n) [m].

    Positive inside, negative outside (then minus the distance to the surface).  The depth
    is taken to the inflated radius ``r_o (1 + eps)`` of (19), or to ``r_o`` with
    ``inflated=False``.  With ``times`` (one per point, [s] from now) a moving obstacle is
    taken where it is then.
    """
    points = np.asarray(points, dtype=float)
    centres, velocities, radii = _geometry(obstacles, inflated)
    if times is not None and any(o.path for o in obstacles):
        t = np.asarray(times, dtype=float)
        centres = np.stack([o.centres(t) for o in obstacles], axis=-2)
    elif times is not None:
        centres = centres + np.asarray(times, dtype=float)[..., None, None] * velocities
    d = points[..., None, :] - centres
    c = constraint_19(d[..., 0], d[..., 1], radii)
    return radii * (1.0 - np.sqrt(np.maximum(1.0 + c, 0.0)))


def clearance(points: np.ndarray, obstacles: Sequence[Obstacle],
              times: np.ndarray | None = None) -> np.ndarray:
    """
    Distance [m] from each point (..., 2) to the nearest obstacle surface (inf if none).

    Negative inside an obstacle: a collision.  With ``times`` (one per point, [s] from when
    the obstacles stand where they are listed) a moving obstacle is taken where it is then.
    """
    points = np.asarray(points, dtype=float)
    if not len(obstacles):
        return np.full(points.shape[:-1], np.inf)
    return -penetration(points, obstacles, inflated=False, times=times).max(axis=-1)


def same_obstacles(old: Sequence[Obstacle], new: Sequence[Obstacle],
                   tolerance: float = TRACK_TOLERANCE) -> bool:
    """Return whether ``new`` is ``old`` moved a little: same count, each within ``tolerance``."""
    return len(old) == len(new) and all(
        math.hypot(a.x - b.x, a.y - b.y) <= tolerance and abs(a.radius - b.radius) <= tolerance
        for a, b in zip(old, new))

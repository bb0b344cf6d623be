"""
Circular obstacles (18)-(19) and clearance.

An obstacle ``i`` is a disc at ``p_o,i`` with radius ``r_o,i`` and relative back-off
``eps_i``; the NMPC keeps ``||p_o,i - p||^2 / (r_o,i^2 (1 + eps_i)^2) - 1 + S_i >= 0`` (19).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import SharedConfig

__all__ = ['Obstacle', 'obstacles_from_config', 'clearance', 'constraint_19']


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle: centre ``(x, y)`` [m], radius [m], relative back-off ``epsilon``."""

    x: float
    y: float
    radius: float
    epsilon: float = 0.1

    def __post_init__(self) -> None:
        """Refuse a non-finite centre or a non-positive radius."""
        if not (np.isfinite(self.x) and np.isfinite(self.y)):
            raise ValueError(f'obstacle centre must be finite, got ({self.x}, {self.y})')
        if not (np.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f'obstacle radius must be positive, got {self.radius}')
        if not (np.isfinite(self.epsilon) and self.epsilon >= 0.0):
            raise ValueError(f'obstacle back-off must be >= 0, got {self.epsilon}')

    @property
    def center(self) -> np.ndarray:
        """Return the centre ``p_o`` as a (2,) array."""
        return np.array([self.x, self.y])

    @property
    def inflated_radius(self) -> float:
        """``r_o (1 + eps)``: the radius that (19) keeps the robot outside of."""
        return self.radius * (1.0 + self.epsilon)


def obstacles_from_config(config: SharedConfig) -> tuple[Obstacle, ...]:
    """Return the obstacles listed in the shared configuration (empty lists: none)."""
    eps = config.obstacles_epsilon or (config.obstacle_epsilon,) * len(config.obstacles_x)
    return tuple(Obstacle(x, y, r, e) for x, y, r, e in
                 zip(config.obstacles_x, config.obstacles_y, config.obstacles_radius, eps))


def clearance(points: np.ndarray, obstacles: tuple[Obstacle, ...]) -> np.ndarray:
    """
    Distance [m] from each point (..., 2) to the nearest obstacle surface (inf if none).

    Negative inside an obstacle: a collision.
    """
    points = np.asarray(points, dtype=float)
    if not obstacles:
        return np.full(points.shape[:-1], np.inf)
    centres = np.array([[o.x, o.y] for o in obstacles])
    radii = np.array([o.radius for o in obstacles])
    d = np.linalg.norm(points[..., None, :] - centres, axis=-1) - radii
    return d.min(axis=-1)


def constraint_19(point: np.ndarray, obstacle: Obstacle) -> float:
    """Return the left side of (19) without the slack: ``||p_o - p||^2 / (r_o (1+eps))^2 - 1``."""
    d2 = float(np.sum((np.asarray(point, dtype=float)[:2] - obstacle.center) ** 2))
    return d2 / obstacle.inflated_radius ** 2 - 1.0

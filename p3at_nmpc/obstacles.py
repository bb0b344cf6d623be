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


# The DFL obstacle detour of Fig. 2 (section IV.B).

__all__ += ['Detour', 'plan_detour']


@dataclass(frozen=True)
class Detour:
    """
    The reference replacement of Fig. 2 around one obstacle, from ``p1`` to ``p2``.

    The paper modifies the reference while ``r_o + d1 < ||p_o - p_r|| < r_o + d1 + d2`` and
    assigns a collision-free path from ``p1`` to ``p2`` along the circle of radius
    ``r_o + d1``.  We read Fig. 2 so: ``p1`` and ``p2`` are where the nominal reference
    enters and leaves the circle of radius ``r_o + d1 + d2`` (at ``t1`` and ``t2``); in
    between, the detour runs in polar coordinates ``(rho, phi)`` about ``p_o`` and keeps the
    nominal's timing, so the robot resumes the reference at ``p2`` on time:

    - ``phi`` is the cubic Hermite curve from ``p1``'s angle to ``p2``'s (on the side the
      detour passes) with the nominal's angular rates at both ends;
    - ``rho = r_o + d1 + d2 b(s)``, ``s = (t - t1) / (t2 - t1)``: ``b`` falls from 1 to 0
      over ``[0, sigma_in]`` as a cubic Hermite curve that starts with the nominal's radial
      speed and ends flat, stays 0 (the circle ``r_o + d1``), and rises back to 1 over
      ``[1 - sigma_out, 1]`` likewise.  With ``sigma |b'| <= 3`` a cubic Hermite curve from
      (1, b') to (0, 0) never goes below 0, so ``rho >= r_o + d1``: the detour keeps at
      least ``d1`` from the obstacle's surface.

    Position and velocity are continuous where the detour leaves and rejoins the nominal,
    so the DFL law is not kicked there; the acceleration is piecewise smooth.
    """

    center: tuple[float, float]
    r_inner: float  # r_o + d1
    d2: float
    t1: float
    t2: float
    phi: tuple[float, float, float, float]  # phi(t1), phi(t2), phi'(t1), phi'(t2) [rad, rad/s]
    rate: tuple[float, float]  # rho'(t1), rho'(t2) [m/s]

    def point(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (each (2,)) of the detour at time ``t``."""
        span = self.t2 - self.t1
        s = min(max((t - self.t1) / span, 0.0), 1.0)
        phi1, phi2, dphi1, dphi2 = self.phi
        phi, phi_s, phi_ss = _hermite(s, phi1, phi2, dphi1 * span, dphi2 * span)
        b, b_s, b_ss = self._radius_profile(s, span)
        rho = self.r_inner + self.d2 * b
        rho_s = self.d2 * b_s
        rho_ss = self.d2 * b_ss
        e = np.array([np.cos(phi), np.sin(phi)])
        e_perp = np.array([-e[1], e[0]])
        position = np.asarray(self.center) + rho * e
        velocity = (rho_s * e + rho * phi_s * e_perp) / span
        acceleration = ((rho_ss - rho * phi_s ** 2) * e +
                        (2.0 * rho_s * phi_s + rho * phi_ss) * e_perp) / span ** 2
        return position, velocity, acceleration

    def _radius_profile(self, s: float, span: float) -> tuple[float, float, float]:
        """``b, db/ds, d2b/ds2`` of the radius profile (see the class text)."""
        slope_in = self.rate[0] * span / self.d2 if self.d2 > 0.0 else 0.0
        slope_out = -self.rate[1] * span / self.d2 if self.d2 > 0.0 else 0.0
        sigma_in = _ramp_length(slope_in)
        sigma_out = _ramp_length(slope_out)
        if s < sigma_in:
            b, b_t, b_tt = _hermite(s / sigma_in, 1.0, 0.0, sigma_in * slope_in, 0.0)
            return b, b_t / sigma_in, b_tt / sigma_in ** 2
        if s > 1.0 - sigma_out:
            b, b_t, b_tt = _hermite((1.0 - s) / sigma_out, 1.0, 0.0, sigma_out * slope_out,
                                    0.0)
            return b, -b_t / sigma_out, b_tt / sigma_out ** 2
        return 0.0, 0.0, 0.0


def _ramp_length(slope: float) -> float:
    """Return the share of the detour spent crossing the annulus (<= 1/2, sigma |b'| <= 3)."""
    return min(0.5, 3.0 / -slope) if slope < 0.0 else 0.5


def _hermite(s: float, p0: float, p1: float, m0: float, m1: float
             ) -> tuple[float, float, float]:
    """Evaluate the cubic Hermite curve on [0, 1] and its first two derivatives at ``s``."""
    s2, s3 = s * s, s * s * s
    value = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 +
             (s3 - s2) * m1)
    first = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 +
             (3 * s2 - 2 * s) * m1)
    second = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1)
    return value, first, second


def plan_detour(positions, obstacle: Obstacle, t: float, d1: float, d2: float,
                max_duration: float = 120.0, resolution: float = 0.02) -> Detour | None:
    """
    Plan the :class:`Detour` round ``obstacle`` for a reference inside its outer circle at ``t``.

    ``positions(times) -> (K, 2)`` evaluates the nominal reference.  The entry and exit
    times are found by sampling every ``resolution`` seconds (within ``max_duration``) and
    refined by bisection (an entry before the trajectory clock started counts as ``t1 = 0``).
    Returns None when no detour is needed (the nominal stays outside the circle
    ``r_o + d1``) or possible (it does not leave the outer circle within ``max_duration``).
    The detour passes on the side where the nominal passes the centre; a nominal through the
    centre passes it on the right of its direction of travel.
    """
    center = obstacle.center
    r_inner = obstacle.radius + d1
    r_outer = r_inner + d2

    def inside(times: np.ndarray) -> np.ndarray:
        return np.linalg.norm(positions(times) - center, axis=-1) < r_outer

    def crossing(t_in: float, t_out: float) -> float:
        for _ in range(40):
            mid = 0.5 * (t_in + t_out)
            if inside(np.array([mid]))[0]:
                t_in = mid
            else:
                t_out = mid
        return t_out

    steps = np.arange(1, int(max_duration / resolution) + 1) * resolution
    ahead = inside(t + steps)
    if ahead.all():
        return None
    k_out = int(np.argmin(ahead))
    t2 = crossing(t + (steps[k_out - 1] if k_out else 0.0), t + steps[k_out])
    back = steps[steps <= t]
    behind = inside(t - back)
    if behind.all():
        t1 = 0.0  # inside since the trajectory clock started
    else:
        k_in = int(np.argmin(behind))
        t1 = crossing(t - (back[k_in - 1] if k_in else 0.0), t - back[k_in])
    times = np.linspace(t1, t2, 400)
    rel = positions(times) - center
    dist = np.linalg.norm(rel, axis=-1)
    if dist.min() >= r_inner:
        return None
    phi1 = float(np.arctan2(rel[0, 1], rel[0, 0]))
    ccw = float(np.mod(np.arctan2(rel[-1, 1], rel[-1, 0]) - phi1, 2.0 * np.pi))
    closest = int(np.argmin(dist))
    toward = rel[closest]
    if dist[closest] <= 1e-6 * r_inner:
        # Through the centre: pass it on the right of the direction of travel.
        travel = rel[min(closest + 1, len(rel) - 1)] - rel[max(closest - 1, 0)]
        toward = np.array([travel[1], -travel[0]])
    side = float(np.mod(np.arctan2(toward[1], toward[0]) - phi1, 2.0 * np.pi))
    dphi = ccw if side < ccw else ccw - 2.0 * np.pi
    ends = []
    for te in (t1, t2):
        q = positions(np.array([te]))[0] - center
        dq = (positions(np.array([te + 1e-5]))[0] - positions(np.array([te - 1e-5]))[0]) / 2e-5
        r2 = float(q @ q)
        ends.append(((q[0] * dq[1] - q[1] * dq[0]) / r2, float(q @ dq) / np.sqrt(r2)))
    return Detour((float(center[0]), float(center[1])), r_inner, d2, t1, t2,
                  (phi1, phi1 + dphi, ends[0][0], ends[1][0]), (ends[0][1], ends[1][1]))

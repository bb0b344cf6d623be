"""
The other robots of a shared world, as a controller avoids them: decentralised, by rank.

No central planner: every controller broadcasts its plan (``controller/predicted_path``,
poses stamped at the times it expects to reach them) and its robot's estimate
(``odometry/filtered``), and avoids the robots listed in ``world.peers`` with what they
broadcast.  :class:`PeerPredictions` keeps the newest of each per peer and turns each peer
into one obstacle of (19) of radius ``2 robot_radius`` (the two footprints: (19) keeps the
robot's centre out of it), with the shared back-off ``eps``:

Every peer is avoided where it will be: along its plan, a time-indexed path
(:func:`~p3at_nmpc.obstacles.on_path`; the NMPC takes its centre at every node and midpoint
of its horizon), while the plan is fresh (its first pose not older than
``world.plan_timeout``); with a missing or stale plan (a DFL controller has none, a hybrid in
its DFL mode neither), at constant velocity from its newest estimate.

**The tie-break: the robot ranked later gives way.**  Robots are ranked by namespace
(``robot1`` before ``robot2``).  A robot keeps ``2 robot_radius`` from the peers ranked after
it, and ``2 robot_radius + world.yield_margin`` from those ranked before it.  Two robots that
meet head-on or cross at equal speed therefore do not face the same problem: the later one
keeps the wider berth, so the earlier one's constraint is slack whenever the later one keeps
its own, and the earlier one drives on while the later one slows or turns aside.  Nothing is
negotiated and nothing is shared but the plans, so the rule is deterministic, decentralised
and symmetric in what it needs (each robot knows only its own rank).  Head-on, both also keep
right (the NMPC's side commitment passes an obstacle dead ahead on the right).  A DFL
controller, which predicts nothing, avoids its peers through its detour and the safety check
of every command, like any moving obstacle: it yields.

Two rules measured worse on three robots whose circles cross (``docs/performance.md``):
prioritised planning proper (a robot ranked after is only a standing disc to the one ranked
before) let the earlier robot's plan graze the later one, which then had to flee that plan at
full speed (2 m/s, 5 m off its circle); widening the earlier robot's berth instead made the
leader give way to the follower.

A peer not heard from (neither plan nor estimate) for ``world.peer_timeout`` is left out;
an unreadable message (not finite, times not increasing) is refused and counted.  The robots
that the laser also sees are not counted twice: the loop drops a perceived obstacle that
lies within ``robot_radius`` (plus the merge margin) of a peer
(:meth:`PeerPredictions.footprints`).

Diagnostics: ``peers_avoided`` (at the last tick), ``peer_plans_used`` (of those, along a
fresh plan), ``peer_messages_rejected``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

import numpy as np

from ..config import param
from ..obstacles import Obstacle, on_path
from ..peers import PeersConfig

__all__ = ['PredictionConfig', 'PeerPredictions']


@dataclass(frozen=True)
class PredictionConfig:
    """How a controller predicts the other robots."""

    plan_timeout: float = param(
        0.5, "a peer's controller/predicted_path whose first pose is older than this is "
        'stale [s]: the peer is then predicted at constant velocity from its '
        'odometry/filtered', name='world.plan_timeout', lo=0.0, lo_open=True, hi=60.0)
    yield_margin: float = param(
        0.3, 'the tie-break: a peer ranked before this robot (by namespace) is kept this much '
        'farther away than 2 robot_radius [m], so that of two robots that meet, the later one '
        'gives way', name='world.yield_margin', lo=0.0, hi=10.0)


@dataclass(frozen=True)
class _Estimate:
    t: float
    x: float
    y: float
    theta: float
    v: float


class PeerPredictions:
    """The peers of the module text; times are the controller's clock [s]."""

    def __init__(self, own: str, peers: PeersConfig, config: PredictionConfig = PredictionConfig(),
                 robot_radius: float = 0.4, epsilon: float = 0.1) -> None:
        """Avoid ``peers`` (ranked against ``own``, this robot's namespace)."""
        self.own = own.strip('/')
        self.peers = peers
        self.config = config
        self.robot_radius = float(robot_radius)
        self.epsilon = float(epsilon)
        self._plans: dict[str, np.ndarray] = {}  # name -> rows (t, x, y), absolute times
        self._estimates: dict[str, _Estimate] = {}
        self.rejected = 0
        self.avoided = 0
        self.plans_used = 0

    @property
    def names(self) -> tuple[str, ...]:
        """Return the peers' namespaces (this robot's own left out)."""
        return tuple(n for n in (p.strip('/') for p in self.peers.peers) if n != self.own)

    def ranked_before(self, name: str) -> bool:
        """Return whether peer ``name`` is ranked before this robot (module text)."""
        return name.strip('/') < self.own

    def on_plan(self, name: str, times: np.ndarray, poses: np.ndarray) -> bool:
        """Take a peer's plan: poses (K, 3) at ``times`` (K,); False (counted) if unreadable."""
        times = np.asarray(times, dtype=float).reshape(-1)
        poses = np.asarray(poses, dtype=float)
        if (poses.ndim != 2 or poses.shape[1] < 2 or len(poses) != len(times)
                or len(times) < 2 or not np.all(np.isfinite(times))
                or not np.all(np.isfinite(poses[:, :2])) or np.any(np.diff(times) <= 0.0)):
            self.rejected += 1
            return False
        name = name.strip('/')
        previous = self._plans.get(name)
        if previous is None or times[0] >= previous[0, 0]:
            self._plans[name] = np.column_stack([times, poses[:, :2]])
        return True

    def on_estimate(self, name: str, t: float, pose: Sequence[float], v: float) -> bool:
        """Take a peer's estimate at time ``t`` with its speed ``v``; False if unreadable."""
        values = np.asarray([t, *pose[:3], v], dtype=float)
        if values.shape != (5,) or not np.all(np.isfinite(values)):
            self.rejected += 1
            return False
        name = name.strip('/')
        previous = self._estimates.get(name)
        if previous is None or values[0] >= previous.t:
            self._estimates[name] = _Estimate(*map(float, values))
        return True

    def _heard(self, name: str, now: float) -> tuple[np.ndarray | None, _Estimate | None]:
        """Return the peer's plan if fresh and its estimate if recent (each None if not)."""
        plan = self._plans.get(name)
        estimate = self._estimates.get(name)
        timeout = self.peers.peer_timeout
        if estimate is not None and abs(now - estimate.t) > timeout:
            estimate = None
        if plan is not None and not (now - plan[0, 0] <= self.config.plan_timeout
                                     and plan[-1, 0] >= now - timeout):
            plan = None
        return plan, estimate

    def obstacles(self, now: float) -> tuple[Obstacle, ...]:
        """Return the peers to avoid at ``now``, in the order of ``world.peers``."""
        out = []
        used = 0
        for name in self.names:
            plan, estimate = self._heard(name, now)
            if plan is None and estimate is None:
                continue
            radius = 2.0 * self.robot_radius + (self.config.yield_margin
                                                if self.ranked_before(name) else 0.0)
            if plan is not None:
                out.append(on_path(plan, radius, self.epsilon, now))
                used += 1
                continue
            c, s = math.cos(estimate.theta), math.sin(estimate.theta)
            dt = now - estimate.t
            out.append(Obstacle(estimate.x + estimate.v * c * dt,
                                estimate.y + estimate.v * s * dt, radius, self.epsilon,
                                estimate.v * c, estimate.v * s))
        self.avoided = len(out)
        self.plans_used = used
        return tuple(out)

    def footprints(self, obstacles: Sequence[Obstacle]) -> tuple[Obstacle, ...]:
        """Return the peers' own discs (``robot_radius``) at the centres of ``obstacles``."""
        return tuple(Obstacle(o.x, o.y, self.robot_radius, 0.0) for o in obstacles)

    def values(self) -> dict[str, Any]:
        """Return the diagnostic values of the module text."""
        return {'peers_avoided': self.avoided, 'peer_plans_used': self.plans_used,
                'peer_messages_rejected': self.rejected}

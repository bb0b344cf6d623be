"""
The other robots in a plant's world: where they are, and the collisions with them.

Several robots share one world when each plant lists the others' namespaces in
``world.peers``: the plant reads their ``ground_truth/odom`` (:meth:`Peers.update`, the
true pose and speed at its stamp), casts its laser at them as discs of ``robot_radius``
carried on at their speed (:meth:`Peers.at`; one not heard from for ``world.peer_timeout`` is
left out), and counts the contacts (:meth:`Peers.track`): two robots touch when their centres
are closer than the sum of their radii, each start of a contact with one peer is one
``robot_collisions``, and ``min_robot_distance_m`` is the least distance between the centres
seen so far.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

import numpy as np

from .config import ConfigError, param
from .obstacles import Obstacle

__all__ = ['PeersConfig', 'Peers']


@dataclass(frozen=True)
class PeersConfig:
    """Who else is in the plant's world."""

    peers: tuple[str, ...] = param(
        (), "the other robots in this world, by namespace (e.g. ['robot2', 'robot3']): the "
        'plant reads their ground_truth/odom, draws them into its scan as discs of '
        'robot_radius and counts robot collisions; a controller avoids them with their '
        'controller/predicted_path and odometry/filtered; empty: a world of its own',
        name='world.peers', kind='strs', runtime=False)
    peer_timeout: float = param(
        1.0, 'a peer not heard from for this long is left out of the world [s] (its plant '
        'or its nodes stopped)', name='world.peer_timeout', lo=0.0, lo_open=True, hi=60.0)

    def __post_init__(self) -> None:
        """Refuse an empty or repeated namespace (one line, from the parameter check)."""
        names = [p.strip('/') for p in self.peers]
        if any(not n for n in names) or len(set(names)) != len(names):
            raise ConfigError(f"parameter 'world.peers' = {list(self.peers)} must list "
                              'distinct, non-empty namespaces')


class Peers:
    """The other robots of the module text; times are the plant's [s]."""

    def __init__(self, config: PeersConfig = PeersConfig(), radius: float = 0.4) -> None:
        """Know none yet; this robot's footprint is a disc of ``radius`` [m]."""
        self.config = config
        self.radius = float(radius)
        self._latest: dict[str, tuple[float, Obstacle]] = {}
        self._touching: set[str] = set()
        self.collisions = 0
        self.min_distance = math.inf
        self.rejected = 0

    def update(self, name: str, pose: Sequence[float], speed: float, t: float) -> bool:
        """Take a peer's true pose and speed at time ``t``; False (counted) if unreadable."""
        values = np.asarray([*pose[:3], speed, t], dtype=float)
        if values.shape != (5,) or not np.all(np.isfinite(values)):
            self.rejected += 1
            return False
        x, y, theta, v, t = values
        previous = self._latest.get(name)
        if previous is not None and t < previous[0]:
            return True  # an older message overtaken by a newer one
        self._latest[name] = (float(t), Obstacle(float(x), float(y), self.radius, 0.0,
                                                 float(v * math.cos(theta)),
                                                 float(v * math.sin(theta))))
        return True

    def at(self, t: float) -> tuple[Obstacle, ...]:
        """Return the peers heard from within ``peer_timeout`` of ``t``, where they are then."""
        return tuple(disc.moved(t - since) for since, disc in self._latest.values()
                     if abs(t - since) <= self.config.peer_timeout)

    def names(self, t: float) -> tuple[str, ...]:
        """Return the peers in the world at ``t`` (heard from within ``peer_timeout``)."""
        return tuple(name for name, (since, _) in self._latest.items()
                     if abs(t - since) <= self.config.peer_timeout)

    def track(self, position: Sequence[float], t: float) -> float:
        """
        Count contacts of this robot at ``position`` at time ``t``; return the least distance.

        The distance is between centres [m] (inf without peers); a contact with a peer
        counts once however long it lasts.
        """
        least = math.inf
        for name, (since, disc) in self._latest.items():
            if abs(t - since) > self.config.peer_timeout:
                self._touching.discard(name)
                continue
            now = disc.moved(t - since)
            d = math.hypot(float(position[0]) - now.x, float(position[1]) - now.y)
            least = min(least, d)
            if d < self.radius + now.radius:
                if name not in self._touching:
                    self.collisions += 1
                    self._touching.add(name)
            else:
                self._touching.discard(name)
        self.min_distance = min(self.min_distance, least)
        return least

    def values(self) -> dict[str, Any]:
        """Return the diagnostic values: ``robot_collisions``, ``min_robot_distance_m``, ..."""
        return {'robot_collisions': self.collisions,
                'min_robot_distance_m': round(self.min_distance, 6),
                'peers_seen': len(self._latest), 'peer_poses_rejected': self.rejected}

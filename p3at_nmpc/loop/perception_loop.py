"""
The controller's perception: the obstacles it knows and the ones it finds in ``scan``.

A controller's ``obstacles.*`` parameters are what it knows before it starts (possibly
nothing); with ``obstacles.from_scan`` it also finds obstacles in the laser scan.
:class:`PerceptionLoop` is that part of the control loop, the same object in the node and
in the in-process simulation:

- :meth:`PerceptionLoop.on_scan` takes one scan with the robot's pose when it was taken
  (the control loop carries its estimate of that time to the scan's stamp), extracts circles
  (:func:`~p3at_nmpc.perception.extraction.extract`) and tracks them
  (:class:`~p3at_nmpc.perception.tracking.ObstacleTracker`), telling the tracker which of its
  obstacles the scan could show (:func:`~p3at_nmpc.perception.visibility.in_view`: one the
  robot is passing, out of the laser's view, is remembered); a scan that cannot be read is
  refused and counted, never a crash;
- :meth:`PerceptionLoop.obstacles` is what the controller avoids at a tick: the known
  obstacles and the perceived ones, a perceived one that is a known one dropped
  (:func:`~p3at_nmpc.perception.tracking.merge`), each where it is at the tick (moving ones
  carry their velocity into (19)); with a limit (the NMPC's ``max_obstacles``), the nearest
  ones, in a stable order so that the NMPC keeps its plan round them;
- with :class:`~p3at_nmpc.perception.peer_predictions.PeerPredictions` (``world.peers``),
  the other robots too, after the known obstacles and before the perceived ones: what they
  broadcast (:meth:`PerceptionLoop.on_peer_plan`, :meth:`PerceptionLoop.on_peer_estimate`),
  and a perceived obstacle that is a peer's footprint seen by the laser dropped (not
  counted twice).

Diagnostics: ``obstacles_tracked`` (confirmed tracks), ``obstacles_known``,
``extraction_time_ms`` (the last scan's) and ``extraction_time_ms_max``, ``scans_used``,
``scans_refused`` and, by kind, what the scans held that was not used
(``scan.dropped.KIND``); with peers, theirs (``peers_avoided``, ...).
"""

from __future__ import annotations

from collections import Counter
import time
from typing import Any, Sequence

import numpy as np

from ..obstacles import clearance, Obstacle
from ..perception.config import PerceptionConfig
from ..perception.extraction import extract, ScanRefused
from ..perception.laser import laser_pose, Scan
from ..perception.peer_predictions import PeerPredictions
from ..perception.tracking import merge, ObstacleTracker
from ..perception.visibility import in_view

__all__ = ['PerceptionLoop']


class PerceptionLoop:
    """Known and perceived obstacles (see the module text)."""

    def __init__(self, config: PerceptionConfig, known: Sequence[Obstacle] = (),
                 mount: Sequence[float] = (0.16, 0.0, 0.0), epsilon: float = 0.1,
                 peers: PeerPredictions | None = None) -> None:
        """Find obstacles with ``config`` from a laser at ``mount``; avoid ``known``, ``peers``."""
        self.config = config
        self.peers = peers
        self.known: tuple[Obstacle, ...] = tuple(known)
        self.mount = tuple(float(v) for v in mount)
        self.tracker = ObstacleTracker(config, epsilon)
        self.scans_used = 0
        self.scans_refused = 0
        self.refusal = ''
        self.dropped: Counter = Counter()
        self.extraction_time = 0.0
        self.extraction_time_max = 0.0
        self.extraction_time_total = 0.0  # over the scans used [s]

    def set_known(self, known: Sequence[Obstacle]) -> None:
        """Take a new list of known obstacles (a runtime parameter change)."""
        self.known = tuple(known)

    def configure(self, config: PerceptionConfig) -> None:
        """Take a runtime change of the perception parameters (the tracks are kept)."""
        self.config = config
        self.tracker.config = config

    def on_scan(self, scan: Scan, pose: np.ndarray) -> str | None:
        """Use a scan taken from ``pose`` at its time; return why it is refused (None: used)."""
        if not self.config.from_scan:
            return None
        start = time.perf_counter()
        try:
            circles = extract(scan.ranges, scan.angle_min, scan.angle_increment,
                              scan.range_min, scan.range_max, pose, self.mount, self.config,
                              angle_max=scan.angle_max, counts=self.dropped)
        except ScanRefused as err:
            self.scans_refused += 1
            self.refusal = str(err)
            return self.refusal
        laser = laser_pose(pose, self.mount)
        cfg = self.config
        tolerance = 3.0 * (cfg.range_sigma + cfg.centre_sigma)  # the disc's own near side

        def seen(centre: np.ndarray, radius: float) -> bool:
            return in_view(scan, laser, centre, radius, cfg.max_range, tolerance)

        self.tracker.update(circles, scan.t, seen)
        self.scans_used += 1
        self.extraction_time = time.perf_counter() - start
        self.extraction_time_max = max(self.extraction_time_max, self.extraction_time)
        self.extraction_time_total += self.extraction_time
        return None

    def on_peer_plan(self, name: str, times: np.ndarray, poses: np.ndarray) -> bool:
        """Take a peer's ``controller/predicted_path``; False: unreadable (counted), no peers."""
        return self.peers is not None and self.peers.on_plan(name, times, poses)

    def on_peer_estimate(self, name: str, t: float, pose: Sequence[float], v: float) -> bool:
        """Take a peer's ``odometry/filtered``; False (counted) if unreadable or no peers."""
        return self.peers is not None and self.peers.on_estimate(name, t, pose, v)

    def obstacles(self, now: float, position: np.ndarray | None = None,
                  limit: int | None = None) -> tuple[Obstacle, ...]:
        """Return what to avoid at ``now``: the nearest ``limit`` to ``position`` if given."""
        margin = self.config.merge_margin
        perceived = self.tracker.obstacles(now) if self.config.from_scan else ()
        perceived = merge(self.known, perceived, margin)[len(self.known):]
        robots = self.peers.obstacles(now) if self.peers is not None else ()
        if robots:
            footprints = self.peers.footprints(robots)
            perceived = merge(footprints, perceived, margin)[len(footprints):]
        found = self.known + robots + perceived
        if limit is None or len(found) <= limit or position is None:
            return found
        gaps = [float(clearance(np.asarray(position[:2], dtype=float), (o,))) for o in found]
        nearest = sorted(np.argsort(gaps, kind='stable')[:limit])
        return tuple(found[i] for i in nearest)

    def values(self) -> dict[str, Any]:
        """Return the diagnostic values of the module text."""
        values: dict[str, Any] = {
            'obstacles_tracked': self.tracker.count,
            'obstacles_known': len(self.known),
            'extraction_time_ms': round(self.extraction_time * 1e3, 4),
            'extraction_time_ms_max': round(self.extraction_time_max * 1e3, 4),
            'scans_used': self.scans_used,
            'scans_refused': self.scans_refused,
        }
        values.update({f'scan.dropped.{k}': v for k, v in sorted(self.dropped.items())})
        if self.peers is not None:
            values.update(self.peers.values())
        return values

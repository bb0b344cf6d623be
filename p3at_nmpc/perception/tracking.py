"""
Obstacles tracked over scans: nearest-neighbour association and a constant-velocity filter.

:class:`ObstacleTracker` takes the circles that :func:`~.extraction.extract` finds in each
scan (in odom) and keeps one :class:`Track` per obstacle:

- **Prediction.** Each track's centre follows a constant-velocity model, state
  ``[x, y, vx, vy]``, with white acceleration noise of standard deviation ``accel_sigma``
  (a walking person): over ``dt``, ``x' = F x`` with ``F = [[I, dt I], [0, I]]`` and
  ``Q = accel_sigma^2 [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]``.
- **Association** (metric gate): every track is predicted to the scan's stamp; the pairs
  (track, detection) whose distance between predicted and detected centre is at most
  ``gate`` are taken nearest first, each track and each detection at most once (greedy
  global nearest neighbour).  A detection left over starts a new track: position at the
  detection (``centre_sigma``), velocity zero (``initial_speed_sigma``).
- **Correction.** A Kalman update with the detected centre, measurement noise
  ``centre_sigma`` per axis, covariance in Joseph's form.  The radius is the mean of the
  last ``radius_window`` detected radii.
- **Life.** A track is confirmed (reported) from its ``min_hits``-th detection.  It is
  dropped once the laser has looked at it for ``timeout`` seconds without finding it: a scan
  that misses a track counts against it only if the track is in the scan's view
  (:func:`~.visibility.in_view`, when :meth:`ObstacleTracker.update` is told the view).  A
  confirmed standing track out of view -- the obstacle the robot is passing, beside it now,
  outside the LMS200's 180 deg -- is remembered for ``memory`` seconds after its last
  detection; a tentative or moving one for ``timeout`` (its prediction is soon worthless).  A
  scan older than the last one is skipped (:attr:`ObstacleTracker.skipped`).

:meth:`ObstacleTracker.obstacles` reports the confirmed tracks as
:class:`~p3at_nmpc.obstacles.Obstacle` at a time ``now``, moving at their estimated velocity;
a speed below ``min_speed`` is reported as zero, so that a standing obstacle does not drift
under the noise of its estimate.  :func:`merge` joins them with the configured obstacles,
without counting one obstacle twice.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Callable, Iterable, Sequence

import numpy as np

from .config import PerceptionConfig
from ..obstacles import Obstacle

__all__ = ['Track', 'ObstacleTracker', 'merge']

_EYE2 = np.eye(2)
#: The state's position and velocity rows, axis by axis (x with vx, y with vy).
_POS, _VEL = np.array([0, 1]), np.array([2, 3])


@dataclass
class Track:
    """
    One tracked obstacle: state ``[x, y, vx, vy]`` at ``stamp``, covariance, radii, hits.

    ``last_hit`` is the stamp of its last detection, ``accounted`` the last stamp at which
    it was detected or out of the laser's view (a miss then is no evidence against it),
    ``place`` its centre just after that detection; ``ident`` numbers tracks in the order
    they started.
    """

    state: np.ndarray
    covariance: np.ndarray
    stamp: float
    last_hit: float
    radii: deque
    ident: int
    hits: int = 1
    accounted: float = -math.inf
    place: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Account for a new track, in its place, at its first detection."""
        self.accounted = max(self.accounted, self.last_hit)
        if self.place is None:
            self.place = self.state[:2].copy()

    @property
    def centre(self) -> np.ndarray:
        """Return the centre at :attr:`stamp` (2,) [m]."""
        return self.state[:2]

    @property
    def velocity(self) -> np.ndarray:
        """Return the estimated velocity ``(vx, vy)`` [m/s], not thresholded."""
        return self.state[2:]

    @property
    def radius(self) -> float:
        """Return the mean of the recent detected radii [m]."""
        return float(np.mean(self.radii))

    def predict(self, stamp: float, accel_sigma: float) -> None:
        """Carry the state and covariance to ``stamp`` under the constant-velocity model."""
        dt = stamp - self.stamp
        if dt <= 0.0:
            return
        f = np.eye(4)
        f[:2, 2:] = dt * _EYE2
        a2 = accel_sigma ** 2
        q = np.zeros((4, 4))
        q[_POS, _POS] = a2 * dt ** 4 / 4.0
        q[_POS, _VEL] = q[_VEL, _POS] = a2 * dt ** 3 / 2.0
        q[_VEL, _VEL] = a2 * dt ** 2
        self.state = f @ self.state
        self.covariance = f @ self.covariance @ f.T + q
        self.stamp = stamp

    def correct(self, centre: np.ndarray, radius: float, sigma: float) -> None:
        """
        Fuse a centre detected at :attr:`stamp` (Kalman update, Joseph form) and its radius.

        :meth:`predict` the track to the detection's stamp first; the hit is counted.
        """
        r = sigma ** 2 * _EYE2
        s = self.covariance[:2, :2] + r
        gain = np.linalg.solve(s, self.covariance[:2, :]).T  # P H^T S^-1, S symmetric
        self.state = self.state + gain @ (centre - self.state[:2])
        a = np.eye(4)
        a[:, :2] -= gain
        p = a @ self.covariance @ a.T + gain @ r @ gain.T
        self.covariance = 0.5 * (p + p.T)
        self.radii.append(radius)
        self.last_hit = self.accounted = self.stamp
        self.place = self.state[:2].copy()
        self.hits += 1


class ObstacleTracker:
    """
    The obstacles seen in the scans so far, tracked (module text).

    ``epsilon`` is the back-off of (19) that every reported obstacle carries (the node
    passes ``obstacles.default_epsilon``).
    """

    def __init__(self, config: PerceptionConfig = PerceptionConfig(),
                 epsilon: float = 0.1) -> None:
        """Start without tracks."""
        self.config = config
        self.epsilon = epsilon
        self._tracks: list[Track] = []
        self._stamp = -math.inf
        self._next_ident = 0
        #: Scans skipped: a stamp not finite or older than the last scan's.
        self.skipped = 0

    @property
    def tracks(self) -> tuple[Track, ...]:
        """Return every track held, tentative ones included."""
        return tuple(self._tracks)

    @property
    def count(self) -> int:
        """Return the number of confirmed tracks held."""
        return sum(t.hits >= self.config.min_hits for t in self._tracks)

    def update(self, detections: Iterable[Sequence], stamp: float,
               in_view: Callable[[np.ndarray, float], bool] | None = None) -> None:
        """
        Fuse one scan's detections ``(centre (2,), radius, ...)`` taken at ``stamp`` [s].

        ``in_view(centre, radius)`` says whether the scan should show a disc there (None:
        every track is taken as in view).  Dead tracks (module text) are dropped first;
        detections with a non-finite centre or a non-positive radius are ignored.
        """
        stamp = float(stamp)
        if not (math.isfinite(stamp) and stamp >= self._stamp):
            self.skipped += 1
            return
        self._stamp = stamp
        cfg = self.config
        self._tracks = [t for t in self._tracks if self._alive(t, stamp)]
        for track in self._tracks:
            track.predict(stamp, cfg.accel_sigma)
        found = [(np.asarray(d[0], dtype=float).reshape(2), float(d[1])) for d in detections]
        found = [(c, r) for c, r in found if np.all(np.isfinite(c)) and r > 0.0
                 and math.isfinite(r)]
        taken = self._associate([c for c, _ in found])
        for (centre, radius), track in zip(found, taken):
            if track is None:
                self._start(centre, radius, stamp)
            else:
                track.correct(centre, radius, cfg.centre_sigma)
        if in_view is not None:
            for track in self._tracks:
                if track.last_hit < stamp and not in_view(track.centre, track.radius):
                    track.accounted = stamp

    def _alive(self, track: Track, t: float) -> bool:
        """Whether ``track`` still lives at ``t`` (module text, *Life*)."""
        cfg = self.config
        if t - track.accounted > cfg.timeout:
            return False
        standing = math.hypot(*track.velocity) < cfg.min_speed
        remembered = cfg.memory if track.hits >= cfg.min_hits and standing else cfg.timeout
        return t - track.last_hit <= max(remembered, cfg.timeout)

    def _associate(self, centres: list[np.ndarray]) -> list[Track | None]:
        """Return each detection's track (None: a new one), nearest pairs within the gate first."""
        taken: list[Track | None] = [None] * len(centres)
        if not centres or not self._tracks:
            return taken
        predicted = np.array([t.centre for t in self._tracks])
        distance = np.linalg.norm(np.array(centres)[:, None, :] - predicted[None], axis=2)
        used: set[int] = set()
        for flat in np.argsort(distance, axis=None):
            k, j = np.unravel_index(flat, distance.shape)
            if distance[k, j] > self.config.gate:
                break
            if taken[k] is None and j not in used:
                taken[k] = self._tracks[j]
                used.add(j)
        return taken

    def _start(self, centre: np.ndarray, radius: float, stamp: float) -> None:
        """Start a tentative track at a detection, standing, with the prior uncertainty."""
        cfg = self.config
        variances = [cfg.centre_sigma ** 2] * 2 + [cfg.initial_speed_sigma ** 2] * 2
        self._tracks.append(Track(
            state=np.concatenate([centre, [0.0, 0.0]]), covariance=np.diag(variances),
            stamp=stamp, last_hit=stamp, radii=deque([radius], maxlen=cfg.radius_window),
            ident=self._next_ident))
        self._next_ident += 1

    def obstacles(self, now: float) -> tuple[Obstacle, ...]:
        """
        Return the confirmed, live tracks as obstacles at time ``now`` [s].

        Each moves at its estimated velocity, its centre carried from the track's stamp to
        ``now``; one slower than ``min_speed`` stands, where its last detection put it (the
        noise of its velocity would carry the prediction off while the laser cannot see it:
        25 cm over the 5 s of ``memory`` at 5 cm/s).
        """
        cfg = self.config
        out = []
        for track in self._tracks:
            if track.hits < cfg.min_hits or not self._alive(track, now):
                continue
            velocity = track.velocity
            if math.hypot(*velocity) < cfg.min_speed:
                velocity, centre = np.zeros(2), track.place
            else:
                centre = track.centre + velocity * (now - track.stamp)
            out.append(Obstacle(float(centre[0]), float(centre[1]), track.radius,
                                self.epsilon, float(velocity[0]), float(velocity[1])))
        return tuple(out)


def merge(known: Sequence[Obstacle], perceived: Sequence[Obstacle],
          margin: float = PerceptionConfig.merge_margin) -> tuple[Obstacle, ...]:
    """
    Return the known obstacles, then the perceived ones that are not one of them.

    A perceived obstacle whose centre lies within a known obstacle's radius plus ``margin``
    is that obstacle seen, and dropped: no obstacle is counted twice.  Compare them at one
    time (move the known ones with :meth:`~p3at_nmpc.obstacles.Obstacle.moved` first).
    """
    kept = [p for p in perceived
            if all(math.hypot(p.x - k.x, p.y - k.y) > k.radius + margin for k in known)]
    return tuple(known) + tuple(kept)

"""
Tests of obstacle tracking: standing and walking obstacles, timeouts, association, merging.

Scans of the test's ray caster (:mod:`support.ray_caster`, the LMS200 at 37.5 Hz) go
through :func:`~p3at_nmpc.perception.extraction.extract` into the tracker, with the true
robot pose; ``pytest -s`` prints the velocity errors and the time of one scan's extraction
and update.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Sequence

import numpy as np
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.perception.config import PerceptionConfig
from p3at_nmpc.perception.extraction import Circle, extract
from p3at_nmpc.perception.tracking import merge, ObstacleTracker
import pytest
from support.ray_caster import cast, SCAN

DT = 1.0 / 37.5
CONFIG = PerceptionConfig()

Discs = Callable[[float], Sequence[tuple[float, float, float]]]
Pose = Callable[[float], tuple[float, float, float]]


def _run(tracker: ObstacleTracker, discs: Discs, seconds: float, pose: Pose = lambda t: (0, 0, 0),
         start: float = 0.0, seed: int = 0):
    """Feed the tracker ``seconds`` of scans; yield ``(t, true discs, reported obstacles)``."""
    rng = np.random.default_rng(seed)
    for k in range(int(round(seconds / DT))):
        t = start + k * DT
        truth = discs(t)
        found = extract(cast(pose(t), truth, rng=rng), robot_pose=pose(t), **SCAN)
        tracker.update(found, t)
        yield t, truth, tracker.obstacles(t)


def _nearest(obstacles: Sequence[Obstacle], point: Sequence[float]) -> Obstacle:
    return min(obstacles, key=lambda o: math.hypot(o.x - point[0], o.y - point[1]))


def test_a_standing_obstacle_stands_while_the_robot_drives_past():
    tracker = ObstacleTracker()
    raw, centre_errors, radius_errors = [], [], []
    for t, truth, reported in _run(tracker, lambda t: [(4.0, 0.6, 0.3)], 4.0,
                                   pose=lambda t: (0.5 * t, -0.5, 0.0)):
        if t >= 1.0:
            (obstacle,) = reported
            assert (obstacle.vx, obstacle.vy) == (0.0, 0.0)
            raw.append(math.hypot(*tracker.tracks[0].velocity))
            centre_errors.append(math.hypot(obstacle.x - 4.0, obstacle.y - 0.6))
            radius_errors.append(abs(obstacle.radius - 0.3))
    print(f'\nstanding: raw speed max {max(raw):.3f} m/s, centre error max '
          f'{100 * max(centre_errors):.2f} cm, radius error max {100 * max(radius_errors):.2f} cm')
    assert max(raw) < 0.05
    assert max(centre_errors) < 0.02 and max(radius_errors) < 0.015


@pytest.mark.parametrize('radius', [0.2, 0.4])
def test_a_person_crossing_at_1_2_m_s_is_estimated_within_0_15_m_s_after_a_second(radius):
    tracker = ObstacleTracker()
    errors, centres = [], []
    for t, truth, reported in _run(tracker, lambda t: [(3.0, -2.5 + 1.2 * t, radius)], 4.0):
        if t >= 1.0:
            (obstacle,) = reported
            errors.append(math.hypot(obstacle.vx, obstacle.vy - 1.2))
            centres.append(math.hypot(obstacle.x - truth[0][0], obstacle.y - truth[0][1]))
    print(f'\nr {radius} m at 1.2 m/s: velocity error max {max(errors):.3f} mean '
          f'{np.mean(errors):.3f} m/s, centre error max {100 * max(centres):.2f} cm')
    assert max(errors) < 0.15
    assert max(centres) < 0.05


def test_a_track_is_reported_from_its_min_hits_th_detection():
    tracker = ObstacleTracker()
    detection = [Circle(np.array([2.0, 1.0]), 0.3, 20)]
    for k in range(CONFIG.min_hits):
        assert tracker.obstacles(k * DT) == () and tracker.count == 0
        tracker.update(detection, k * DT)
    assert len(tracker.obstacles(CONFIG.min_hits * DT)) == 1 and tracker.count == 1


def test_a_track_without_detections_is_dropped_after_the_timeout():
    tracker = ObstacleTracker()
    last_seen = 37 * DT  # the last scan with the disc in it
    for t, _, reported in _run(tracker, lambda t: [(3.0, 0.0, 0.3)] if t <= last_seen else [],
                               2.5):
        if t > 0.5:
            assert len(reported) == (1 if t - last_seen <= CONFIG.timeout else 0), t
    assert tracker.count == 0 and tracker.tracks == ()


def _standing_track(tracker: ObstacleTracker, centre=(2.0, 1.0), speed=0.0) -> float:
    """Confirm a track at ``centre`` (moving at ``speed`` along x); return the last time."""
    t = 0.0
    for k in range(10):
        t = k * DT
        tracker.update([Circle(np.array([centre[0] + speed * t, centre[1]]), 0.3, 20)], t)
    return t


@pytest.mark.parametrize('speed, kept', [(0.0, CONFIG.memory), (1.0, CONFIG.timeout)])
def test_an_obstacle_out_of_view_is_remembered_if_it_stands(speed, kept):
    tracker = ObstacleTracker()
    seen = _standing_track(tracker, speed=speed)
    t = seen
    while t < seen + CONFIG.memory + 1.0:
        t += DT
        tracker.update([], t, lambda centre, radius: False)  # beside the robot now
        assert len(tracker.obstacles(t)) == (1 if t - seen <= kept else 0), (speed, t - seen)
    assert tracker.tracks == ()


def test_an_obstacle_in_view_and_not_found_is_dropped_after_the_timeout():
    tracker = ObstacleTracker()
    seen = _standing_track(tracker)
    t = seen
    while t < seen + CONFIG.timeout + 0.5:
        t += DT
        tracker.update([], t, lambda centre, radius: True)
        assert len(tracker.obstacles(t)) == (1 if t - seen <= CONFIG.timeout else 0)


def test_a_standing_track_keeps_its_place_under_a_noisy_velocity():
    tracker = ObstacleTracker()
    seen = _standing_track(tracker, speed=0.05)  # below min_speed: reported standing
    place = tracker.tracks[0].centre.copy()
    for k in range(1, 100):
        tracker.update([], seen + k * DT, lambda centre, radius: False)
    (obstacle,) = tracker.obstacles(seen + 99 * DT)
    assert math.hypot(obstacle.x - place[0], obstacle.y - place[1]) < 1e-9
    assert (obstacle.vx, obstacle.vy) == (0.0, 0.0)


def test_two_obstacles_crossing_close_keep_their_radii():
    # A 0.45 m and a 0.2 m disc pass each other at 1 m/s, 0.75 m apart (0.1 m between their
    # surfaces), the large one in front: it hides the small one for 0.6 s as they cross.
    def discs(t: float):
        return [(-2.0 + 1.0 * t, 2.5, 0.45), (2.0 - 1.0 * t, 3.25, 0.2)]
    tracker = ObstacleTracker()
    worst, hidden = 0.0, 0
    for t, truth, reported in _run(tracker, discs, 4.5, pose=lambda t: (0.0, 0.0, 0.5 * math.pi),
                                   seed=3):
        small = min(tracker.tracks, key=lambda track: abs(track.radius - 0.2))
        hidden += len(reported) == 2 and small.last_hit < t
        if t > 2.6:  # crossed (at 2 s), each seen alone again
            assert len(reported) == 2
            for x, y, r in truth:
                worst = max(worst, abs(_nearest(reported, (x, y)).radius - r))
    print(f'\ncrossing: the small disc coasted through {hidden} scans; worst radius error '
          f'after crossing {100 * worst:.1f} cm (swapped: 25)')
    assert hidden > 10  # the test does hide it
    assert worst < 0.08
    assert [track.ident for track in tracker.tracks] == [0, 1]  # no track lost or restarted


def test_nearest_detections_win_the_gate():
    tracker = ObstacleTracker()
    for k in range(3):
        tracker.update([Circle(np.array([0.0, 0.0]), 0.2, 9),
                        Circle(np.array([0.6, 0.0]), 0.4, 9)], k * DT)
    # Both detections move 0.3 m towards x = 0.3 and beyond: each stays with its own track.
    tracker.update([Circle(np.array([0.25, 0.0]), 0.2, 9),
                    Circle(np.array([0.9, 0.0]), 0.4, 9)], 3 * DT)
    radii = sorted((t.centre[0], t.radius) for t in tracker.tracks)
    assert len(radii) == 2 and radii[0][1] == pytest.approx(0.2)
    assert radii[1][1] == pytest.approx(0.4)


def test_bad_detections_and_stale_scans_are_ignored():
    tracker = ObstacleTracker()
    tracker.update([(np.array([math.nan, 0.0]), 0.3), (np.array([1.0, 1.0]), -1.0),
                    (np.array([1.0, 1.0]), math.inf)], 1.0)
    assert tracker.tracks == ()
    tracker.update([(np.array([1.0, 1.0]), 0.3)], 2.0)
    tracker.update([(np.array([5.0, 5.0]), 0.3)], 1.5)
    tracker.update([(np.array([5.0, 5.0]), 0.3)], math.nan)
    assert len(tracker.tracks) == 1 and tracker.skipped == 2


def test_no_obstacle_over_five_thousand_scans_of_a_corridor():
    # The robot drives and turns between two walls 2.4 m apart, with a wall ahead now and then.
    tracker = ObstacleTracker()
    walls = [(-100.0, 1.2, 100.0, 1.2), (-100.0, -1.2, 100.0, -1.2), (6.0, -1.2, 6.0, 1.2)]
    rng = np.random.default_rng(12)
    worst = 0
    for k in range(5000):
        t = k * DT
        pose = (4.0 * math.sin(0.05 * t), 0.8 * math.sin(0.3 * t), 1.2 * math.sin(0.4 * t))
        found = extract(cast(pose, walls=walls, rng=rng), robot_pose=pose, **SCAN)
        tracker.update(found, t)
        worst = max(worst, len(tracker.tracks))
    print(f'\ncorridor, 5000 scans: {worst} tracks at most')
    assert worst == 0 and tracker.obstacles(5000 * DT) == ()


def test_merge_drops_perceived_duplicates_of_known_obstacles():
    known = (Obstacle(2.0, 0.0, 0.3), Obstacle(-1.0, 4.0, 0.5, vx=0.2))
    perceived = (Obstacle(2.1, 0.05, 0.28), Obstacle(-1.0, 4.0 + 0.5 + 0.19, 0.3),
                 Obstacle(-1.0, 4.0 + 0.5 + 0.21, 0.3), Obstacle(5.0, 5.0, 0.2))
    merged = merge(known, perceived, margin=0.2)
    assert merged == known + perceived[2:]
    assert merge((), perceived) == perceived and merge(known, ()) == known


def test_the_time_of_one_scan_extracted_and_tracked():
    discs = [(2.5, 1.0, 0.3), (1.0, 3.0, 0.2), (1.5, -0.5, 0.5)]
    rng = np.random.default_rng(13)
    scans = [cast((0, 0, 0), discs, rng=rng) for _ in range(300)]
    tracker = ObstacleTracker()
    costs = []
    for k, ranges in enumerate(scans):
        start = time.perf_counter()
        tracker.update(extract(ranges, robot_pose=(0, 0, 0), **SCAN), k * DT)
        costs.append(time.perf_counter() - start)
    ms = 1e3 * np.array(costs[10:])
    print(f'\nextract + update, 361 rays, 3 discs: mean {ms.mean():.3f} ms, p99 '
          f'{np.percentile(ms, 99):.3f} ms, max {ms.max():.3f} ms')
    assert tracker.count == 3

"""Known and perceived obstacles of the controller's loop (loop/perception_loop.py)."""

import math

import numpy as np
from p3at_nmpc.loop.perception_loop import PerceptionLoop
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.peers import PeersConfig
from p3at_nmpc.perception.config import PerceptionConfig
from p3at_nmpc.perception.laser import Scan
from p3at_nmpc.perception.peer_predictions import PeerPredictions
import pytest
from support.ray_caster import ANGLE_MAX, cast, SCAN

ROBOT = np.array([0.0, 0.0, 0.0])
RATE = 10.0
ON = PerceptionConfig(from_scan=True)


def scan_of(pose, circles, rng, t=0.0):
    return Scan(t, cast(pose, circles, rng=rng), angle_max=ANGLE_MAX, **SCAN)


def fed(loop, circles, scans=20, pose=ROBOT, seed=1):
    """Feed ``scans`` scans of standing discs; return the time of the last."""
    rng = np.random.default_rng(seed)
    t = 0.0
    for k in range(scans):
        t = k / RATE
        assert loop.on_scan(scan_of(pose, circles, rng, t), pose) is None
    return t


def test_an_obstacle_in_the_scan_becomes_one_to_avoid():
    loop = PerceptionLoop(ON)
    t = fed(loop, [(3.0, 0.5, 0.3)])
    (found,) = loop.obstacles(t)
    assert math.hypot(found.x - 3.0, found.y - 0.5) < 0.03 and abs(found.radius - 0.3) < 0.03
    assert (found.vx, found.vy) == (0.0, 0.0) and found.epsilon == 0.1
    values = loop.values()
    assert values['obstacles_tracked'] == 1 and values['scans_used'] == 20
    assert values['extraction_time_ms'] > 0.0 and values['scan.dropped.no_return'] > 0


def test_a_known_obstacle_seen_is_not_counted_twice():
    known = Obstacle(3.0, 0.5, 0.3, 0.2)
    loop = PerceptionLoop(ON, known=[known])
    t = fed(loop, [(3.0, 0.5, 0.3), (2.0, -1.5, 0.2)])
    found = loop.obstacles(t)
    assert found[0] is known and len(found) == 2
    assert math.hypot(found[1].x - 2.0, found[1].y + 1.5) < 0.03


def test_a_peer_robot_the_laser_sees_is_avoided_once_as_two_footprints():
    peers = PeerPredictions('robot2', PeersConfig(peers=('robot1',)), robot_radius=0.4)
    loop = PerceptionLoop(ON, known=[Obstacle(5.0, 0.0, 0.3)], peers=peers)
    # robot1 stands 3 m ahead (its body a disc of 0.4 m); an obstacle stands 1.2 m from it.
    t = fed(loop, [(3.0, 0.5, 0.4), (3.0, -0.7, 0.2)])
    assert loop.on_peer_estimate('robot1', t, np.array([3.0, 0.5, 0.0]), 0.0)
    known, robot, obstacle = loop.obstacles(t)
    assert (robot.x, robot.y) == (3.0, 0.5)  # from what it broadcast ...
    assert robot.radius == pytest.approx(1.1)  # two footprints, and robot2 gives way
    assert math.hypot(obstacle.x - 3.0, obstacle.y + 0.7) < 0.03  # kept: not the robot
    assert loop.values()['peers_avoided'] == 1
    assert not PerceptionLoop(ON).on_peer_estimate('robot1', t, np.zeros(3), 0.0)  # no peers


def test_the_nearest_within_the_limit_in_a_stable_order():
    loop = PerceptionLoop(ON)
    t = fed(loop, [(4.0, 2.0, 0.3), (1.5, -0.5, 0.3), (5.5, 3.8, 0.3)])
    all_three = loop.obstacles(t)
    assert len(all_three) == 3
    two = loop.obstacles(t, ROBOT, limit=2)
    assert [o.x for o in two] == [o.x for o in all_three if o.x < 5.0]  # the far one left out


def test_a_moving_obstacle_carries_its_velocity():
    loop = PerceptionLoop(ON)
    rng = np.random.default_rng(3)
    for k in range(60):  # 1.6 s of a disc crossing at 1.2 m/s
        t = k / RATE
        loop.on_scan(scan_of(ROBOT, [(3.0, -1.0 + 1.2 * t, 0.3)], rng, t), ROBOT)
    (found,) = loop.obstacles(t)
    assert found.vy == pytest.approx(1.2, abs=0.15) and abs(found.vx) < 0.15


@pytest.mark.parametrize('scan, words', [
    (Scan(0.0, [1.0] * 361, -1.57, 0.0, 0.05, 8.0), 'increment'),
    (Scan(0.0, [1.0] * 361, -1.57, -0.01, 0.05, 8.0), 'increment'),
    (Scan(0.0, [1.0] * 100, -0.5 * math.pi, math.radians(0.5), 0.05, 8.0, 0.5 * math.pi),
     'rays'),
    (Scan(0.0, [1.0] * 361, -1.57, 0.0087, 8.0, 1.0), 'range interval'),
    (Scan(0.0, [1.0] * 200_000, -1.57, 1e-5, 0.05, 8.0), '10000'),
], ids=['zero_increment', 'negative_increment', 'size', 'range_bounds', 'huge'])
def test_a_bad_scan_is_refused_and_counted_never_a_crash(scan, words):
    loop = PerceptionLoop(ON)
    reason = loop.on_scan(scan, ROBOT)
    assert reason is not None and '\n' not in reason
    assert loop.values()['scans_refused'] == 1 and loop.obstacles(0.0) == ()
    assert words in reason or words.replace('_', ' ') in reason, reason


def test_nan_and_out_of_range_returns_are_cleaned_and_make_no_phantom():
    loop = PerceptionLoop(ON)
    ranges = np.full(361, np.nan)
    ranges[170:190] = 0.01  # below range_min: on the robot
    ranges[100:110] = 50.0  # beyond range_max
    for k in range(20):
        assert loop.on_scan(Scan(k / RATE, ranges, **SCAN), ROBOT) is None
    assert loop.obstacles(1.0) == ()
    dropped = loop.values()
    assert dropped['scan.dropped.nan'] > 0 and dropped['scan.dropped.too_close'] > 0


def test_without_from_scan_only_the_known_obstacles():
    known = Obstacle(1.0, 1.0, 0.2)
    loop = PerceptionLoop(PerceptionConfig(from_scan=False), known=[known])
    fed(loop, [(3.0, 0.5, 0.3)])
    assert loop.obstacles(1.0) == (known,) and loop.values()['scans_used'] == 0

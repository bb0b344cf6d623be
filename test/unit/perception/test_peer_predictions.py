"""The other robots as a controller avoids them (peer_predictions.py): plans, ranks, timeouts."""

import numpy as np
from p3at_nmpc.peers import PeersConfig
from p3at_nmpc.perception.peer_predictions import PeerPredictions, PredictionConfig
import pytest

PEERS = PeersConfig(peers=('robot1', 'robot2', 'robot3'), peer_timeout=1.0)


def _predictions(own: str) -> PeerPredictions:
    return PeerPredictions(own, PEERS, PredictionConfig(plan_timeout=0.5), robot_radius=0.4,
                           epsilon=0.1)


def _plan(t0: float, start: tuple[float, float], velocity: tuple[float, float]):
    times = t0 + 0.25 * np.arange(21)
    poses = np.column_stack([start[0] + velocity[0] * (times - t0),
                             start[1] + velocity[1] * (times - t0), np.zeros(21)])
    return times, poses


def test_a_robot_is_avoided_along_its_plan_the_later_one_keeping_the_wider_berth():
    robot2 = _predictions('/robot2')
    assert robot2.names == ('robot1', 'robot3')  # its own namespace left out
    robot2.on_plan('robot1', *_plan(10.0, (0.0, 0.0), (0.5, 0.0)))
    robot2.on_plan('robot3', *_plan(10.0, (0.0, 3.0), (0.0, -0.5)))
    first, third = robot2.obstacles(10.2)
    # Two footprints, and robot2, ranked after robot1, gives way to it: 0.3 m more.
    assert first.radius == pytest.approx(1.1) and third.radius == pytest.approx(0.8)
    assert first.epsilon == pytest.approx(0.1)
    assert (first.x, first.y) == pytest.approx((0.1, 0.0))
    np.testing.assert_allclose(first.centres(np.array([2.0])), [[1.1, 0.0]])
    np.testing.assert_allclose(third.centres(np.array([2.0])), [[0.0, 1.9]])
    assert robot2.values() == {'peers_avoided': 2, 'peer_plans_used': 2,
                               'peer_messages_rejected': 0}
    robot1 = _predictions('robot1')  # and robot1 keeps only the two footprints from robot2
    robot1.on_plan('robot2', *_plan(10.0, (3.0, 0.0), (-0.5, 0.0)))
    (second,) = robot1.obstacles(10.2)
    assert second.radius == pytest.approx(0.8) and robot1.ranked_before('robot0')


def test_a_stale_plan_gives_way_to_constant_velocity_from_the_estimate():
    robot2 = _predictions('robot2')
    robot2.on_plan('robot1', *_plan(10.0, (0.0, 0.0), (0.5, 0.0)))
    robot2.on_estimate('robot1', 10.5, (1.0, 1.0, np.pi / 2), 0.3)
    (peer,) = robot2.obstacles(10.7)  # the plan is 0.7 s old: stale
    assert not peer.path and peer.radius == pytest.approx(1.1)
    assert (peer.x, peer.y) == pytest.approx((1.0, 1.06))
    assert (peer.vx, peer.vy) == pytest.approx((0.0, 0.3), abs=1e-12)
    assert robot2.plans_used == 0
    assert robot2.obstacles(12.0) == ()  # nothing heard for more than peer_timeout


@pytest.mark.parametrize('times, poses', [
    (np.array([0.0, 0.0]), np.zeros((2, 3))),  # times not increasing
    (np.array([0.0, 1.0]), np.array([[0.0, np.nan, 0.0], [1.0, 0.0, 0.0]])),
    (np.array([0.0]), np.zeros((1, 3))),  # one pose
    (np.array([0.0, 1.0, 2.0]), np.zeros((2, 3))),  # sizes differ
])
def test_an_unreadable_plan_is_refused_and_counted(times, poses):
    robot2 = _predictions('robot2')
    assert not robot2.on_plan('robot1', times, poses)
    assert not robot2.on_estimate('robot1', 1.0, (np.inf, 0.0, 0.0), 0.0)
    assert robot2.rejected == 2 and robot2.obstacles(1.0) == ()


def test_an_older_message_does_not_replace_a_newer_one():
    robot2 = _predictions('robot2')
    robot2.on_plan('robot1', *_plan(10.0, (0.0, 0.0), (0.5, 0.0)))
    robot2.on_plan('robot1', *_plan(9.0, (5.0, 5.0), (0.0, 0.0)))  # overtaken on the way
    robot2.on_estimate('robot3', 10.0, (2.0, 0.0, 0.0), 0.0)
    robot2.on_estimate('robot3', 9.5, (7.0, 0.0, 0.0), 0.0)
    near, far = robot2.obstacles(10.0)
    assert (near.x, far.x) == pytest.approx((0.0, 2.0))

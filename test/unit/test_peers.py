"""The other robots of a shared world (peers.py): where they are, contacts, bad input."""

import math

import numpy as np
from p3at_nmpc.config import ConfigError, SharedConfig
from p3at_nmpc.peers import Peers, PeersConfig
from p3at_nmpc.perception.laser import LaserConfig
from p3at_nmpc.plant import Plant
import pytest


def test_a_peer_is_a_disc_carried_on_at_its_speed_until_it_falls_silent():
    peers = Peers(PeersConfig(peers=('robot2',), peer_timeout=1.0), radius=0.4)
    assert peers.update('robot2', (1.0, 2.0, math.pi / 2), 0.5, 10.0)
    (disc,) = peers.at(10.4)
    assert (disc.x, disc.y, disc.radius) == pytest.approx((1.0, 2.2, 0.4))
    assert (disc.vx, disc.vy) == pytest.approx((0.0, 0.5))
    assert peers.at(11.5) == () and peers.names(11.5) == ()


def test_contacts_count_once_each_and_the_least_distance_is_kept():
    peers = Peers(PeersConfig(peers=('a', 'b')), radius=0.4)
    peers.update('a', (1.0, 0.0, 0.0), 0.0, 0.0)
    peers.update('b', (-3.0, 0.0, 0.0), 0.0, 0.0)
    for x in np.linspace(0.0, 0.5, 20):  # into a: centres 0.5 m apart, less than 0.8
        peers.track((x, 0.0), 0.1)
    assert peers.collisions == 1 and peers.min_distance == pytest.approx(0.5)
    peers.track((0.0, 3.0), 0.2)  # apart again
    peers.track((0.8, 0.0), 0.3)  # and touching again
    assert peers.collisions == 2
    assert peers.values()['robot_collisions'] == 2


def test_an_unreadable_or_overtaken_pose_changes_nothing():
    peers = Peers(PeersConfig(peers=('a',)))
    assert not peers.update('a', (math.nan, 0.0, 0.0), 0.0, 1.0)
    assert peers.rejected == 1 and peers.at(1.0) == ()
    peers.update('a', (1.0, 0.0, 0.0), 0.0, 2.0)
    peers.update('a', (5.0, 0.0, 0.0), 0.0, 1.5)  # older: ignored
    assert peers.at(2.0)[0].x == 1.0


@pytest.mark.parametrize('names', [('robot2', 'robot2'), ('',), ('/',)])
def test_a_repeated_or_empty_namespace_is_refused(names):
    with pytest.raises(ConfigError, match='world.peers'):
        PeersConfig(peers=names)


def test_the_plant_s_laser_sees_a_peer_and_counts_running_into_it():
    plant = Plant(SharedConfig(obstacles_x=(), obstacles_y=(), obstacles_radius=(),
                               initial_pose=(0.0, 0.0, 0.0), seed=3))
    plant.peers.config = PeersConfig(peers=('robot2',))
    plant.peers.update('robot2', (2.0, 0.0, math.pi), 0.0, 0.0)
    laser = LaserConfig(sigma=0.0)
    ahead = plant.scan(laser)[len(laser.angles) // 2]
    assert ahead == pytest.approx(2.0 - 0.4 - plant.shared.laser_mount[0], abs=1e-6)
    for _ in range(40):
        plant.peers.update('robot2', (2.0, 0.0, math.pi), 0.0, plant.t)
        plant.step(np.array([0.5, 0.0]), 0.1)
    assert plant.peers.collisions == 1 and plant.collisions == 0

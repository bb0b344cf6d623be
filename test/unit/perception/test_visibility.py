"""Whether a scan should show a disc (perception/visibility.py): view, range, occlusion."""

import math

import numpy as np
from p3at_nmpc.perception.laser import Scan
from p3at_nmpc.perception.visibility import in_view
import pytest
from support.ray_caster import ANGLE_MAX, RAYS, SCAN

LASER = (0.0, 0.0, 0.0)


def scan(value=math.inf, **rays):
    ranges = np.full(RAYS, value)
    for name, reading in rays.items():
        ranges[int(name[1:])] = reading
    return Scan(0.0, ranges, angle_max=ANGLE_MAX, **SCAN)


def seen(s, centre, radius=0.3, laser=LASER, usable=8.0):
    return in_view(s, laser, centre, radius, usable, tolerance=0.12)


def test_a_disc_ahead_in_range_with_nothing_in_front_is_in_view():
    assert seen(scan(), (3.0, 0.0))
    assert seen(scan(), (1.0, 2.0))  # 63 deg to the left


@pytest.mark.parametrize('centre', [(-3.0, 0.0), (0.0, 2.0), (0.1, -2.0), (0.0, -0.2)])
def test_a_disc_behind_beside_on_the_edge_or_around_the_laser_is_not(centre):
    assert not seen(scan(), centre)


def test_the_laser_s_own_pose_turns_its_view():
    assert not seen(scan(), (3.0, 0.0), laser=(0.0, 0.0, math.pi))
    assert seen(scan(), (-3.0, 0.0), laser=(0.0, 0.0, math.pi))


def test_a_disc_beyond_the_range_used_is_not_in_view():
    assert not seen(scan(), (7.5, 0.0), usable=7.0)
    assert seen(scan(), (7.5, 0.0))
    assert not seen(scan(), (7.9, 0.0), usable=20.0)  # beyond the laser's range_max


def test_a_nearer_return_hides_it_and_its_own_return_does_not():
    centre_ray = 180  # straight ahead
    assert not seen(scan(**{f'r{centre_ray}': 1.0}), (3.0, 0.0))
    assert seen(scan(**{f'r{centre_ray}': 2.7}), (3.0, 0.0))  # its near side
    assert seen(scan(**{f'r{centre_ray}': 2.6}), (3.0, 0.0))  # within the tolerance


@pytest.mark.parametrize('reading', [math.nan, -math.inf])
def test_an_unreadable_ray_towards_it_says_nothing(reading):
    assert not seen(scan(**{'r180': reading}), (3.0, 0.0))

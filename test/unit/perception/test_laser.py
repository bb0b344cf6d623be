"""
The simulated laser (perception/laser.py): ray casting, REP-117 ranges, noise, the mount.

Statistical tests use fixed seeds and bounds at 99.9 % confidence, as in test_plant.py.
"""

import math

import numpy as np
from p3at_nmpc.config import ConfigError, from_values
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.perception.laser import (laser_pose, LaserConfig, ray_distances, Scan,
                                        scan_ranges)
import pytest
from scipy import stats

CONFIDENCE = 0.999
Z = stats.norm.ppf(0.5 + CONFIDENCE / 2)
ORIGIN = np.array([0.0, 0.0, 0.0])
NOISELESS = LaserConfig(enabled=True, sigma=0.0)


def test_the_defaults_are_the_lms200_at_half_a_degree():
    laser = LaserConfig(enabled=True)
    assert laser.count == 361
    assert laser.angles[0] == pytest.approx(-math.pi / 2)
    assert laser.last_angle == pytest.approx(math.pi / 2, abs=1e-12)
    assert laser.period == pytest.approx(1 / 10.0)
    assert (laser.range_min, laser.range_max, laser.sigma) == (0.05, 8.0, 0.01)
    np.testing.assert_allclose(np.diff(laser.angles), math.radians(0.5))


def test_the_last_ray_is_at_or_below_angle_max():
    laser = LaserConfig(enabled=True, angle_min=0.0, angle_max=1.0, angle_increment=0.3)
    np.testing.assert_allclose(laser.angles, [0.0, 0.3, 0.6, 0.9])


@pytest.mark.parametrize('values, words', [
    ({'sensors.scan.angle_min': 1.0, 'sensors.scan.angle_max': 1.0}, 'angle_min'),
    ({'sensors.scan.range_min': 9.0}, 'range_min'),
    ({'sensors.scan.rate': 0.0}, 'sensors.scan.rate'),
])
def test_an_empty_field_of_view_range_or_rate_is_refused(values, words):
    with pytest.raises(ConfigError, match=words):
        from_values(LaserConfig, values)


def test_a_ray_hits_a_circle_at_the_analytic_distance():
    # Ray at angle a from the origin; circle at (4, 1), r = 0.5: s = b - sqrt(b^2 - c).
    obstacles = [Obstacle(4.0, 1.0, 0.5)]
    angles = np.array([0.0, 0.2, math.atan2(1.0, 4.0), 0.3])
    got = ray_distances(ORIGIN, angles, obstacles)
    for a, s in zip(angles, got):
        b = 4.0 * math.cos(a) + 1.0 * math.sin(a)
        c = 17.0 - 0.25
        expected = b - math.sqrt(b * b - c) if b * b > c else math.inf
        assert s == pytest.approx(expected, rel=1e-12)
    assert got[2] == pytest.approx(math.sqrt(17.0) - 0.5)  # through the centre
    assert math.isinf(got[0]) and np.all(np.isfinite(got[1:]))


def test_the_nearest_of_several_obstacles_is_returned():
    obstacles = [Obstacle(5.0, 0.0, 0.5), Obstacle(2.0, 0.0, 0.3), Obstacle(-1.0, 0.0, 0.2)]
    assert ray_distances(ORIGIN, np.array([0.0]), obstacles)[0] == pytest.approx(1.7)


def test_a_tangent_ray_and_a_miss_return_nothing():
    obstacles = [Obstacle(5.0, 1.0, 1.0)]  # the x axis touches it at (5, 0)
    got = ray_distances(ORIGIN, np.array([0.0, -0.1, math.pi / 2]), obstacles)
    assert np.all(np.isposinf(got))
    laser = LaserConfig(enabled=True)
    assert np.all(np.isposinf(scan_ranges(got, laser, np.random.default_rng(1))))


def test_an_obstacle_behind_the_laser_is_not_seen_by_a_ray_pointing_away():
    got = ray_distances(ORIGIN, np.array([0.0]), [Obstacle(-3.0, 0.0, 0.5)])
    assert math.isinf(got[0])


def test_no_obstacles_give_no_returns():
    assert np.all(np.isposinf(ray_distances(ORIGIN, LaserConfig(enabled=True).angles, [])))


def test_beyond_range_max_is_inf_and_within_it_a_return():
    laser = LaserConfig(enabled=True, range_max=8.0, sigma=0.0)
    near = scan_ranges(ray_distances(ORIGIN, np.array([0.0]), [Obstacle(8.4, 0, 0.5)]), laser)
    far = scan_ranges(ray_distances(ORIGIN, np.array([0.0]), [Obstacle(8.6, 0, 0.5)]), laser)
    assert near[0] == pytest.approx(7.9) and np.isposinf(far[0])


def test_closer_than_range_min_is_minus_inf():
    laser = LaserConfig(enabled=True, range_min=0.05)
    distances = ray_distances(ORIGIN, np.array([0.0]), [Obstacle(0.53, 0.0, 0.5)])
    assert distances[0] == pytest.approx(0.03)
    assert np.isneginf(scan_ranges(distances, laser, np.random.default_rng(1))[0])


def test_inside_an_obstacle_every_ray_reads_minus_inf():
    laser = LaserConfig(enabled=True)
    obstacles = [Obstacle(0.1, 0.0, 0.5), Obstacle(3.0, 0.0, 0.5)]
    distances = ray_distances(ORIGIN, laser.angles, obstacles)
    assert np.all(distances == 0.0)
    assert np.all(np.isneginf(scan_ranges(distances, laser, np.random.default_rng(1))))


def test_the_field_of_view_is_respected():
    laser = LaserConfig(enabled=True, sigma=0.0)  # +-90 deg about the laser's x axis
    ahead, left, behind = Obstacle(3.0, 0.0, 0.3), Obstacle(0.0, 3.0, 0.3), Obstacle(-3.0, 0, 0.3)
    for obstacle, seen in ((ahead, True), (left, True), (behind, False)):
        ranges = scan_ranges(ray_distances(ORIGIN, laser.angles, [obstacle]), laser)
        assert np.any(np.isfinite(ranges)) == seen
    narrow = LaserConfig(enabled=True, angle_min=-0.5, angle_max=0.5, sigma=0.0)
    ranges = scan_ranges(ray_distances(ORIGIN, narrow.angles, [left]), narrow)
    assert np.all(np.isposinf(ranges))
    hit = np.flatnonzero(np.isfinite(scan_ranges(
        ray_distances(ORIGIN, laser.angles, [left]), laser)))
    assert np.all(np.abs(laser.angles[hit] - math.pi / 2) < 0.11)  # atan(0.3 / 3) = 0.0997


def test_the_mount_offsets_and_turns_the_laser():
    pose = np.array([1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(laser_pose(pose, (0.16, 0.0, 0.0)), [1.0, 2.16, math.pi / 2],
                               atol=1e-12)
    np.testing.assert_allclose(laser_pose(pose, (0.2, 0.1, 0.3)),
                               [0.9, 2.2, math.pi / 2 + 0.3], atol=1e-12)
    # An obstacle 3 m ahead of the robot's centre is 3 - 0.16 m ahead of a forward laser.
    origin = laser_pose(pose, (0.16, 0.0, 0.0))
    got = ray_distances(origin, np.array([0.0]), [Obstacle(1.0, 5.0, 0.5)])
    assert got[0] == pytest.approx(3.0 - 0.16 - 0.5)
    # A laser mounted facing left sees at its angle 0 what lies to the robot's left.
    turned = laser_pose(np.zeros(3), (0.0, 0.0, math.pi / 2))
    got = ray_distances(turned, np.array([0.0, -math.pi / 2]), [Obstacle(0.0, 2.0, 0.5)])
    assert got[0] == pytest.approx(1.5) and math.isinf(got[1])


def test_noise_has_the_configured_sigma_and_zero_mean():
    laser = LaserConfig(enabled=True, sigma=0.01)
    distances = ray_distances(ORIGIN, laser.angles, [Obstacle(3.0, 0.0, 1.0)])
    hit = np.isfinite(distances)
    rng = np.random.default_rng(7)
    errors = np.concatenate([scan_ranges(distances, laser, rng)[hit] - distances[hit]
                             for _ in range(200)])
    n = errors.size
    statistic = float(np.sum(errors**2)) / laser.sigma**2
    lo, hi = stats.chi2.ppf([(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2], n)
    assert lo <= statistic <= hi, np.std(errors)
    assert abs(errors.mean()) <= Z * laser.sigma / math.sqrt(n)


def test_noise_never_makes_a_phantom_a_negative_range_or_loses_a_return():
    # Large noise at the limits: returns near range_min and range_max, and empty rays.
    laser = LaserConfig(enabled=True, sigma=0.5, range_min=0.05, range_max=8.0)
    obstacles = [Obstacle(0.6, 0.0, 0.5), Obstacle(0.0, 8.4, 0.5), Obstacle(0.0, -8.6, 0.5)]
    distances = ray_distances(ORIGIN, laser.angles, obstacles)
    rng = np.random.default_rng(3)
    for _ in range(200):
        ranges = scan_ranges(distances, laser, rng)
        returns = (distances >= laser.range_min) & (distances <= laser.range_max)
        assert np.all(np.isfinite(ranges) == returns)
        assert np.all(ranges[returns] >= laser.range_min)
        assert np.all(ranges[returns] <= laser.range_max)
        assert np.all(np.isposinf(ranges[distances > laser.range_max]))
        assert np.all(np.isneginf(ranges[distances < laser.range_min]))


def test_the_noise_stream_draws_one_number_per_ray_whatever_is_hit():
    laser = LaserConfig(enabled=True)
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    scan_ranges(np.full(laser.count, np.inf), laser, a)
    scan_ranges(np.full(laser.count, 2.0), laser, b)
    assert a.standard_normal() == b.standard_normal()


def test_a_scan_knows_its_angles():
    scan = Scan(1.5, np.array([1.0, np.inf, 2.0]), -0.1, 0.1, 0.05, 8.0)
    np.testing.assert_allclose(scan.angles, [-0.1, 0.0, 0.1])

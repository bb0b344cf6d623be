"""
plant_node's simulated laser over real DDS: ``scan`` at its rate, its geometry, its ranges.

One plant runs in its own process with ``config/p3at.yaml``, the robot standing at the
origin facing +x without motion noise, a standing obstacle straight ahead and one that walks
away along the laser's left ray.  The moving obstacle's position comes from ``world/markers``
(republished while it moves, stamped at the plant time of the positions it shows), so that
each scan's range to it is predicted without knowing when the plant started.
"""

from __future__ import annotations

import math

import numpy as np
from p3at_nmpc.app.launcher import NodeGroup, NodeSpec
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.perception.laser import laser_pose, ray_distances
from p3at_nmpc.ros.conversions import stamp_to_seconds
import pytest
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from support.paths import CONFIG
from support.rosprobe import Probe
from visualization_msgs.msg import MarkerArray

pytestmark = pytest.mark.ros

RATE = 25.0  # [Hz] not the default 10: the node takes the configured rate
SIGMA = 0.01
MOUNT = (0.16, 0.0, 0.0)
AHEAD = Obstacle(3.0, 0.0, 0.5)  # stands, straight ahead: the ray at angle 0 meets it
LEFT_SPEED = 0.25  # [m/s] the second walks away along the laser's +90 deg ray
PARAMS = {
    'initial_pose': [0.0, 0.0, 0.0], 'noise.alpha': [0.0, 0.0, 0.0, 0.0],
    'obstacles.x': [AHEAD.x, MOUNT[0]], 'obstacles.y': [AHEAD.y, 1.5],
    'obstacles.radius': [AHEAD.radius, 0.3], 'obstacles.velocity.x': [0.0, 0.0],
    'obstacles.velocity.y': [0.0, LEFT_SPEED], 'sensors.scan.mount': list(MOUNT),
    'sensors.scan.rate': RATE, 'sensors.scan.sigma': SIGMA, 'sensors.scan.enabled': True,
}
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
LASER = laser_pose(np.zeros(3), MOUNT)


@pytest.fixture(scope='module')
def plant(tmp_path_factory):
    """Start plant_node; record scan and world/markers for a few seconds."""
    with NodeGroup(tmp_path_factory.mktemp('scan')) as group:
        node = group.start(NodeSpec('plant_node', [CONFIG], dict(PARAMS)))
        probe = Probe()
        probe.subscribe('scan', LaserScan, qos_profile_sensor_data)  # as it is published
        probe.subscribe('world/markers', MarkerArray, LATCHED)
        assert probe.spin_until(lambda: len(probe.messages['scan']) > 5, 20.0), node.output()
        probe.spin_for(3.0)
        yield probe, node
        probe.close()


def _stamps(scans: list[LaserScan]) -> np.ndarray:
    return np.array([stamp_to_seconds(s.header.stamp) for s in scans])


def test_scans_come_at_the_configured_rate_with_the_laser_geometry(plant):
    probe, node = plant
    scans = probe.messages['scan']
    stamps = _stamps(scans)
    # Stamped at the scan times, every 1 / rate (in order, none doubled; a loaded machine may
    # lose one on the way). Stamps are epoch seconds of float64: exact to a microsecond.
    periods = np.diff(stamps) * RATE
    np.testing.assert_allclose(periods, np.round(periods), atol=1e-6 * RATE)
    assert np.all(np.round(periods) >= 1) and np.mean(np.round(periods) == 1) > 0.9, periods
    arrived = np.array(probe.times['scan'])
    span = arrived[-1] - arrived[0]
    assert len(scans) - 1 >= 0.7 * RATE * span, (len(scans), span)  # and delivered as fast
    scan = scans[-1]
    assert scan.header.frame_id == 'laser'
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle_max == pytest.approx(math.pi / 2)
    assert scan.angle_increment == pytest.approx(math.radians(0.5))
    assert len(scan.ranges) == 361
    assert scan.time_increment == 0.0
    assert scan.scan_time == pytest.approx(1.0 / RATE)
    assert (scan.range_min, scan.range_max) == pytest.approx((0.05, 8.0))
    assert np.isposinf(scan.ranges[0])  # nothing on the right


def test_the_range_to_the_obstacle_straight_ahead_matches(plant):
    probe, _ = plant
    ahead = np.array([s.ranges[180] for s in probe.messages['scan']], dtype=float)
    expected = AHEAD.x - MOUNT[0] - AHEAD.radius  # 2.34 m
    assert np.all(np.abs(ahead - expected) < 5 * SIGMA), ahead
    assert abs(ahead.mean() - expected) < 3 * SIGMA / math.sqrt(len(ahead)), ahead.mean()
    assert np.std(ahead) == pytest.approx(SIGMA, rel=0.5)


def _left_obstacle(markers: MarkerArray) -> tuple[float, float, float]:
    """Return (stamp, x, y) of the moving obstacle's marker."""
    for m in markers.markers:
        if m.ns == 'obstacles' and m.id == 1:
            return stamp_to_seconds(m.header.stamp), m.pose.position.x, m.pose.position.y
    raise AssertionError('no marker of the moving obstacle')


def test_markers_show_the_moving_obstacle_where_it_is(plant):
    probe, _ = plant
    shown = [_left_obstacle(m) for m in probe.messages['world/markers']]
    assert len(shown) >= 4, shown  # 2 Hz while it moves, over 3 s and more
    for (t0, x0, y0), (t1, x1, y1) in zip(shown, shown[1:]):
        assert t1 > t0 and x1 == pytest.approx(x0)
        assert y1 - y0 == pytest.approx(LEFT_SPEED * (t1 - t0), abs=1e-6)


def test_the_moving_obstacle_s_range_changes_as_predicted(plant):
    probe, _ = plant
    t_m, x_m, y_m = _left_obstacle(probe.messages['world/markers'][-1])
    scans = probe.messages['scan']
    stamps = _stamps(scans)
    left = np.array([s.ranges[360] for s in scans], dtype=float)  # the +90 deg ray
    predicted = np.array([
        ray_distances(LASER, np.array([math.pi / 2]),
                      [Obstacle(x_m, y_m + LEFT_SPEED * (t - t_m), 0.3)])[0]
        for t in stamps])
    assert np.ptp(predicted) > 0.5  # it walked more than half a metre meanwhile
    assert np.all(np.abs(left - predicted) < 5 * SIGMA), np.abs(left - predicted).max()
    slope = np.polyfit(stamps - stamps[0], left, 1)[0]
    assert slope == pytest.approx(LEFT_SPEED, abs=0.03)


def test_scans_stop_when_the_laser_is_turned_off(plant):
    probe, _ = plant
    results = probe.set_parameters('/p3at_plant', {'sensors.scan.enabled': False})
    assert all(r.successful for r in results)
    probe.spin_for(0.5)
    count = len(probe.messages['scan'])
    probe.spin_for(1.0)
    assert len(probe.messages['scan']) == count

"""plant_node over real DDS, in a separate process, driven by the test's cmd_vel."""

from __future__ import annotations

import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
from p3at_nmpc.app.launcher import NodeGroup, NodeSpec, overrides_yaml
from p3at_nmpc.model import landmark_measurement_np, rk4_np
from p3at_nmpc.ros.conversions import (parse_heading, parse_landmarks, pose_from_odometry,
                                       stamp_to_seconds)
import pytest
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import Imu, PointCloud2, PointField
from support.paths import CONFIG
from support.rosprobe import Probe
from visualization_msgs.msg import MarkerArray

pytestmark = pytest.mark.ros

LANDMARKS = np.array([[4.0, 4.0], [-4.0, 4.0], [-4.0, -4.0], [4.0, -4.0]])
NO_NOISE = {'noise.alpha': [0.0, 0.0, 0.0, 0.0]}


def _values(diag: DiagnosticArray, name: str = 'p3at_plant') -> dict[str, str]:
    for status in diag.status:
        if status.name == name:
            return {kv.key: kv.value for kv in status.values}
    return {}


@pytest.fixture
def plant(tmp_path, request):
    """Start plant_node with config/p3at.yaml plus the test's parameter overrides."""
    params = getattr(request, 'param', {})
    with NodeGroup(tmp_path) as group:
        node = group.start(NodeSpec('plant_node', [CONFIG], dict(params)))
        probe = Probe()
        probe.subscribe('ground_truth/odom', Odometry)
        probe.subscribe('sensors/heading', Imu, qos_profile_sensor_data)
        probe.subscribe('sensors/landmarks', PointCloud2, qos_profile_sensor_data)
        probe.subscribe('/diagnostics', DiagnosticArray)
        assert probe.spin_until(lambda: len(probe.messages['ground_truth/odom']) > 2, 20.0), \
            node.output()
        yield probe, node
        probe.close()


def _drive(probe: Probe, v: float, w: float, seconds: float) -> None:
    pub = probe.publisher('cmd_vel', Twist)
    msg = Twist()
    msg.linear.x, msg.angular.z = v, w
    probe.spin_for(seconds, every=lambda: pub.publish(msg), period=0.02)


@pytest.mark.parametrize('plant', [NO_NOISE], indirect=True)
def test_ground_truth_follows_the_unicycle(plant):
    probe, node = plant
    _drive(probe, 0.5, 0.4, 2.0)
    odoms = probe.messages['ground_truth/odom'][-8:]
    # Under a constant command, consecutive ground-truth poses are RK4 arcs of (1).
    for a, b in zip(odoms, odoms[1:]):
        pa, _ = pose_from_odometry(a)
        pb, _ = pose_from_odometry(b)
        dt = stamp_to_seconds(b.header.stamp) - stamp_to_seconds(a.header.stamp)
        assert 0.05 < dt < 0.2
        expected = rk4_np(pa, np.array([0.5, 0.4]), dt, 20)
        assert np.allclose(pb[:2], expected[:2], atol=2e-3), (pb, expected)
        assert abs(b.twist.twist.linear.x - 0.5) < 1e-9
        assert abs(b.twist.twist.angular.z - 0.4) < 1e-9


def test_sensor_topics_carry_the_documented_layout(plant):
    probe, _ = plant
    probe.spin_until(lambda: len(probe.messages['sensors/landmarks']) > 3, 5.0)
    cloud = probe.messages['sensors/landmarks'][-1]
    layout = [(f.name, f.datatype, f.offset, f.count) for f in cloud.fields]
    assert layout == [('x', PointField.FLOAT32, 0, 1), ('y', PointField.FLOAT32, 4, 1),
                      ('z', PointField.FLOAT32, 8, 1), ('range', PointField.FLOAT32, 12, 1),
                      ('bearing', PointField.FLOAT32, 16, 1), ('id', PointField.UINT32, 20, 1)]
    assert cloud.header.frame_id == 'base_link' and cloud.width == 4
    ids, ranges, bearings, skipped = parse_landmarks(cloud, 4)
    assert skipped == 0 and sorted(ids) == [0, 1, 2, 3]
    stamp = cloud.header.stamp
    truth = [o for o in probe.messages['ground_truth/odom'] if o.header.stamp == stamp]
    assert truth, 'ground truth and sensors of a sample share one stamp'
    pose, _ = pose_from_odometry(truth[0])
    expected = landmark_measurement_np(pose, LANDMARKS[ids])
    assert np.all(np.abs(ranges - expected[:, 0]) < 6 * 0.01)
    assert np.all(np.abs(bearings - expected[:, 1]) < 6 * 0.001)
    heading = [m for m in probe.messages['sensors/heading'] if m.header.stamp == stamp]
    assert heading and abs(parse_heading(heading[0]) - pose[2]) < 6 * 0.001
    assert heading[0].angular_velocity_covariance[0] == -1.0
    assert heading[0].orientation_covariance[8] == pytest.approx(0.001 ** 2)


def test_world_markers_are_latched(plant):
    probe, _ = plant
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.subscribe('world/markers', MarkerArray, latched)
    assert probe.spin_until(lambda: probe.messages['world/markers'], 5.0)
    namespaces = [m.ns for m in probe.messages['world/markers'][0].markers]
    assert namespaces.count('obstacles') == 1 and namespaces.count('landmarks') == 4


@pytest.mark.parametrize('plant', [NO_NOISE], indirect=True)
def test_watchdog_stops_the_robot(plant):
    probe, _ = plant
    _drive(probe, 0.4, 0.0, 1.0)
    moving = probe.messages['ground_truth/odom'][-1]
    assert moving.twist.twist.linear.x == pytest.approx(0.4)
    probe.spin_for(1.5)  # no command for longer than cmd_vel_timeout (0.5 s)
    last = probe.messages['ground_truth/odom'][-5:]
    assert all(o.twist.twist.linear.x == 0.0 for o in last)
    poses = [pose_from_odometry(o)[0] for o in last]
    assert np.ptp(np.array(poses), axis=0).max() < 1e-9
    assert probe.spin_until(
        lambda: _values(probe.messages['/diagnostics'][-1]).get('watchdog_stops') == '1', 3.0)


@pytest.mark.parametrize('plant', [NO_NOISE], indirect=True)
def test_nan_command_is_rejected_and_stops(plant):
    probe, _ = plant
    _drive(probe, 0.4, 0.0, 0.5)
    _drive(probe, float('nan'), 0.0, 0.3)
    last = probe.messages['ground_truth/odom'][-1]
    assert last.twist.twist.linear.x == 0.0
    assert np.all(np.isfinite(pose_from_odometry(last)[0]))

    def rejected() -> int:
        diags = probe.messages['/diagnostics']
        return int(_values(diags[-1]).get('cmd_vel_rejected', 0)) if diags else 0
    assert probe.spin_until(lambda: rejected() >= 10, 3.0)


@pytest.mark.parametrize('name, value', [('dt', -1.0), ('cmd_vel_timeout', 0.0),
                                         ('trajectory.kind', 'square'), ('rate', 'fast'),
                                         ('initial_pose', [1.0, 2.0])])
def test_bad_parameter_fails_startup_with_one_line(tmp_path, name, value):
    overrides = tmp_path / 'bad.yaml'
    overrides.write_text(overrides_yaml('p3at_plant', {name: value}))
    # Only the bad file: rcl keeps an earlier file's value when a later one changes its type.
    result = subprocess.run([sys.executable, '-m', 'p3at_nmpc.ros.plant_node', '--ros-args',
                             '--params-file', str(overrides)],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert f"'{name}'" in lines[0] and 'allowed' in lines[0]
    assert 'Traceback' not in result.stderr + result.stdout


def test_namespace_moves_every_topic(tmp_path):
    with NodeGroup(tmp_path) as group:
        group.start(NodeSpec('plant_node', [CONFIG], namespace='robot1'))
        probe = Probe()
        probe.subscribe('/robot1/ground_truth/odom', Odometry)
        expected = {'/robot1/cmd_vel', '/robot1/ground_truth/odom', '/robot1/sensors/heading',
                    '/robot1/sensors/landmarks', '/robot1/world/markers'}

        def topics() -> set[str]:
            return {name for name, _ in probe.node.get_topic_names_and_types()}
        assert probe.spin_until(lambda: expected <= topics(), 20.0), topics()
        assert not {'/ground_truth/odom', '/sensors/heading', '/cmd_vel'} & topics()
        probe.close()

"""
ekf_node and mhe_node over real DDS, beside plant_node, driven by the test's cmd_vel.

One plant runs in its own process with ``config/p3at.yaml``; both estimators listen to it
(the MHE's output remapped to ``mhe/odometry/filtered``).  The test drives the plant with a
scripted command (a ramp to 0.5 m/s on a 0.3 rad/s turn) and, half-way, publishes malformed
PointCloud2 messages stamped like a real sample.
"""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
from p3at_nmpc.launcher import NodeGroup, NodeSpec
from p3at_nmpc.ros.conversions import landmarks_msg, pose_from_odometry
from p3at_nmpc.ros.ekf_node import EkfNode
from p3at_nmpc.ros.estimator_node import RELIABLE
from p3at_nmpc.ros.mhe_node import MheNode
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rosprobe import Probe
from sensor_msgs.msg import PointCloud2

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'p3at.yaml'
TOPICS = {'ekf_estimator': 'odometry/filtered', 'mhe_estimator': 'mhe/odometry/filtered'}
DRIVE = 6.0  # [s]


def _malformed(stamp) -> list[PointCloud2]:
    """Return a cloud without its 'id' field, one with a short buffer, one with id 9."""
    no_id = landmarks_msg(stamp, [0], [5.0], [0.1])
    no_id.fields = [f for f in no_id.fields if f.name != 'id']
    short = landmarks_msg(stamp, [0, 1], [5.0, 6.0], [0.1, 0.2])
    short.data = short.data[:-4]
    unknown = landmarks_msg(stamp, [9], [5.0], [0.1])
    return [no_id, short, unknown]


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    """Drive the plant with both estimators listening; return the probe's recordings."""
    with NodeGroup(tmp_path_factory.mktemp('estimator_nodes')) as group:
        nodes = [group.start(NodeSpec('plant_node', [CONFIG])),
                 group.start(NodeSpec('ekf_node', [CONFIG])),
                 group.start(NodeSpec('mhe_node', [CONFIG],
                                      remaps={'odometry/filtered': TOPICS['mhe_estimator']}))]
        probe = Probe('estimator_nodes_probe')
        for topic in TOPICS.values():
            probe.subscribe(topic, Odometry, RELIABLE)
        probe.subscribe('ground_truth/odom', Odometry, RELIABLE)
        probe.subscribe('/diagnostics', DiagnosticArray)
        ready = probe.spin_until(
            lambda: all(len(probe.messages[t]) > 2 for t in TOPICS.values()), 30.0)
        assert ready, '\n'.join(n.output() for n in nodes)
        cmd = probe.publisher('cmd_vel', Twist, RELIABLE)
        clouds = probe.publisher('sensors/landmarks', PointCloud2, qos_profile_sensor_data)
        start = len(probe.messages['ground_truth/odom'])
        ticks = iter(range(10 ** 6))

        def every() -> None:
            k = next(ticks)
            msg = Twist()
            msg.linear.x, msg.angular.z = min(0.5, 0.01 * k), 0.3
            cmd.publish(msg)
            if k == int(0.5 * DRIVE / 0.02):
                for bad in _malformed(probe.messages['ground_truth/odom'][-1].header.stamp):
                    clouds.publish(bad)

        probe.spin_for(DRIVE, every=every, period=0.02)
        cmd.publish(Twist())
        probe.spin_for(1.5)
        assert not group.failed(), '\n'.join(n.output() for n in nodes)
        yield probe, start
        probe.close()


def _last_values(probe: Probe, name: str) -> dict[str, str]:
    for diag in reversed(probe.messages['/diagnostics']):
        for status in diag.status:
            if status.name == name:
                return {kv.key: kv.value for kv in status.values}
    return {}


@pytest.mark.slow
@pytest.mark.parametrize('node', TOPICS)
def test_odometry_filtered_stays_within_3_sigma_of_ground_truth(run, node):
    """Every pose component within 3 sigma in 95 % of the samples, and never beyond 5."""
    probe, start = run
    truth = {(m.header.stamp.sec, m.header.stamp.nanosec): pose_from_odometry(m)[0]
             for m in probe.messages['ground_truth/odom'][start:]}
    ratios = []
    for msg in probe.messages[TOPICS[node]]:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if key in truth:
            pose, cov = pose_from_odometry(msg)
            assert msg.header.frame_id == 'odom' and msg.child_frame_id == 'base_link'
            assert np.all(np.isfinite(pose)) and np.all(np.linalg.eigvalsh(cov) > 0.0)
            error = pose - truth[key]
            error[2] = np.angle(np.exp(1j * error[2]))
            ratios.append(np.abs(error) / np.sqrt(np.diag(cov)))
    ratios = np.array(ratios)
    assert len(ratios) > 0.8 * DRIVE / 0.1
    print(f'\n{node}: {len(ratios)} samples, largest |error| / sigma per axis '
          f'{np.round(ratios.max(axis=0), 2)}')
    assert np.mean(ratios <= 3.0) >= 0.95
    assert ratios.max() <= 5.0


@pytest.mark.slow
@pytest.mark.parametrize('node', TOPICS)
def test_malformed_clouds_are_rejected_counted_and_the_diagnostics_filled(run, node):
    probe, _ = run
    values = _last_values(probe, node)
    for key in ('update_time_ms', 'update_time_ms_max', 'measurements_used',
                'messages_rejected'):
        float(values[key])  # present, a plain decimal
    assert int(values['messages_rejected']) == 3
    assert int(values['measurements_used']) > DRIVE / 0.1
    assert 0.0 < float(values['update_time_ms']) <= float(values['update_time_ms_max'])


@pytest.mark.parametrize('node_class', [EkfNode, MheNode])
def test_runtime_changes_reach_the_estimator_and_a_new_landmark_count_is_refused(node_class):
    if not rclpy.ok():
        rclpy.init()
    node = node_class()
    try:
        result = node.set_parameters([Parameter('noise.sigma_range', value=0.02),
                                      Parameter('control_variance_floor', value=1e-6)])
        assert all(r.successful for r in result)
        assert node.estimator.shared.sigma_range == 0.02
        assert node.estimator.config.control_variance_floor == 1e-6
        refused = node.set_parameters([Parameter('landmarks.x', value=[1.0, 2.0]),
                                       Parameter('landmarks.y', value=[1.0, 2.0])])
        assert not any(r.successful for r in refused)
        assert node.estimator.n_landmarks == 4
    finally:
        node.destroy_node()

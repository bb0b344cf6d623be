"""
ekf_node and mhe_node over real DDS, beside plant_node, driven by the test's cmd_vel.

One plant runs in its own process with ``config/p3at.yaml``; both estimators listen to it
(the MHE's output remapped to ``mhe/odometry/filtered``).  The test drives the plant with a
scripted command (a ramp to 0.5 m/s on a 0.3 rad/s turn) and, half-way, publishes malformed
PointCloud2 messages stamped like a real sample.  In-process, a node is fed messages by
hand: a robot far from the prior, an absurd range, a drive that does not move.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
from p3at_nmpc.app.launcher import NodeGroup, NodeSpec
from p3at_nmpc.estimation.mhe import ACTUATOR_FAULT
from p3at_nmpc.model import landmark_measurement_np
from p3at_nmpc.ros.conversions import (heading_msg, landmarks_msg, pose_from_odometry,
                                       seconds_to_stamp)
from p3at_nmpc.ros.ekf_node import EkfNode
from p3at_nmpc.ros.estimator_node import RELIABLE
from p3at_nmpc.ros.mhe_node import MheNode
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from support.paths import CONFIG
from support.rosprobe import Probe

pytestmark = pytest.mark.ros

TOPICS = {'ekf_estimator': 'odometry/filtered', 'mhe_estimator': 'mhe/odometry/filtered'}
DRIVE = 6.0  # [s]


#: Points in the oversized cloud: 24 bytes each, past max_message_bytes (64 KiB).
HUGE = 3_000


def _malformed(stamp) -> list[PointCloud2]:
    """
    Return four bad clouds: no 'id' field, a short buffer, id 9, and a huge one.

    The huge one has :data:`HUGE` well-formed points (72 kB): it is refused by its size,
    unread.
    """
    no_id = landmarks_msg(stamp, [0], [5.0], [0.1])
    no_id.fields = [f for f in no_id.fields if f.name != 'id']
    short = landmarks_msg(stamp, [0, 1], [5.0, 6.0], [0.1, 0.2])
    short.data = short.data[:-4]
    unknown = landmarks_msg(stamp, [9], [5.0], [0.1])
    huge = landmarks_msg(stamp, [0] * HUGE, [5.0] * HUGE, [0.1] * HUGE)
    return [no_id, short, unknown, huge]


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
        first_bad = int(0.5 * DRIVE / 0.02)
        bad: list[PointCloud2] = []

        def every() -> None:
            k = next(ticks)
            msg = Twist()
            msg.linear.x, msg.angular.z = min(0.5, 0.01 * k), 0.3
            cmd.publish(msg)
            if k == first_bad:  # stamped like the latest sample
                bad.extend(_malformed(probe.messages['ground_truth/odom'][-1].header.stamp))
            i, odd = divmod(k - first_bad, 2)
            if 0 <= i < len(bad) and not odd:  # one every other tick: a best-effort burst
                clouds.publish(bad[i])      # could be lost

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
    assert int(values['messages_malformed']) == 4  # the four clouds ...
    assert int(values['messages_rejected']) >= 4  # ... and any sample too late or gated
    named = [s for d in probe.messages['/diagnostics'] for s in d.status
             if s.name == node and 'max_message_bytes' in s.message]
    assert named, 'the huge cloud was not named in the diagnostics'
    assert named[0].level == DiagnosticStatus.WARN and 'refused unread' in named[0].message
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


LANDMARKS = np.array([[4.0, 4.0], [-4.0, 4.0], [-4.0, -4.0], [4.0, -4.0]])  # config/p3at.yaml


class _Fed:
    """An estimator node in-process, fed samples of a pose by hand, its odometry recorded."""

    def __init__(self, node_class: type) -> None:
        if not rclpy.ok():
            rclpy.init()
        self.node = node_class()
        self.published: list[Odometry] = []
        self.node.odom_pub.publish = self.published.append
        self.rng = np.random.default_rng(3)

    def sample(self, pose: np.ndarray, ids=(0, 1, 2, 3), heading: bool = True,
               ranges: dict | None = None, command: tuple[float, float] | None = None) -> None:
        """Send (a command and) the sample of ``pose`` stamped now; fuse what waits."""
        if command is not None:
            twist = Twist()
            twist.linear.x, twist.angular.z = command
            self.node._on_cmd_vel(0, twist, None)
        stamp = seconds_to_stamp(self.node.get_clock().now().nanoseconds * 1e-9)
        rb = landmark_measurement_np(pose, LANDMARKS[list(ids)])
        rb += self.rng.standard_normal(rb.shape) * [0.01, 0.001]
        for i, value in (ranges or {}).items():
            rb[list(ids).index(i), 0] = value
        if heading:
            self.node._on_heading(heading_msg(stamp, pose[2] + 1e-3 * self.rng.standard_normal(),
                                              1e-3))
        if len(ids):
            self.node._on_landmarks(landmarks_msg(stamp, list(ids), rb[:, 0], rb[:, 1]))
        time.sleep(0.06)
        self.node._fuse_waiting()  # a lone part is fused after pair_timeout

    def values(self) -> tuple[int, str, dict]:
        level, message, values = self.node.diagnostic_values()
        return level, message, values


@pytest.mark.parametrize('node_class', [EkfNode, MheNode])
def test_a_node_far_from_its_prior_waits_for_a_fix_then_publishes_it(node_class):
    """A heading alone leaves the position at the prior: nothing is published until a fix."""
    fed = _Fed(node_class)
    try:
        robot = np.array([-1.0, 2.5, -2.0])  # 3.5 m and 3.6 rad from the prior
        fed.sample(robot, ids=())
        assert not fed.published
        level, message, _ = fed.values()
        assert level == DiagnosticStatus.WARN and 'waiting for a sample that fixes' in message
        fed.sample(robot)
        assert len(fed.published) == 1
        pose, cov = pose_from_odometry(fed.published[0])
        assert np.hypot(*(pose[:2] - robot[:2])) < 0.01 and np.sqrt(cov[0, 0]) < 0.01
        level, _, values = fed.values()
        assert level == DiagnosticStatus.OK and values['reinitialisations'] == 1
        # an absurd range: refused, counted, and the estimate is still right
        rejected = values['messages_rejected']
        fed.sample(robot, ranges={2: 1e9})
        _, _, values = fed.values()
        assert values['messages_rejected'] == rejected + 1 and values['elements_gated'] == 1
        assert values['reinitialisations'] == 1
        pose, _ = pose_from_odometry(fed.published[-1])
        assert np.hypot(*(pose[:2] - robot[:2])) < 0.01
    finally:
        fed.node.destroy_node()


def test_a_drive_that_does_not_move_is_reported_until_the_diagnostics_have_said_so():
    """Commanded 0.5 m/s, the robot stands: the MHE warns; the WARN outlives the episode."""
    fed = _Fed(MheNode)
    try:
        robot = np.array(fed.node.estimator.shared.initial_estimate)
        for _ in range(12):
            fed.sample(robot, command=(0.5, 0.0))
        level, message, values = fed.values()
        assert level == DiagnosticStatus.WARN and message == ACTUATOR_FAULT, values
        assert float(values['control_scale_v']) > 1.0
        for _ in range(8):  # commanded to stand: the drive agrees again
            fed.sample(robot, command=(0.0, 0.0))
        assert fed.node.estimator.warning == ''
        assert fed.values()[:2] == (DiagnosticStatus.WARN, ACTUATOR_FAULT)  # not yet said
        fed.node.publish_diagnostics()
        assert fed.values()[0] == DiagnosticStatus.OK
        pose, _ = pose_from_odometry(fed.published[-1])
        assert np.hypot(*(pose[:2] - robot[:2])) < 0.01
    finally:
        fed.node.destroy_node()

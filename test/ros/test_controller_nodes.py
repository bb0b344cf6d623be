"""nmpc_node and dfl_node: over real DDS with plant_node, and in-process for the edge cases."""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path as PathMsg
import numpy as np
from p3at_nmpc.app.launcher import NodeGroup, NodeSpec
from p3at_nmpc.app.params_file import load_parameters
from p3at_nmpc.config import from_values, SharedConfig
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.ros.conversions import odometry_msg, pose_from_odometry, stamp_to_seconds
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from support.paths import CONFIG
from support.rosprobe import Probe

pytestmark = pytest.mark.ros

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
KEYS = ('solve_time_ms', 'solve_time_ms_max', 'status', 'iterations', 'max_slack',
        'deadline_misses', 'fallback_steps')


def latest_status(probe: Probe, name: str) -> DiagnosticStatus | None:
    for msg in reversed(probe.messages['/diagnostics']):
        for status in msg.status:
            if status.name == name:
                return status
    return None


def warm_codegen_cache() -> None:
    """Build the NMPC the node will build, so that its C code is compiled and cached."""
    values = load_parameters([CONFIG], 'nmpc_controller')
    NmpcController.from_shared(from_values(NmpcConfig, values),
                               from_values(SharedConfig, values))


def tracking_errors(probe: Probe) -> tuple[np.ndarray, np.ndarray]:
    """Reference/current against the ground truth interpolated at its stamps."""
    truth = probe.messages['ground_truth/odom']
    t_truth = np.array([stamp_to_seconds(m.header.stamp) for m in truth])
    p_truth = np.array([pose_from_odometry(m)[0][:2] for m in truth])
    refs = [r for r in probe.messages['reference/current']
            if t_truth[0] <= stamp_to_seconds(r.header.stamp) <= t_truth[-1]]
    times = np.array([stamp_to_seconds(r.header.stamp) for r in refs])
    p_ref = np.array([pose_from_odometry(r)[0][:2] for r in refs])
    robot = np.column_stack([np.interp(times, t_truth, p_truth[:, 0]),
                             np.interp(times, t_truth, p_truth[:, 1])])
    return times, np.hypot(*(robot - p_ref).T)


@pytest.mark.slow
@pytest.mark.parametrize('executable, node_name, stamped, bound', [
    ('nmpc_node', 'nmpc_controller', False, 0.1), ('dfl_node', 'dfl_controller', True, 0.15)])
def test_robot_follows_the_reference(tmp_path, executable, node_name, stamped, bound):
    # The robot starts 0.3 m / 0.2 rad off the reference; 6 s later the error must be below
    # ``bound`` (the DFL's lightly damped transient, damping ratio 0.29, is still decaying
    # then).  The obstacle is moved out of the way: this test is about tracking over DDS.
    if executable == 'nmpc_node':
        warm_codegen_cache()
    shared = {'cmd_vel_stamped': stamped, 'obstacles.x': [10.0], 'obstacles.y': [10.0],
              'obstacles.radius': [0.3]}
    probe = Probe()
    try:
        for topic, kind in (('ground_truth/odom', Odometry), ('reference/current', Odometry),
                            ('controller/predicted_path', PathMsg),
                            ('/diagnostics', DiagnosticArray)):
            probe.subscribe(topic, kind)
        probe.subscribe('cmd_vel', TwistStamped if stamped else Twist)
        probe.subscribe('reference/path', PathMsg, LATCHED)
        with NodeGroup(tmp_path) as group:
            plant = group.start(NodeSpec('plant_node', [CONFIG], shared))
            controller = group.start(NodeSpec(
                executable, [CONFIG], shared, remaps={'odometry/filtered': 'ground_truth/odom'}))
            started = probe.spin_until(lambda: len(probe.messages['reference/current']) > 0,
                                       40.0)
            assert started, plant.output() + controller.output()
            probe.spin_for(10.0)
            check_tracking(probe, executable, node_name, bound, controller.output())
            assert controller.stop() == 0
            probe.spin_for(0.5)
            last = probe.messages['cmd_vel'][-1]
            twist = last.twist if stamped else last
            assert twist.linear.x == 0.0 and twist.angular.z == 0.0  # zero on shutdown
    finally:
        probe.close()


def check_tracking(probe: Probe, executable: str, node_name: str, bound: float,
                   log: str) -> None:
    """Ten seconds of messages: tracked, published paths, healthy diagnostics."""
    times, errors = tracking_errors(probe)
    assert len(times) > 60, log
    clock_start = stamp_to_seconds(probe.messages['reference/current'][0].header.stamp)
    settled = times > clock_start + 6.0
    assert settled.sum() > 30 and errors[settled].max() < bound, errors
    start = pose_from_odometry(probe.messages['ground_truth/odom'][0])[0]
    end = pose_from_odometry(probe.messages['ground_truth/odom'][-1])[0]
    assert np.hypot(*(end[:2] - start[:2])) > 2.0  # it went round the circle
    assert len(probe.messages['reference/path'][-1].poses) == 400
    predicted = probe.messages['controller/predicted_path']
    assert (len(predicted[-1].poses) == 21) if executable == 'nmpc_node' else not predicted
    status = latest_status(probe, node_name)
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.OK, status.message
    assert set(KEYS) <= set(values) and values['status'] == 'ok'
    assert values['fallback_steps'] == '0'
    assert float(values['solve_time_ms_max']) >= float(values['solve_time_ms']) > 0.0
    assert float(values['solve_time_ms_max']) >= float(values['solve_time_ms_mean']) > 0.0
    if executable == 'nmpc_node':
        assert values['iterations'] == '1'


def test_without_odometry_the_node_commands_zero(tmp_path):
    with NodeGroup(tmp_path) as group:
        controller = group.start(NodeSpec('dfl_node', [CONFIG]))
        probe = Probe()
        probe.subscribe('cmd_vel', Twist)
        probe.subscribe('/diagnostics', DiagnosticArray)
        assert probe.spin_until(lambda: latest_status(probe, 'dfl_controller') is not None and
                                len(probe.messages['cmd_vel']) > 3, 20.0), controller.output()
        assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in probe.messages['cmd_vel'])
        status = latest_status(probe, 'dfl_controller')
        assert status.level == DiagnosticStatus.WARN and 'no odometry' in status.message
        assert 'no odometry yet' in controller.output()
        probe.close()


class InProcess:
    """
    A controller node (the NMPC's by default) and a probe in this process, one executor.

    Its "robot" is a fixed pose, published freshly stamped, whatever the node commands; so
    the node's latency compensation, which would carry that pose along the commands, is off
    unless a test turns it on.
    """

    def __init__(self, node_class: type | None = None, **parameters) -> None:
        if node_class is None:
            from p3at_nmpc.ros.nmpc_node import NmpcNode as node_class
        parameters = {'latency_compensation': False, **parameters}
        self.probe = Probe('test_probe_inprocess')
        self.node = node_class(parameter_overrides=[Parameter(k, value=v)
                                                    for k, v in parameters.items()])
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe.node)
        self.probe.subscribe('cmd_vel', Twist)
        self.probe.subscribe('reference/current', Odometry)
        self.probe.subscribe('/diagnostics', DiagnosticArray)
        self.odom = self.probe.publisher('odometry/filtered', Odometry)
        self.publishing = True
        self.pose = np.array([2.3, 0.0, 1.77])

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        last = 0.0
        while time.monotonic() < deadline:
            if predicate():
                return True
            if self.publishing and time.monotonic() - last > 0.05:
                last = time.monotonic()
                stamp = self.node.get_clock().now().to_msg()
                self.odom.publish(odometry_msg(stamp, self.pose, np.eye(3)))
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.close()


@pytest.fixture
def inprocess():
    if not rclpy.ok():
        rclpy.init()
    harness = InProcess(max_fallback_steps=2)
    yield harness
    harness.close()


def test_an_error_goes_out_at_once_and_the_figures_last_until_the_publication(inprocess):
    # The loop's logic is tested in test_control_loop; here: that the node publishes what it
    # returns.  An obstacle appears on the estimate: ERROR at the next step, published then
    # (not up to a second later), and kept until the periodic publication.
    h = inprocess
    node = h.node
    assert h.spin_until(lambda: node.loop.info is not None and
                        node.loop.info.status == 'ok', 20.0)
    node.timer.cancel()  # from here on the test runs the control steps itself
    h.probe.messages['/diagnostics'].clear()
    x, y = h.pose[:2]
    here = [Parameter('obstacles.x', value=[float(x)]), Parameter('obstacles.y', value=[float(y)]),
            Parameter('obstacles.radius', value=[0.8])]
    assert node.set_parameters_atomically(here).successful
    node._on_timer()
    assert h.spin_until(lambda: (latest_status(h.probe, 'nmpc_controller') or
                                 DiagnosticStatus()).level == DiagnosticStatus.ERROR, 2.0)
    status = latest_status(h.probe, 'nmpc_controller')
    assert 'inside an obstacle' in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert float(values['estimate_clearance_m']) == pytest.approx(-0.8, abs=1e-3)
    assert set(KEYS) <= set(values)


def test_obstacles_and_loop_parameters_change_at_run_time(inprocess):
    node = inprocess.node
    two = [Parameter('obstacles.x', value=[1.0, 3.0]), Parameter('obstacles.y', value=[0.0, 0.0]),
           Parameter('obstacles.radius', value=[0.2, 0.4])]
    assert node.set_parameters_atomically(two).successful
    assert [o.x for o in node.controller.obstacles] == [1.0, 3.0]
    assert [o.x for o in node.loop.safety.obstacles] == [1.0, 3.0]  # the check avoids them
    five = [Parameter('obstacles.x', value=[0.0] * 5), Parameter('obstacles.y', value=[0.0] * 5),
            Parameter('obstacles.radius', value=[0.1] * 5)]
    result = node.set_parameters_atomically(five)
    assert not result.successful and 'max_obstacles' in result.reason
    assert len(node.controller.obstacles) == 2
    assert not node.set_parameters([Parameter('horizon_steps', value=30)])[0].successful
    assert node.set_parameters([Parameter('commit_margin', value=0.1)])[0].successful
    assert node.controller.config.commit_margin == 0.1
    assert node.set_parameters([Parameter('safety.lookahead', value=0.6)])[0].successful
    assert node.loop.safety.lookahead == 0.6


def test_stale_odometry_makes_the_node_publish_zero_and_warn(inprocess):
    h = inprocess
    node = h.node
    assert h.spin_until(lambda: node.loop.info is not None, 20.0)
    h.publishing = False
    assert h.spin_until(lambda: 'old' in node.diagnostic_values()[1], 3.0)
    h.probe.messages['cmd_vel'].clear()
    assert h.spin_until(lambda: len(h.probe.messages['cmd_vel']) >= 2, 3.0)
    assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in h.probe.messages['cmd_vel'])
    assert node.diagnostic_values()[0] == DiagnosticStatus.WARN

"""nmpc_node and dfl_node: over real DDS with plant_node, and in-process for the edge cases."""

from __future__ import annotations

from pathlib import Path
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path as PathMsg
import numpy as np
from p3at_nmpc.app.launcher import NodeGroup, NodeSpec
from p3at_nmpc.app.params_file import load_parameters
from p3at_nmpc.config import ConfigError, from_values, SharedConfig
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.loop.supervision import TrackingMonitor, TrajectoryClock
from p3at_nmpc.ros.conversions import odometry_msg, pose_from_odometry, stamp_to_seconds
import pytest
import rclpy
from rclpy.duration import Duration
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


def test_injected_failure_shows_in_the_diagnostics(inprocess):
    h = inprocess
    node = h.node
    assert h.spin_until(lambda: node._info is not None and node._info.status == 'ok', 20.0)
    assert node.diagnostic_values()[:2] == (DiagnosticStatus.OK, 'tracking')
    node.timer.cancel()  # from here on the test runs the control steps itself
    node.controller.inject_failure(3)
    for k in (1, 2):
        node._on_timer()
        level, message, values = node.diagnostic_values()
        assert level == DiagnosticStatus.WARN and 'shifted previous plan' in message
        assert values['status'] == 'nonfinite' and values['fallback_steps'] == k
    node._on_timer()  # the third failure: beyond max_fallback_steps = 2
    level, message, values = node.diagnostic_values()
    assert level == DiagnosticStatus.ERROR and 'stopped' in message
    commands = h.probe.messages['cmd_vel']
    h.spin_until(lambda: False, 0.5)  # deliver what was published (nothing comes after)
    assert commands[-2].linear.x > 0.0  # the shifted plan ...
    assert commands[-1].linear.x == 0.0 and commands[-1].angular.z == 0.0  # ... then zero
    node.publish_diagnostics()

    def published() -> dict[str, str]:
        status = latest_status(h.probe, 'nmpc_controller')
        return {kv.key: kv.value for kv in status.values} if status else {}

    assert h.spin_until(lambda: published().get('fallback_steps') == '3', 5.0)
    assert published()['status'] == 'nonfinite'
    assert latest_status(h.probe, 'nmpc_controller').level == DiagnosticStatus.ERROR
    node._on_timer()  # it recovers
    assert node.diagnostic_values()[0] == DiagnosticStatus.OK


def test_stale_odometry_stops_the_robot(inprocess):
    h = inprocess
    node = h.node
    assert h.spin_until(lambda: node._info is not None, 20.0)
    h.publishing = False
    h.probe.messages['cmd_vel'].clear()
    assert h.spin_until(lambda: 'old' in node.diagnostic_values()[1], 3.0)
    h.probe.messages['cmd_vel'].clear()
    assert h.spin_until(lambda: len(h.probe.messages['cmd_vel']) >= 2, 3.0)
    assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in h.probe.messages['cmd_vel'])
    assert node.diagnostic_values()[0] == DiagnosticStatus.WARN


def test_obstacles_change_at_run_time(inprocess):
    node = inprocess.node
    two = [Parameter('obstacles.x', value=[1.0, 3.0]), Parameter('obstacles.y', value=[0.0, 0.0]),
           Parameter('obstacles.radius', value=[0.2, 0.4])]
    assert node.set_parameters_atomically(two).successful
    assert [o.x for o in node.controller.obstacles] == [1.0, 3.0]
    five = [Parameter('obstacles.x', value=[0.0] * 5), Parameter('obstacles.y', value=[0.0] * 5),
            Parameter('obstacles.radius', value=[0.1] * 5)]
    result = node.set_parameters_atomically(five)
    assert not result.successful and 'max_obstacles' in result.reason
    assert len(node.controller.obstacles) == 2
    assert not node.set_parameters([Parameter('horizon_steps', value=30)])[0].successful
    assert node.set_parameters([Parameter('commit_margin', value=0.1)])[0].successful
    assert node.controller.config.commit_margin == 0.1


def test_the_trajectory_clock_stands_still_while_held():
    clock = TrajectoryClock()
    assert not clock.started and clock.time(5.0) == 0.0
    clock.hold(1.0)  # nothing to hold before the start
    clock.start(2.0)
    assert clock.run(2.5) == pytest.approx(0.5)
    clock.hold(3.0)
    clock.hold(3.5)  # held already: from 3.0
    assert clock.holding and clock.time(10.0) == pytest.approx(1.0)
    assert clock.run(10.0) == pytest.approx(1.0)  # resumes where it stopped
    assert not clock.holding and clock.time(10.5) == pytest.approx(1.5)
    assert clock.held == pytest.approx(7.0)


def test_the_tracking_monitor_warns_then_stops_then_lets_go():
    monitor = TrackingMonitor(NmpcConfig(tracking_error_warn=0.5, tracking_error_stop=1.0,
                                         tracking_error_time=3.0))
    for k in range(31):  # 0.8 m for 3 s: a warning, no stop
        monitor.update(0.8, 0.1 * k)
        assert monitor.warning == (k >= 30) and not monitor.stopped
    monitor.update(0.4, 3.2)  # below: the timer starts again
    assert not monitor.warning
    for k in range(31):
        monitor.update(1.2, 4.0 + 0.1 * k)
    assert monitor.stopped and monitor.warning and 'stopped' in monitor.describe()
    monitor.update(0.7, 8.0)  # below the stop bound, above the warning bound: still stopped
    assert monitor.stopped
    monitor.update(0.45, 8.1)  # below the warning bound: it lets go
    assert not monitor.stopped and monitor.describe() == ''
    monitor.config = NmpcConfig(tracking_error_stop=0.0)  # off
    for k in range(40):
        monitor.update(5.0, 9.0 + 0.1 * k)
    assert not monitor.stopped and monitor.warning


def test_the_stop_bound_below_the_warning_bound_is_refused():
    with pytest.raises(ConfigError, match='tracking_error_stop'):
        NmpcConfig(tracking_error_warn=1.0, tracking_error_stop=0.5)
    NmpcConfig(tracking_error_warn=1.0, tracking_error_stop=0.0)  # off: fine


@pytest.fixture(params=['nmpc', 'dfl'])
def either_node(request):
    if not rclpy.ok():
        rclpy.init()
    from p3at_nmpc.ros.dfl_node import DflNode
    from p3at_nmpc.ros.nmpc_node import NmpcNode
    harness = InProcess(NmpcNode if request.param == 'nmpc' else DflNode)
    yield harness
    harness.close()


def test_the_trajectory_clock_stands_still_while_odometry_is_stale(either_node):
    # No odometry for 1.5 s: the robot is stopped, and the reference must wait for it, not
    # run 0.75 m on (it would then sprint to catch up).
    h = either_node
    node = h.node
    assert h.spin_until(lambda: node._info is not None and node.loop.clock.time(
        node._elapsed(node.get_clock().now())) > 1.0, 20.0)
    h.publishing = False
    stale = time.monotonic()
    assert h.spin_until(lambda: 'old' in node.diagnostic_values()[1], 3.0)
    frozen = node.loop.clock.time(node._elapsed(node.get_clock().now()))
    before = len(h.probe.messages['reference/current'])
    h.spin_until(lambda: time.monotonic() > stale + 1.5, 3.0)
    assert node.loop.clock.holding
    assert node.loop.clock.time(node._elapsed(node.get_clock().now())) == frozen
    last = pose_from_odometry(h.probe.messages['reference/current'][-1])[0]
    assert len(h.probe.messages['reference/current']) == before  # nothing while stopped
    h.publishing = True
    assert h.spin_until(lambda: len(h.probe.messages['reference/current']) > before, 3.0)
    resumed = pose_from_odometry(h.probe.messages['reference/current'][before])[0]
    # It resumes where it stopped: the reference moved at most one control period further.
    assert np.hypot(*(resumed[:2] - last[:2])) < 0.5 * 0.15
    assert node.loop.clock.held > 1.0
    assert node.diagnostic_values()[0] == DiagnosticStatus.OK


def test_an_obstacle_on_the_estimate_is_an_error_until_the_next_publication(inprocess):
    h = inprocess
    node = h.node
    assert h.spin_until(lambda: node._info is not None and node._info.status == 'ok', 20.0)
    node.timer.cancel()  # from here on the test runs the control steps itself
    x, y = h.pose[:2]
    here = [Parameter('obstacles.x', value=[float(x)]), Parameter('obstacles.y', value=[float(y)]),
            Parameter('obstacles.radius', value=[0.8])]
    assert node.set_parameters_atomically(here).successful
    node._on_timer()
    level, message, values = node.diagnostic_values()
    assert level == DiagnosticStatus.ERROR and 'inside an obstacle' in message, message
    assert values['estimate_clearance_m'] == pytest.approx(-0.8, abs=1e-3)
    assert values['max_slack'] > 0.5 and values['status'] == 'ok'
    away = [Parameter('obstacles.x', value=[10.0]), Parameter('obstacles.y', value=[10.0]),
            Parameter('obstacles.radius', value=[0.3])]
    assert node.set_parameters_atomically(away).successful
    node._on_timer()  # one good step does not hide the bad one before the publication ...
    level, message, values = node.diagnostic_values()
    assert level == DiagnosticStatus.ERROR and values['estimate_clearance_m'] < 0.0
    assert values['max_slack'] > 0.5
    node.publish_diagnostics()  # ... which starts the figures afresh
    assert h.spin_until(lambda: (latest_status(h.probe, 'nmpc_controller') or
                                 DiagnosticStatus()).level == DiagnosticStatus.ERROR, 5.0)
    node._on_timer()
    level, message, values = node.diagnostic_values()
    assert level == DiagnosticStatus.OK and values['max_slack'] == 0.0
    assert values['estimate_clearance_m'] > 10.0


def test_boxed_in_the_node_stops_and_reports_an_error(inprocess):
    h = inprocess
    node = h.node
    assert h.spin_until(lambda: node._info is not None and node._info.status == 'ok', 20.0)
    node.timer.cancel()
    x, y, theta = h.pose
    angles = theta + np.arange(4) * np.pi / 2
    ring = [Parameter('obstacles.x', value=(x + np.cos(angles)).tolist()),
            Parameter('obstacles.y', value=(y + np.sin(angles)).tolist()),
            Parameter('obstacles.radius', value=[0.8] * 4)]
    assert node.set_parameters_atomically(ring).successful
    h.spin_until(lambda: False, 0.3)  # deliver the commands published before
    h.probe.messages['cmd_vel'].clear()
    for _ in range(3):
        node._on_timer()
    level, message, values = node.diagnostic_values()
    assert level == DiagnosticStatus.ERROR and 'avoidance infeasible: stopped' in message
    assert values['status'] == 'infeasible' and values['infeasible_steps'] == 3
    assert values['estimate_clearance_m'] == pytest.approx(0.2, abs=1e-6)
    assert node.loop.clock.holding
    assert h.spin_until(lambda: len(h.probe.messages['cmd_vel']) >= 3, 3.0)
    assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in h.probe.messages['cmd_vel'])


def test_a_lasting_tracking_error_warns_then_stops(tmp_path):
    # The harness holds the pose still while the reference runs away from it: the error
    # grows at about 0.5 m/s from 0.3 m (bounds and time made small to keep the test short).
    if not rclpy.ok():
        rclpy.init()
    h = InProcess(tracking_error_warn=0.4, tracking_error_stop=0.8, tracking_error_time=0.5)
    try:
        node = h.node

        def level() -> tuple[int, str]:
            return node.diagnostic_values()[:2]

        assert h.spin_until(lambda: 'above tracking_error_warn' in level()[1], 20.0)
        assert level()[0] == DiagnosticStatus.WARN
        assert h.spin_until(lambda: level()[0] == DiagnosticStatus.ERROR, 5.0)
        assert 'stopped' in level()[1]
        error = node.diagnostic_values()[2]['tracking_error_m']
        assert 0.8 < error < 1.2
        h.probe.messages['cmd_vel'].clear()
        h.spin_until(lambda: len(h.probe.messages['cmd_vel']) >= 5, 3.0)
        assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in h.probe.messages['cmd_vel'])
        assert node.diagnostic_values()[2]['tracking_error_m'] == pytest.approx(error, abs=1e-3)
        # The operator lets it drive on.
        assert node.set_parameters([Parameter('tracking_error_stop', value=0.0)])[0].successful
        h.probe.messages['cmd_vel'].clear()
        assert h.spin_until(lambda: any(m.linear.x > 0.0 for m in h.probe.messages['cmd_vel']),
                            3.0)
        assert level()[0] == DiagnosticStatus.WARN
    finally:
        h.close()


def test_the_estimate_is_predicted_to_the_control_tick(inprocess):
    # An estimate stamped 80 ms before the tick is carried along its heading by what the
    # node commanded since (about v * 0.08 s); with the compensation off it is used as is.
    h = inprocess
    node = h.node
    assert node.set_parameters([Parameter('latency_compensation', value=True)])[0].successful
    assert h.spin_until(lambda: node._info is not None and node._info.status == 'ok', 20.0)
    h.publishing = False
    node.timer.cancel()
    for _ in range(6):  # commands over the last 0.12 s
        node._on_timer()
        time.sleep(0.02)
    v = float(node._history._commands[-1][0])
    assert v > 0.2  # the robot is meant to move: the test exercises the prediction
    stamp = node.get_clock().now() - Duration(seconds=0.08)
    h.odom.publish(odometry_msg(stamp.to_msg(), h.pose, np.eye(3)))
    assert h.spin_until(lambda: abs(node._pose_stamp - stamp.nanoseconds * 1e-9) < 1e-6, 2.0)
    node._on_timer()
    ahead = (node._at_tick - h.pose)[:2] @ [np.cos(h.pose[2]), np.sin(h.pose[2])]
    assert 0.6 * v * 0.08 < ahead < 1.6 * v * 0.08 + 0.005, (ahead, v)
    assert node.set_parameters([Parameter('latency_compensation', value=False)])[0].successful
    node._on_timer()
    np.testing.assert_array_equal(node._at_tick, h.pose)

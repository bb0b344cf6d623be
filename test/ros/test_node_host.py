"""
``python -m p3at_nmpc.ros.node_host``: a robot's nodes in one process behave as alone.

Its command line; one robot (plant, EKF, DFL) in one process over DDS: every node reports
under its own name with its own parameters, SIGINT stops the process cleanly and the
controller's zero command is the last one heard; and a node that dies (a callback raises)
dies alone, the node beside it on the same executor running on.
"""

from __future__ import annotations

import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from p3at_nmpc.app.launcher import HostSpec, NodeGroup, NodeSpec, share_processes
from p3at_nmpc.ros.node_host import parse
import pytest
from support.paths import CONFIG
from support.processes import module_env
from support.rosprobe import Probe

NS = '/robot1/'


def test_the_command_line_is_each_node_s_executable_then_its_own_ros_args():
    nodes = parse(['plant_node', '--ros-args', '-r', '__ns:=/robot1', '-p', 'seed:=2', '--',
                   'ekf_node', 'dfl_node', '--ros-args', '--remap', '__ns:=/robot2/'])
    assert [(n.entry.node, n.namespace) for n in nodes] == [
        ('p3at_plant', 'robot1'), ('ekf_estimator', ''), ('dfl_controller', 'robot2')]
    assert nodes[0].ros_args == ['--ros-args', '-r', '__ns:=/robot1', '-p', 'seed:=2']
    assert nodes[1].ros_args == []
    for bad, says in (([], 'no node to run'), (['pid_node'], "unknown executable 'pid_node'"),
                      (['--ros-args', '-p', 'x:=1'], "unknown executable '--ros-args'")):
        with pytest.raises(ValueError, match=says):
            parse(bad)


def _statuses(probe: Probe) -> dict[str, str]:
    """Return hardware_id -> name of every status heard."""
    return {s.hardware_id: s.name for m in probe.messages['/diagnostics'] for s in m.status}


@pytest.mark.slow
@pytest.mark.ros
def test_one_robot_in_one_process_reports_as_three_nodes_and_stops_with_a_zero(tmp_path):
    specs = [NodeSpec('plant_node', [CONFIG], {'rate': 50.0}, namespace='robot1'),
             NodeSpec('ekf_node', [CONFIG], namespace='robot1'),
             NodeSpec('dfl_node', [CONFIG], {'detour_d1': 0.3}, namespace='robot1')]
    (host,) = share_processes(specs, 'robot')
    assert isinstance(host, HostSpec)
    probe = Probe()
    try:
        probe.subscribe('/diagnostics', DiagnosticArray)
        probe.subscribe(NS + 'cmd_vel', Twist)
        with NodeGroup(tmp_path) as group:
            process = group.start(host)
            names = {NS + 'p3at_plant': 'p3at_plant', NS + 'ekf_estimator': 'ekf_estimator',
                     NS + 'dfl_controller': 'dfl_controller'}
            assert probe.spin_until(lambda: names.items() <= _statuses(probe).items(), 60.0), (
                _statuses(probe), process.output()[-3000:])
            assert probe.spin_until(lambda: any(abs(m.linear.x) > 0.1 for m in
                                                probe.messages[NS + 'cmd_vel']), 20.0)
            process.signal(signal.SIGINT)
            assert process.process.wait(15.0) == 0, process.output()[-3000:]
        probe.spin_for(1.0)
        last = probe.messages[NS + 'cmd_vel'][-1]
        assert (last.linear.x, last.angular.z) == (0.0, 0.0)
        log = process.log_path.read_text()
        assert 'Traceback' not in log
        # each node has its own overrides, as alone: the plant's rate, the DFL's detour
        assert 'robot1.p3at_plant]: P3-AT at' in log and ', 50 Hz, ' in log
        assert 'detour d1 = 0.3 m' in log
        assert sorted(p.name for p in tmp_path.glob('*.params.yaml')) == [
            '00_node_host.dfl_controller.params.yaml', '00_node_host.p3at_plant.params.yaml']
    finally:
        probe.close()


DYING = f"""
from functools import partial
from rclpy.node import Node
from p3at_nmpc.ros.node_base import run_nodes
from p3at_nmpc.ros.plant_node import PlantNode


class Dying(Node):
    def __init__(self, **kwargs):
        super().__init__('dying', **kwargs)
        self.create_timer(1.0, self.die)

    def die(self):
        raise RuntimeError('this node dies here')


args = ['--ros-args', '--params-file', {str(CONFIG)!r}, '-r', '__ns:=/robot1']
run_nodes([[partial(Dying, cli_args=args), partial(PlantNode, cli_args=args)]], ['host'],
          [args])
"""


@pytest.mark.slow
@pytest.mark.ros
def test_a_node_that_dies_dies_alone_and_the_one_beside_it_runs_on():
    probe = Probe()
    host = subprocess.Popen([sys.executable, '-c', DYING], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=module_env())
    try:
        probe.subscribe('/diagnostics', DiagnosticArray)
        probe.subscribe(NS + 'ground_truth/odom', Odometry)
        assert probe.spin_until(lambda: NS + 'p3at_plant' in _statuses(probe), 60.0)
        probe.spin_for(4.0)  # the other node died after 1 s
        before = len(probe.messages[NS + 'ground_truth/odom'])
        probe.spin_for(2.0)
        assert len(probe.messages[NS + 'ground_truth/odom']) >= before + 15  # 10 Hz on
        assert '/robot1/dying' not in {
            (ns.rstrip('/') + '/' + name) for name, ns in
            probe.node.get_node_names_and_namespaces()}
        host.send_signal(signal.SIGINT)
        output, _ = host.communicate(timeout=15)
    finally:
        if host.poll() is None:
            host.kill()
        probe.close()
    assert host.returncode == 1, output  # a node died during the run
    assert '/robot1/dying died:' in output and 'RuntimeError: this node dies here' in output
    assert output.count('Traceback') == 1, output

"""
Nodes whose executor never wakes must still obey SIGINT and SIGTERM (issue 16, finding 2).

With ``use_sim_time: true`` and no ``/clock``, a node's timers never fire and nothing wakes
its wait set; ``rclpy.spin`` waited forever, so a signal handler never ran: Ctrl-C at 60 s
took 13 s per node and SIGKILL, and the recorder left a 38-byte bag.  Here a recorder and a
controller run that way as real processes over real DDS and are signalled; each must exit 0
promptly after its ``on_shutdown``: the recorder's bag is complete, and the controller's last
zero command reaches a subscriber in the test process.
"""

from __future__ import annotations

import os
import signal
import time

from geometry_msgs.msg import Twist
from p3at_nmpc.app.launcher import NodeProcess, NodeSpec
from p3at_nmpc.bag.reader import read_bag
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from support.paths import CONFIG
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: A bound that tells "promptly" from "never" on a loaded machine (measured: 0.1-0.3 s).
STOP_BOUND = 5.0


def _wait_for(predicate, timeout: float, spin=None) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        if spin is not None:
            spin()
        else:
            time.sleep(0.05)
    return True


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_nodes_on_a_clock_that_never_ticks_obey_a_signal(tmp_path, signum):
    sim_time = tmp_path / 'sim_time.yaml'
    sim_time.write_text('/**:\n  ros__parameters:\n    use_sim_time: true\n')
    bag = tmp_path / 'bag'
    nodes = {
        'recorder': NodeProcess(NodeSpec('recorder_node', [CONFIG, sim_time], {
            'output': str(bag)}), tmp_path / 'recorder.log'),
        'controller': NodeProcess(NodeSpec('dfl_node', [CONFIG, sim_time]),
                                  tmp_path / 'controller.log'),
    }
    context = Context()
    rclpy.init(context=context)
    probe = rclpy.create_node('sim_time_probe', context=context)
    commands = []
    probe.create_subscription(Twist, 'cmd_vel', commands.append, QoSProfile(depth=10))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    try:
        up = _wait_for(lambda: 'waiting for odometry' in nodes['controller'].output()
                       and 'recording into' in nodes['recorder'].output()
                       and probe.count_publishers('cmd_vel') == 1, 120.0,
                       lambda: executor.spin_once(timeout_sec=0.05))
        assert up, {name: node.output()[-2000:] for name, node in nodes.items()}
        time.sleep(2.0)  # spinning, and no timer ever fires: nothing wakes the wait set
        assert commands == []
        signalled = time.monotonic()
        for node in nodes.values():
            os.kill(node.process.pid, signum)
        exits = {}
        for name, node in nodes.items():
            _wait_for(lambda: not node.alive(), STOP_BOUND + 5.0,
                      lambda: executor.spin_once(timeout_sec=0.02))
            exits[name] = time.monotonic() - signalled
        _wait_for(lambda: commands, 2.0, lambda: executor.spin_once(timeout_sec=0.05))
    finally:
        statuses = {name: node.stop(timeout=1.0) for name, node in nodes.items()}
        executor.shutdown()
        probe.destroy_node()
        rclpy.shutdown(context=context)
    print(f'\n{signal.Signals(signum).name}: exited after '
          + ', '.join(f'{name} {t:.2f} s' for name, t in exits.items()))
    logs = {name: node.output() for name, node in nodes.items()}
    assert statuses == {'recorder': 0, 'controller': 0}, logs
    assert all(t < STOP_BOUND for t in exits.values()), (exits, logs)
    assert not any('Traceback' in log for log in logs.values()), logs
    assert [(c.linear.x, c.angular.z) for c in commands] == [(0.0, 0.0)], commands
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert info['version'] == 9
    assert {topic: len(messages) for topic, messages in read_bag(bag).items()} == counts

"""
Which QoS event handlers the nodes carry: the executor walks each one at every wake-up.

Publishers carry none (a QoS mismatch is reported by the subscription's side); the nodes'
own subscriptions keep rclpy's defaults, so that a user's mismatched publisher is still
named in the log; the recorder's subscriptions carry none (their QoS is matched to the
publishers' by construction).
"""

from __future__ import annotations

from nav_msgs.msg import Odometry
from p3at_nmpc.ros.plant_node import PlantNode
from p3at_nmpc.ros.recorder_node import RecorderNode
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from support.fuzz_strategies import ros_session

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module', autouse=True)
def ros():
    """Run this module's nodes on the shipped parameters."""
    with ros_session('-r', '__ns:=/event_handlers'):
        yield


def test_publishers_carry_no_event_handler_and_subscriptions_keep_theirs():
    node = PlantNode()
    try:
        publishers = list(node.publishers)
        assert len(publishers) >= 5
        assert all(not p.event_handlers for p in publishers), [p.topic for p in publishers]
        subscriptions = list(node.subscriptions)
        assert subscriptions and all(s.event_handlers for s in subscriptions)
        # What is left for the executor to walk: the subscriptions' handlers, no more.
        assert len(list(node.waitables)) <= 2 * len(subscriptions) + 1
    finally:
        node.destroy_node()


def test_the_recorders_subscriptions_carry_no_event_handler(tmp_path):
    recorder = RecorderNode(parameter_overrides=[
        rclpy.parameter.Parameter('output', value=str(tmp_path / 'bag'))])
    source = rclpy.create_node('source', namespace='/event_handlers')
    publisher = source.create_publisher(Odometry, 'odom', 10)
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    try:
        for _ in range(50):
            executor.spin_once(timeout_sec=0.1)
            if publisher.topic_name in recorder._recorded:
                break
        recorded = recorder._recorded
        assert publisher.topic_name in recorded, sorted(recorded)
        assert all(not r.subscription.event_handlers for r in recorded.values())
    finally:
        executor.remove_node(recorder)
        recorder.on_shutdown()
        recorder.destroy_node()
        source.destroy_node()

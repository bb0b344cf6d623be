"""
The QoS profiles of the package's topics, and a subscription every durability reaches.

Streams (commands, odometry, sensors) are reliable, volatile, depth 10; what is published once
and must reach late joiners (``reference/path``, ``world/markers``) is reliable and transient
local, depth 1 ("latched").  A reader that must hear both kinds of writer (an ``e_stop`` from a
latched panel or from a one-shot ``ros2 topic pub``) needs two DDS readers: a transient-local
one (the only kind a latched writer hands its last message to) and a volatile one (the only
kind a volatile writer matches).
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

__all__ = ['RELIABLE', 'LATCHED', 'LATEST', 'subscribe_any_durability']

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: A reader that only wants the newest message (a command): a burst replaces, never queues.
LATEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)


def subscribe_any_durability(node: Node, msg_type: Any, topic: str,
                             callback: Callable[[Any], None]) -> list[Subscription]:
    """
    Subscribe ``topic`` so that volatile and transient-local writers alike reach ``callback``.

    A latched writer's messages may arrive twice (once per reader): ``callback`` must be
    idempotent for a repeated message.
    """
    return [node.create_subscription(msg_type, topic, callback, LATCHED),
            node.create_subscription(msg_type, topic, callback, LATEST)]

"""
The QoS profiles of the package's topics, and a subscription every durability reaches.

Streams (odometry, sensors) are reliable, volatile, depth 10; what is published once and must
reach late joiners (``reference/path``, ``world/markers``) is reliable and transient local,
depth 1 ("latched").

Commands (``cmd_vel``) are never to be obeyed late, also across a lossy wireless link
(docs/design.md, "Across hosts and a wireless link").  The controller's writer is reliable
(a recorder or a tool that asks for every command gets it) with a lifespan of
:data:`COMMAND_LIFESPAN`: Fast DDS removes a sample that old from the writer's history (never
retransmitted) and a reader with the same lifespan drops one that arrives older, both by the
sample's source timestamp -- so the hosts' clocks must agree to well within it.  The robot's
reader (plant, estimators) is best effort, depth 1: a reliable reader delivers in order, so
one lost sample held every later command back until its retransmission (up to 0.9 s at 20 %
loss: the plant's watchdog stopped the robot 11 times in 25 s), while the next command, 0.1 s
on, supersedes a lost one anyway.  No deadline: a requested deadline would refuse every
writer that offers none (``ros2 topic pub``); the plant's ``cmd_vel_timeout`` is the
deadline, for any writer.  A reader that must hear both kinds of writer (an ``e_stop`` from a
latched panel or from a one-shot ``ros2 topic pub``) needs two DDS readers: a transient-local
one (the only kind a latched writer hands its last message to) and a volatile one (the only
kind a volatile writer matches).
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

__all__ = ['RELIABLE', 'LATCHED', 'LATEST', 'COMMAND', 'COMMAND_LIFESPAN', 'COMMAND_READER',
           'subscribe_any_durability']

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: A reader that only wants the newest message (a command): a burst replaces, never queues.
LATEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
#: How long a command is worth delivering [s]: the plant's default cmd_vel_timeout (0.3 s, three
#: control periods, dropped so many late commands on a loaded 2-core host that five robots over
#: DDS stopped and collided; a command within the watchdog's time is still worth applying).
COMMAND_LIFESPAN = 0.5
#: The controller's ``cmd_vel`` writer (module text).
COMMAND = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     lifespan=Duration(seconds=COMMAND_LIFESPAN))
#: The robot's command reader: the newest command, never one held back or expired.
COMMAND_READER = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                            lifespan=Duration(seconds=COMMAND_LIFESPAN))


def subscribe_any_durability(node: Node, msg_type: Any, topic: str,
                             callback: Callable[[Any], None]) -> list[Subscription]:
    """
    Subscribe ``topic`` so that volatile and transient-local writers alike reach ``callback``.

    A latched writer's messages may arrive twice (once per reader): ``callback`` must be
    idempotent for a repeated message.
    """
    return [node.create_subscription(msg_type, topic, callback, LATCHED),
            node.create_subscription(msg_type, topic, callback, LATEST)]

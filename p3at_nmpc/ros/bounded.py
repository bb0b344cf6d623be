"""
Subscriptions that refuse a message by its size before it is read.

A point cloud of a million points (24 MB) costs a node a deserialisation into Python objects
and a parse before any check on its content could refuse it; the serialised bytes' length
costs nothing.  :func:`subscribe_bounded` takes the message serialised, refuses one longer than
``max_bytes`` (with its size, through ``refuse``), and deserialises the others for
``callback``.
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

__all__ = ['subscribe_bounded']


def subscribe_bounded(node: Node, msg_type: Any, topic: str, callback: Callable[[Any], None],
                      qos: QoSProfile, max_bytes: Callable[[], int],
                      refuse: Callable[[str], None]) -> Subscription:
    """
    Subscribe ``topic``; a message longer than ``max_bytes()`` goes to ``refuse(reason)`` unread.

    ``max_bytes`` is called per message, so that a runtime change of the limit applies at once.
    """
    def on_bytes(data: bytes) -> None:
        limit = max_bytes()
        if len(data) > limit:
            refuse(f'{len(data):,} bytes, more than max_message_bytes {limit:,}: refused unread')
            return
        callback(deserialize_message(data, msg_type))

    return node.create_subscription(msg_type, topic, on_bytes, qos, raw=True)

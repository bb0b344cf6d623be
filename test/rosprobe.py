"""A test-side rclpy node that records topics, publishes commands and waits while spinning."""

from __future__ import annotations

from collections import defaultdict
import time
from typing import Any, Callable

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile


class Probe:
    """Record messages of any topic and publish on any topic, in the test process."""

    def __init__(self, name: str = 'test_probe', namespace: str = '') -> None:
        """Create the probe node (rclpy is initialised here if it is not yet)."""
        if not rclpy.ok():
            rclpy.init()
        self.node = Node(name, namespace=namespace)
        self.messages: dict[str, list[Any]] = defaultdict(list)
        self.times: dict[str, list[float]] = defaultdict(list)
        self._publishers: dict[str, Any] = {}

    def subscribe(self, topic: str, msg_type: type, qos: QoSProfile | int = 10) -> None:
        """Record every message on ``topic`` with its arrival time (monotonic seconds)."""
        def record(msg: Any) -> None:
            self.messages[topic].append(msg)
            self.times[topic].append(time.monotonic())
        self.node.create_subscription(msg_type, topic, record, qos)

    def publisher(self, topic: str, msg_type: type, qos: QoSProfile | int = 10):
        """Return a publisher on ``topic`` (created once)."""
        if topic not in self._publishers:
            self._publishers[topic] = self.node.create_publisher(msg_type, topic, qos)
        return self._publishers[topic]

    def spin_for(self, seconds: float, every: Callable[[], None] | None = None,
                 period: float = 0.02) -> None:
        """Spin for ``seconds``, calling ``every()`` each ``period`` (e.g. to publish)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if every is not None:
                every()
            rclpy.spin_once(self.node, timeout_sec=period)

    def spin_until(self, predicate: Callable[[], bool], timeout: float,
                   every: Callable[[], None] | None = None, period: float = 0.02) -> bool:
        """Spin until ``predicate()`` holds or ``timeout`` seconds pass; return whether it held."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            if every is not None:
                every()
            rclpy.spin_once(self.node, timeout_sec=period)
        return predicate()

    def close(self) -> None:
        """Destroy the node."""
        self.node.destroy_node()

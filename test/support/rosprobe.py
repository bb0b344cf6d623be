"""A test-side rclpy node that records topics, publishes commands and waits while spinning."""

from __future__ import annotations

from collections import defaultdict
import math
import time
from typing import Any, Callable, Mapping

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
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

    def subscribe(self, topic: str, msg_type: type, qos: QoSProfile | int = 100) -> None:
        """
        Record every message on ``topic`` with its arrival time (wall-clock seconds).

        The arrival time is the middleware's reception stamp, not the time this process got
        round to the callback, so that a probe lagging behind on a loaded machine still dates
        each message right; the queue is deep for the same reason.
        """
        def record(msg: Any, info: Mapping[str, int]) -> None:
            self.messages[topic].append(msg)
            received = info.get('received_timestamp') or 0
            self.times[topic].append(received * 1e-9 if received > 0 else time.time())
        self.node.create_subscription(msg_type, topic, record, qos)

    def unsubscribe(self, topic: str) -> None:
        """Stop recording ``topic`` (what was recorded stays)."""
        for subscription in list(self.node.subscriptions):
            if subscription.topic_name == self.node.resolve_topic_name(topic):
                self.node.destroy_subscription(subscription)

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
        self.drain()

    def drain(self, limit: int = 10_000) -> None:
        """Take what has already arrived (a probe behind a busy machine catches up here)."""
        for _ in range(limit):
            before = sum(map(len, self.messages.values()))
            rclpy.spin_once(self.node, timeout_sec=0.0)
            if sum(map(len, self.messages.values())) == before:
                return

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

    def set_parameters(self, node: str, values: Mapping[str, Any],
                       timeout: float = 10.0) -> list[SetParametersResult]:
        """
        Set parameters of the node ``node`` (its fully qualified name) over its service.

        ``rcl_interfaces/srv/SetParameters`` sets them one at a time, in order: the node
        checks each alone (use :meth:`set_parameters_atomically` for values that are checked
        together, such as lists that must keep one length).  Return one result per value;
        TimeoutError if the service does not answer within ``timeout`` seconds.
        """
        request = SetParameters.Request(parameters=parameter_msgs(values))
        return self._call(SetParameters, f'{node}/set_parameters', request, timeout).results

    def set_parameters_atomically(self, node: str, values: Mapping[str, Any],
                                  timeout: float = 10.0) -> SetParametersResult:
        """Set parameters of ``node`` all at once, or none (``SetParametersAtomically``)."""
        request = SetParametersAtomically.Request(parameters=parameter_msgs(values))
        return self._call(SetParametersAtomically, f'{node}/set_parameters_atomically',
                          request, timeout).result

    def _call(self, srv_type: type, name: str, request: Any, timeout: float) -> Any:
        """Call a service while spinning this node; TimeoutError if it does not answer."""
        client = self.node.create_client(srv_type, name)
        try:
            deadline = time.monotonic() + timeout
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise TimeoutError(f'service {name} is not available')
                rclpy.spin_once(self.node, timeout_sec=0.05)
            future = client.call_async(request)
            if not self.spin_until(future.done, deadline - time.monotonic()):
                raise TimeoutError(f'service {name} did not answer within {timeout:g} s')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def latest_status(self, name: str, topic: str = '/diagnostics') -> DiagnosticStatus | None:
        """Return the newest recorded ``DiagnosticStatus`` called ``name`` (None: none yet)."""
        for msg in reversed(self.messages[topic]):
            for status in msg.status:
                if status.name == name:
                    return status
        return None

    def diagnostic_values(self, name: str, topic: str = '/diagnostics') -> dict[str, str]:
        """Return the key-values of the newest status called ``name`` ({} if none yet)."""
        status = self.latest_status(name, topic)
        return {kv.key: kv.value for kv in status.values} if status is not None else {}

    def close(self) -> None:
        """Destroy the node."""
        self.node.destroy_node()


def parameter_msgs(values: Mapping[str, Any]) -> list[Any]:
    """Return ``rcl_interfaces/Parameter`` messages; list values keep their element type."""
    return [Parameter(name, value=list(v) if isinstance(v, tuple) else v).to_parameter_msg()
            for name, v in values.items()]


def nonfinite(msg: Any, path: str = '') -> list[str]:
    """
    Return the fields of a message that hold a NaN or an infinity, by their paths.

    Every float field, array element and nested message is checked, and every string that
    reads as a number (diagnostic values) too: ``[]`` means the message is entirely finite.
    """
    found = []
    if isinstance(msg, float):
        return [] if math.isfinite(msg) else [path]
    if isinstance(msg, str):
        try:
            return [] if math.isfinite(float(msg)) else [path]
        except ValueError:
            return []
    if isinstance(msg, (bool, int, bytes)) or msg is None:
        return []
    if hasattr(msg, 'get_fields_and_field_types'):
        for name in msg.get_fields_and_field_types():
            found += nonfinite(getattr(msg, name), f'{path}.{name}' if path else name)
        return found
    try:
        items = list(msg)
    except TypeError:
        return []
    if items and isinstance(items[0], int) and not isinstance(items[0], bool):
        return []  # uint8 data of a PointCloud2 and the like
    for i, item in enumerate(items):
        found += nonfinite(item, f'{path}[{i}]')
    return found

"""
What the ROS graph tells a node about the others: who publishes a topic, who shares its name.

DDS does not tell a subscriber which publisher sent a message; the graph tells who *could*
have: the nodes with a publisher on the topic.  Only a publisher whose type and QoS match the
subscriber's can reach it; the others are listed apart, with the reason (a ``TwistStamped``
publisher on a ``Twist`` topic, a best-effort one for a reliable reader), because their
messages are silently lost.

:class:`RateLimitedGroup` keeps a subscription out of the executor's wait set for
``period`` seconds after each of its callbacks: however fast messages arrive, the node takes
at most one per period (with a reader of depth 1, the newest), so that a flood cannot starve
the node's timers.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

__all__ = ['GRAPH_PERIOD', 'Publishers', 'publishers', 'namesakes', 'RateLimitedGroup']

#: How often a node reads the publishers of the topics it guards from the graph [s].
GRAPH_PERIOD = 0.2


@dataclass(frozen=True)
class Publishers:
    """The publishers of one topic: those that reach a reader, and those that cannot."""

    reaching: tuple[str, ...]  # fully qualified node names (one per publisher named yet)
    unmatched: tuple[str, ...]  # 'NODE publishes TYPE' / 'NODE offers best effort'


#: What rmw calls a publisher whose node it does not know yet.
_UNKNOWN = '_NODE_NAME_UNKNOWN_'


def _qualified(namespace: str, name: str) -> str:
    return f'{namespace.rstrip("/")}/{name}'


def publishers(node: Node, topic: str, msg_type: Any, qos: QoSProfile) -> Publishers:
    """Return the publishers of the resolved ``topic``: those a ``msg_type`` reader matches."""
    type_name = _type_name(msg_type)
    reaching, unmatched = [], []
    for info in node.get_publishers_info_by_topic(topic):
        who = _qualified(info.node_namespace, info.node_name)
        if _UNKNOWN in who:  # discovered, but its node's name has not arrived yet
            continue
        if info.topic_type != type_name:
            unmatched.append(f'{who} publishes {info.topic_type}')
        elif (qos.reliability == ReliabilityPolicy.RELIABLE
              and info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT):
            unmatched.append(f'{who} offers best effort, the reader wants reliable')
        else:
            reaching.append(who)
    return Publishers(tuple(sorted(reaching)), tuple(sorted(unmatched)))


def namesakes(node: Node) -> int:
    """Return how many nodes in the graph carry this node's fully qualified name (itself too)."""
    mine = (node.get_name(), node.get_namespace())
    return sum(1 for entry in node.get_node_names_and_namespaces() if entry == mine)


def _type_name(msg_type: Any) -> str:
    """Return ``pkg/msg/Name`` of a message class."""
    module = msg_type.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_type.__name__}'


class RateLimitedGroup(CallbackGroup):
    """A callback group whose entities run at most once per ``period`` seconds (wall clock)."""

    def __init__(self, period: float) -> None:
        """Let each callback run at most once per ``period`` [s]."""
        super().__init__()
        self.period = float(period)
        self._last = -float('inf')

    def can_execute(self, entity: Any) -> bool:
        """Whether the period has passed since the last callback began."""
        return time.monotonic() - self._last >= self.period

    def beginning_execution(self, entity: Any) -> bool:
        """Begin a callback if the period has passed."""
        if not self.can_execute(entity):
            return False
        self._last = time.monotonic()
        return True

    def ending_execution(self, entity: Any) -> None:
        """Nothing to release."""

"""
The command inputs of a node that must know which command moves the robot.

The plant obeys the command in effect, and an estimator predicts with it; both take it from a
:class:`~p3at_nmpc.loop.command_mux.CommandMux` fed by :class:`CommandInputs`:

- one subscription per ``command.sources`` topic (Twist, or TwistStamped with
  ``cmd_vel_stamped``; :data:`~.qos.COMMAND_READER`: best effort, depth 1, a lifespan --
  a burst replaces, never queues, and nothing is held back or delivered late), in a
  :class:`~.graph.RateLimitedGroup` (at most ``command.max_rate`` callbacks per second,
  whatever the input rate), each message passed on with its DDS publication sequence number;
- ``e_stop`` (``std_msgs/Bool``, from latched and volatile publishers alike);
- every :data:`~.graph.GRAPH_PERIOD`, and whenever DDS matches or unmatches a publisher, each
  topic's publishers from the graph; a flooded topic is unsubscribed while the mux refuses it
  (DDS then stops delivering it: a flood costs the node nothing), and subscribed again after.
"""

from __future__ import annotations

import functools
from typing import Any, Callable

from geometry_msgs.msg import Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.subscription import Subscription
from std_msgs.msg import Bool

from .graph import GRAPH_PERIOD, publishers, RateLimitedGroup
from .qos import COMMAND_READER, subscribe_any_durability
from ..loop.command_mux import CommandMux

__all__ = ['CommandInputs', 'Deliver']

#: ``deliver(source index, message, DDS sequence number or None)``: hand one message on.
Deliver = Callable[[int, Any, 'int | None'], None]


class _Input:
    """One source's subscription (None while it is shed), its resolved topic, its writers."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.subscription: Subscription | None = None
        self.writers = 0


class CommandInputs:
    """The subscriptions of the module text, feeding ``mux``; ``now()`` is the mux's time [s]."""

    def __init__(self, node: Node, mux: CommandMux, stamped: bool, deliver: Deliver,
                 now: Callable[[], float], changed: Callable[[], None] = lambda: None) -> None:
        """Subscribe the mux's sources and ``e_stop``; ``changed()`` follows every graph read."""
        self.node = node
        self.mux = mux
        self.msg_type = TwistStamped if stamped else Twist
        self._deliver = deliver
        self._now = now
        self._changed = changed
        self._inputs = [_Input(source.topic) for source in mux.sources]
        for index in range(len(self._inputs)):
            self._subscribe(index)
        subscribe_any_durability(node, Bool, 'e_stop', self._on_e_stop)
        node.create_timer(GRAPH_PERIOD, self.read_graph,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _subscribe(self, index: int) -> None:
        source = self._inputs[index]
        source.subscription = self.node.create_subscription(
            self.msg_type, source.topic, functools.partial(self._on_message, index),
            COMMAND_READER,
            callback_group=RateLimitedGroup(1.0 / self.mux.config.max_rate),
            event_callbacks=SubscriptionEventCallbacks(
                matched=functools.partial(self._on_matched, index)))
        source.topic = source.subscription.topic_name

    def _on_message(self, index: int, msg: Twist | TwistStamped, info: dict) -> None:
        self._deliver(index, msg, info.get('publication_sequence_number') or None)

    def _on_matched(self, index: int, status: Any) -> None:
        self._inputs[index].writers = int(status.current_count)
        self.read_graph()

    def _on_e_stop(self, msg: Bool) -> None:
        self.mux.e_stop(bool(msg.data), self._now())
        self._changed()

    def read_graph(self) -> None:
        """Give the mux every source's publishers; shed a flooded source, take it back after."""
        now = self._now()
        for index, source in enumerate(self._inputs):
            found = publishers(self.node, source.topic, self.msg_type, COMMAND_READER)
            self.mux.set_publishers(index, found.reaching, source.writers, found.unmatched)
            flooded = self.mux.flooded(index, now)
            if flooded and source.subscription is not None:
                self.node.destroy_subscription(source.subscription)
                source.subscription, source.writers = None, 0
                self.node.get_logger().warning(f'{source.topic} flooded: not listening until '
                                               'the flood has passed')
            elif not flooded and source.subscription is None:
                self._subscribe(index)
                self.mux.listening_again(index)
        self._changed()

"""
The recorder node ``p3at_recorder``: every topic of the system into a rosbag2 MCAP bag.

It discovers topics periodically, subscribes each selected one in raw (CDR) form with a QoS
that matches all its publishers, and writes each message with its receive time (node clock)
through :class:`p3at_nmpc.bag.writer.BagWriter`, flushing every ``flush_period``.  SIGINT and
SIGTERM close the bag; after a kill -9, ``p3at bag-repair DIR`` completes it.  Its status
(``messages_recorded``, ``topics``, ``bytes_written``, ``flushes``, ``messages_missed``,
``messages_dropped``) goes to ``/diagnostics`` once a second.

Under load it says what it lost.  ``messages_missed`` counts the messages that never arrived,
from the gaps in each publisher's DDS sequence numbers (:class:`SequenceGaps`; WARN).  A
topic's receive queue holds at most ``queue_memory`` bytes (its depth shrinks to fit the
largest message seen), so a flood of large messages cannot take the node's memory, and what
such messages leave freed goes back to the system at the next flush.  When the bag reaches
``max_bag_size`` or the disk is full, the recorder stops writing, closes the bag as it
stands (valid, with its metadata.yaml: the room was reserved), keeps running and reports
ERROR with the cause, counting in ``messages_dropped`` what it received since; the rest of
the system runs on.

Run: ``recorder_node --ros-args -p output:=DIR [-p "topics:=[cmd_vel, odometry/filtered]"]
[-r __ns:=/robot1]``.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
import functools
import importlib
from typing import Any

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from .node_base import ConfiguredNode, ERROR, OK, run_node, WARN
from ..bag.metadata import TopicInfo
from ..bag.msgdefs import message_definition, MessageDefinitionError
from ..bag.qos import QosProfile
from ..bag.recording import (default_output, matches_all, queue_depth, RecorderConfig,
                             SequenceGaps, subscription_qos, TopicSelector)
from ..bag.writer import BagFullError, BagWriter
from ..config import ConfigError, SharedConfig

__all__ = ['RecorderNode', 'main', 'qos_from_rclpy', 'qos_to_rclpy']

NODE_NAME = 'p3at_recorder'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
#: A message this large leaves freed buffers that glibc keeps unless asked [bytes].
LARGE_MESSAGE = 1 << 20


def _trim_heap() -> None:
    """Give the memory freed by large messages back to the system (glibc's malloc_trim)."""
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (AttributeError, OSError):  # not glibc
        pass


def qos_from_rclpy(qos: QoSProfile) -> QosProfile:
    """Describe an rclpy QoS profile (e.g. a publisher's offer) in plain Python."""
    return QosProfile(
        history=qos.history.name.lower(), depth=qos.depth,
        reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
        deadline=qos.deadline.nanoseconds, lifespan=qos.lifespan.nanoseconds,
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration=qos.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def qos_to_rclpy(qos: QosProfile) -> QoSProfile:
    """Return the rclpy subscription profile of a keep-last plain-Python profile."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                      reliability=ReliabilityPolicy[qos.reliability.upper()],
                      durability=DurabilityPolicy[qos.durability.upper()])


def _message_class(type_name: str) -> type:
    """Import the Python class of ``pkg/msg/Type`` (ImportError if it is not installed)."""
    package, kind, name = type_name.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as err:
        raise ImportError(f'message type {type_name} is not installed ({err})') from None


@dataclass
class _Recorded:
    """A topic being recorded: its subscription and QoS, its publishers, what it lost."""

    subscription: Subscription
    type_name: str
    qos: QosProfile
    offers: tuple[QosProfile, ...]
    largest: int = 0    # bytes of its largest message so far
    missed: int = 0     # messages that never arrived
    gaps: SequenceGaps = field(default_factory=SequenceGaps)


class RecorderNode(ConfiguredNode):
    """Record the selected topics of the ROS graph into a new bag until closed."""

    def __init__(self, **kwargs: Any) -> None:
        """
        Read and check the parameters, create the bag and start discovering topics.

        A bad parameter raises :class:`ConfigError` before anything is created on disk.
        """
        super().__init__(NODE_NAME, {'shared': (SharedConfig, ''),
                                     'recorder': (RecorderConfig, '')}, **kwargs)
        self.settings: RecorderConfig = self.config('recorder')
        try:  # fail now, not per topic, when the ament index is missing (AMENT_PREFIX_PATH)
            message_definition(DIAGNOSTICS_TYPE)
        except MessageDefinitionError as err:
            raise ConfigError(f'cannot record: {err}') from None
        self._selector = TopicSelector([self._resolve(t) for t in self.settings.topics],
                                       self.settings.topic_regex, self.settings.exclude_regex)
        self.writer = self._open_bag(self.settings.output or default_output(),
                                     self.settings.max_bag_size)
        self._recorded: dict[str, _Recorded] = {}
        self._skipped: dict[str, str] = {}
        self.messages_dropped = 0  # received after the recording stopped
        self.stop_reason = ''      # why the recording stopped early, if it did
        self._large = False        # a large message arrived since the last flush
        self.create_timer(self.settings.discovery_period, self.discover)
        self.create_timer(self.settings.flush_period, self._flush)
        self.get_logger().info(f'recording into {self.writer.bag_dir}')
        self.discover()

    def _resolve(self, topic: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except RuntimeError as err:  # rclpy's RCLError
            reason = str(err).split(', at ')[0].replace('failed to resolve name: ', '')
            raise ConfigError(f"parameter 'topics' has {topic!r}, which is invalid ({reason}): "
                              'allowed ROS topic names') from None

    @staticmethod
    def _open_bag(output: str, max_size: int) -> BagWriter:
        try:
            return BagWriter(output, max_size=max_size)
        except FileExistsError:
            reason = 'it exists and is not an empty directory'
        except OSError as err:
            reason = err.strerror or str(err)
        raise ConfigError(f"parameter 'output' = {output!r} is invalid ({reason}): allowed a "
                          'new or empty directory')

    def discover(self) -> None:
        """Subscribe every newly selected topic that has a publisher; re-match QoS changes."""
        for name, types in self.get_topic_names_and_types():
            if name in self._skipped or not self._selector.wants(name):
                continue
            recorded = self._recorded.get(name)
            if types != ([recorded.type_name] if recorded else types[:1]):
                self._skip(name, f'it is published as {", ".join(types)}' + (
                    f'; recording only {recorded.type_name}' if recorded else ''))
                continue
            offers = tuple(qos_from_rclpy(info.qos_profile)
                           for info in self.get_publishers_info_by_topic(name))
            if not offers:
                continue
            if recorded is None:
                self._subscribe(name, types[0], offers)
                continue
            recorded.offers = offers
            if not matches_all(recorded.qos, offers):
                self.get_logger().warning(f'a new publisher on {name} offers a weaker QoS: '
                                          'subscribing again')
                self._resubscribe(name, recorded, recorded.qos.depth)

    def _subscribe(self, name: str, type_name: str, offers: tuple[QosProfile, ...]) -> None:
        try:
            msg_class = _message_class(type_name)
            definition = message_definition(type_name)
        except (ImportError, MessageDefinitionError) as err:
            self._skip(name, str(err))
            return
        if not self.writer.closed:
            try:
                self.writer.add_topic(TopicInfo(name=name, definition=definition,
                                                offered_qos=offers))
            except OSError as err:
                self._stop(err)
        qos = subscription_qos(offers)
        self._recorded[name] = _Recorded(self._subscription(name, msg_class, qos), type_name,
                                         qos, offers)
        self.get_logger().info(f'recording {name} ({type_name}, {qos.reliability}, '
                               f'{qos.durability})')

    def _subscription(self, name: str, msg_class: type, qos: QosProfile) -> Subscription:
        # Without rclpy's default event handlers: the QoS matches every publisher's by
        # construction (discover() re-matches), and the executor walks each handler at every
        # wake-up -- two per topic, 116 topics for a ten-robot system.
        return self.create_subscription(
            msg_class, name, functools.partial(self._on_message, name), qos_to_rclpy(qos),
            raw=True, event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

    def _resubscribe(self, name: str, recorded: _Recorded, depth: int) -> None:
        """
        Subscribe ``name`` again with the QoS of its current publishers, ``depth`` deep.

        What was in the old queue is lost and counted by the sequence gaps; a
        transient-local topic's publishers send their latched messages once more.
        """
        msg_class = recorded.subscription.msg_type
        self.destroy_subscription(recorded.subscription)
        recorded.qos = subscription_qos(recorded.offers, depth)
        recorded.subscription = self._subscription(name, msg_class, recorded.qos)

    def _skip(self, name: str, reason: str) -> None:
        self._skipped[name] = reason
        self.get_logger().warning(f'cannot record {name}: {reason}')

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        received = self.get_clock().now().nanoseconds
        recorded = self._recorded[topic]
        sequence = info.get('publication_sequence_number') or 0
        recorded.missed += recorded.gaps.observe(sequence, len(recorded.offers))
        if len(data) > recorded.largest:
            self._fit_queue(topic, recorded, len(data))
        self._large = self._large or len(data) >= LARGE_MESSAGE
        if self.writer.closed:
            self.messages_dropped += 1
            return
        try:
            self.writer.write(topic, received, data, info.get('source_timestamp') or received,
                              sequence)
        except OSError as err:
            self.messages_dropped += 1
            self._stop(err)

    def _fit_queue(self, topic: str, recorded: _Recorded, size: int) -> None:
        """Make the queue of ``topic`` shallower if messages of ``size`` bytes overfill it."""
        recorded.largest = size
        depth = queue_depth(self.settings.queue_memory, size)
        if depth < recorded.qos.depth:
            self.get_logger().info(f'{topic} carries messages of {size} bytes: its queue is '
                                   f'now {depth} deep (queue_memory '
                                   f'{self.settings.queue_memory} bytes)')
            self._resubscribe(topic, recorded, depth)

    def _flush(self) -> None:
        if not self.writer.closed:
            try:
                self.writer.flush()
            except OSError as err:
                self._stop(err)
        if self._large:  # else a flood of them leaves hundreds of MB held after it
            self._large = False
            _trim_heap()

    def _stop(self, err: OSError) -> None:
        """Stop writing: close the bag as it stands, and say why (ERROR from now on)."""
        if isinstance(err, BagFullError):
            self.stop_reason = str(err)
        else:
            self.stop_reason = (f'cannot write the bag {self.writer.bag_dir}: '
                                f'{(err.strerror or str(err)).lower()}')
        try:
            self._close()
            self.stop_reason += '; the bag is closed and valid'
        except (OSError, ValueError) as close_err:
            self.stop_reason += (f'; closing it failed too ({close_err}): run p3at bag-repair '
                                 f'{self.writer.bag_dir}')
        self.get_logger().error(f'stopped recording: {self.stop_reason}; messages received '
                                'from now on are counted in messages_dropped')

    @property
    def messages_missed(self) -> int:
        """Return the number of messages that never arrived, on every topic."""
        return sum(r.missed for r in self._recorded.values())

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return the recorder's counters for ``/diagnostics``."""
        writer = self.writer
        missed = self.messages_missed
        values = {'messages_recorded': writer.message_count, 'topics': len(writer.topics),
                  'bytes_written': writer.bytes_written, 'flushes': writer.flush_count,
                  'messages_missed': missed, 'messages_dropped': self.messages_dropped}
        if self.stop_reason:
            return ERROR, f'stopped recording: {self.stop_reason}', values
        problems = []
        if missed:
            worst = max(self._recorded, key=lambda name: self._recorded[name].missed)
            problems.append(f'{missed} messages missed (most on {worst}): the bag lacks them')
        if self._skipped:
            problems.append(f'{len(self._skipped)} topics not (fully) recorded')
        if problems:
            return WARN, '; '.join(problems), values
        return OK, f'recording into {writer.bag_dir}', values

    def _close(self) -> dict[str, Any]:
        """Complete the bag (summary and metadata.yaml), noting in it what it lacks."""
        if self.messages_missed:
            self.writer.custom_data['messages_missed'] = str(self.messages_missed)
        if self.stop_reason:
            self.writer.custom_data['stopped'] = self.stop_reason
        return self.writer.close()

    def on_shutdown(self) -> None:
        """Complete the bag: summary and metadata.yaml (OSError: run p3at bag-repair)."""
        if self.writer.closed:
            self.get_logger().error(f'recording had stopped: {self.stop_reason}; '
                                    f'{self.messages_dropped} messages dropped since')
            return
        metadata = self._close()
        self.get_logger().info(f'closed {self.writer.bag_dir}: {metadata["message_count"]} '
                               f'messages on {len(self.writer.topics)} topics')


def main(args: list[str] | None = None) -> None:
    """Console script ``recorder_node``: record until SIGINT or SIGTERM (exit 0; 2 if bad)."""
    run_node(RecorderNode, args)


if __name__ == '__main__':
    main()

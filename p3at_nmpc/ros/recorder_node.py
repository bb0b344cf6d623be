"""
The recorder node ``p3at_recorder``: every topic of the system into a rosbag2 MCAP bag.

It discovers topics periodically, subscribes each selected one in raw (CDR) form with a QoS
that matches all its publishers, and writes each message with its receive time (node clock)
through :class:`p3at_nmpc.bag.writer.BagWriter`, flushing every ``flush_period``.  SIGINT and
SIGTERM close the bag; after a kill -9, ``p3at bag-repair DIR`` completes it.  Its status
(``messages_recorded``, ``topics``, ``bytes_written``, ``flushes``) goes to ``/diagnostics``
once a second.

Run: ``recorder_node --ros-args -p output:=DIR [-p "topics:=[cmd_vel, odometry/filtered]"]
[-r __ns:=/robot1]``.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import importlib
from typing import Any, Sequence

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from .node_base import ConfiguredNode, OK, run_node, WARN
from ..bag.metadata import TopicInfo
from ..bag.msgdefs import message_definition, MessageDefinitionError
from ..bag.qos import QosProfile
from ..bag.recording import (default_output, matches_all, RecorderConfig, subscription_qos,
                             TopicSelector)
from ..bag.writer import BagWriter
from ..config import ConfigError, SharedConfig

__all__ = ['RecorderNode', 'main', 'qos_from_rclpy', 'qos_to_rclpy']

NODE_NAME = 'p3at_recorder'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'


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


@dataclass(frozen=True)
class _Recorded:
    """A topic being recorded: its subscription, message type and subscription QoS."""

    subscription: Subscription
    type_name: str
    qos: QosProfile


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
        self.writer = self._open_bag(self.settings.output or default_output())
        self._recorded: dict[str, _Recorded] = {}
        self._skipped: dict[str, str] = {}
        self.create_timer(self.settings.discovery_period, self.discover)
        self.create_timer(self.settings.flush_period, self.writer.flush)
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
    def _open_bag(output: str) -> BagWriter:
        try:
            return BagWriter(output)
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
            offers = [qos_from_rclpy(info.qos_profile)
                      for info in self.get_publishers_info_by_topic(name)]
            if not offers:
                continue
            if recorded is None:
                self._subscribe(name, types[0], offers)
            elif not matches_all(recorded.qos, offers):
                self.get_logger().warning(f'a new publisher on {name} offers a weaker QoS: '
                                          'subscribing again')
                self.destroy_subscription(recorded.subscription)
                self._subscribe(name, types[0], offers)

    def _subscribe(self, name: str, type_name: str, offers: Sequence[QosProfile]) -> None:
        try:
            msg_class = _message_class(type_name)
            definition = message_definition(type_name)
        except (ImportError, MessageDefinitionError) as err:
            self._skip(name, str(err))
            return
        self.writer.add_topic(TopicInfo(name=name, definition=definition,
                                        offered_qos=tuple(offers)))
        qos = subscription_qos(offers)
        subscription = self.create_subscription(
            msg_class, name, functools.partial(self._on_message, name), qos_to_rclpy(qos),
            raw=True)
        self._recorded[name] = _Recorded(subscription, type_name, qos)
        self.get_logger().info(f'recording {name} ({type_name}, {qos.reliability}, '
                               f'{qos.durability})')

    def _skip(self, name: str, reason: str) -> None:
        self._skipped[name] = reason
        self.get_logger().warning(f'cannot record {name}: {reason}')

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        received = self.get_clock().now().nanoseconds
        self.writer.write(topic, received, data, info.get('source_timestamp') or received,
                          info.get('publication_sequence_number') or 0)

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return the recorder's counters for ``/diagnostics``."""
        writer = self.writer
        values = {'messages_recorded': writer.message_count, 'topics': len(writer.topics),
                  'bytes_written': writer.bytes_written, 'flushes': writer.flush_count}
        if self._skipped:
            return WARN, f'{len(self._skipped)} topics not (fully) recorded', values
        return OK, f'recording into {writer.bag_dir}', values

    def on_shutdown(self) -> None:
        """Complete the bag: summary and metadata.yaml (OSError: run p3at bag-repair)."""
        metadata = self.writer.close()
        self.get_logger().info(f'closed {self.writer.bag_dir}: {metadata["message_count"]} '
                               f'messages on {len(self.writer.topics)} topics')


def main(args: list[str] | None = None) -> None:
    """Console script ``recorder_node``: record until SIGINT or SIGTERM (exit 0; 2 if bad)."""
    run_node(RecorderNode, args)


if __name__ == '__main__':
    main()

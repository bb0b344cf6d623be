"""
What the recorder records and how it subscribes: its configuration and its decisions.

The recorder node (:mod:`p3at_nmpc.ros.recorder_node`) is glue around these pure functions:
:class:`RecorderConfig` is its parameter schema, :class:`TopicSelector` decides which
discovered topics to record, :func:`subscription_qos` picks the subscription QoS that
matches every publisher of a topic (as rosbag2 does), so that best-effort and
transient-local topics are recorded too, :func:`queue_depth` bounds the memory of a topic's
receive queue, and :class:`SequenceGaps` counts the messages that never arrived.
"""

from __future__ import annotations

from dataclasses import dataclass
import datetime
import re
from typing import Iterable, Sequence

from .qos import QosProfile
from ..config import ConfigError, param

__all__ = ['RecorderConfig', 'SequenceGaps', 'TopicSelector', 'SUBSCRIPTION_DEPTH',
           'default_output', 'matches_all', 'queue_depth', 'subscription_qos']

#: Queue depth of the recorder's subscriptions (rosbag2 uses 10; bursts need more), at most.
SUBSCRIPTION_DEPTH = 100


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters; all are fixed while it runs."""

    output: str = param(
        '', 'bag directory to create (it must not exist or be empty); '
        "empty: 'p3at_bag_<UTC date-time>' in the working directory", runtime=False)
    topics: tuple[str, ...] = param(
        (), 'topics to record (relative names resolve in the node namespace); empty: every '
        'discovered topic that topic_regex and exclude_regex select', kind='strs',
        runtime=False)
    topic_regex: str = param(
        '', 'also record every topic whose absolute name matches this Python regular '
        'expression (re.search); empty: all topics when topics is empty', runtime=False)
    exclude_regex: str = param(
        '/rosout|/parameter_events', 'never record a topic that this regular expression '
        'matches (re.search), unless it is listed in topics; empty: exclude none',
        runtime=False)
    discovery_period: float = param(
        0.5, 'period of looking for new topics and publishers [s]', lo=0.05, hi=60.0,
        runtime=False)
    flush_period: float = param(
        0.25, 'period of writing received messages to disk [s]: a killed recorder loses at '
        'most the messages of the last period', lo=0.0, lo_open=True, hi=0.5, runtime=False)
    max_bag_size: int = param(
        0, 'largest size of the bag, metadata.yaml included [bytes]: a message that would '
        'take it beyond is not written, the bag is closed as it stands (valid) and the node '
        'keeps running, reporting ERROR and counting messages_dropped (a full disk is met '
        'the same way); 0: no limit but the disk', lo=0, hi=10**14, runtime=False)
    queue_memory: int = param(
        64 * 2**20, 'bytes that the receive queue of one topic may hold [bytes]: its depth '
        f'is this over the largest message seen on it, from 1 to {SUBSCRIPTION_DEPTH} '
        '(64 MiB: 100 deep up to 671 kB messages, 4 deep for 16 MB point clouds)',
        lo=2**20, hi=2**34, runtime=False)

    def __post_init__(self) -> None:
        """Check that both regular expressions compile."""
        for name in ('topic_regex', 'exclude_regex'):
            pattern = getattr(self, name)
            try:
                re.compile(pattern)
            except re.error as err:
                raise ConfigError(f"parameter '{name}' = {pattern!r} is invalid ({err}): "
                                  'allowed a Python regular expression') from None


class TopicSelector:
    """
    Decide from its absolute name whether a discovered topic is recorded.

    A topic listed in ``topics`` is always recorded.  Otherwise, when ``topics`` is empty or
    ``topic_regex`` is given, a topic is recorded if ``topic_regex`` (empty: anything)
    matches it and ``exclude_regex`` (empty: nothing) does not.
    """

    def __init__(self, topics: Iterable[str], topic_regex: str = '',
                 exclude_regex: str = '') -> None:
        """Take absolute topic names and the two regular expressions."""
        self.topics = frozenset(topics)
        self._include = re.compile(topic_regex) if topic_regex else None
        self._exclude = re.compile(exclude_regex) if exclude_regex else None

    def wants(self, name: str) -> bool:
        """Return whether the topic ``name`` (absolute) is recorded."""
        if name in self.topics:
            return True
        if self.topics and self._include is None:
            return False
        if self._include is not None and not self._include.search(name):
            return False
        return self._exclude is None or not self._exclude.search(name)


def subscription_qos(offers: Sequence[QosProfile],
                     depth: int = SUBSCRIPTION_DEPTH) -> QosProfile:
    """
    Return the subscription QoS that matches every offered profile and loses the least.

    Reliable only if every publisher is reliable, transient-local only if every publisher
    is (then the latched messages are received too); keep-last ``depth`` deep.
    """
    reliable = bool(offers) and all(o.reliability == 'reliable' for o in offers)
    latched = bool(offers) and all(o.durability == 'transient_local' for o in offers)
    return QosProfile(history='keep_last', depth=depth,
                      reliability='reliable' if reliable else 'best_effort',
                      durability='transient_local' if latched else 'volatile')


def matches_all(requested: QosProfile, offers: Iterable[QosProfile]) -> bool:
    """Return whether a subscription with ``requested`` QoS matches every offered profile."""
    return all((requested.reliability != 'reliable' or o.reliability == 'reliable')
               and (requested.durability != 'transient_local'
                    or o.durability == 'transient_local')
               for o in offers)


def default_output() -> str:
    """Return the default bag directory name, ``p3at_bag_YYYY_MM_DD-HH_MM_SS`` (UTC now)."""
    return datetime.datetime.now(datetime.timezone.utc).strftime('p3at_bag_%Y_%m_%d-%H_%M_%S')


def queue_depth(memory: int, largest: int) -> int:
    """
    Return the queue depth whose messages of ``largest`` bytes fit in ``memory`` bytes.

    A DDS reader keeps up to its depth in received messages while the recorder is behind;
    bounded by bytes, the recorder's memory stays bounded whatever the size of the messages.
    """
    return max(1, min(SUBSCRIPTION_DEPTH, memory // max(1, largest)))


class SequenceGaps:
    """
    Count the messages of one topic that never arrived, from the senders' sequence numbers.

    Every DDS publisher numbers its messages 1, 2, 3, ... (rclpy's message info:
    ``publication_sequence_number``), so a gap between two messages of one publisher is
    messages lost on the way: a full queue, a best-effort drop.  rclpy's message info does
    not say which publisher sent a message (it holds the two timestamps and the two
    sequence numbers, and no publisher GID), so a message is given to the publisher whose
    last number is the highest below its own.  With one publisher, the count is exact; with
    several, it is exact while nothing is lost, and an estimate otherwise.  A number that no
    publisher can continue starts a new one (a publisher that joined or restarted: what it
    sent before is not counted); at most ``2 n + 2`` are followed for ``n`` publishers, and
    the one not heard from the longest is dropped.
    """

    def __init__(self) -> None:
        """Start with no publisher followed."""
        self._last: list[int] = []  # each publisher's last number, the least recent first

    def observe(self, sequence: int, publishers: int) -> int:
        """Return how many messages are missing before ``sequence`` (0: none or unknown)."""
        if sequence <= 0:  # an rmw without sequence numbers
            return 0
        below = [i for i, last in enumerate(self._last) if last < sequence]
        missed = 0
        if below:
            i = max(below, key=self._last.__getitem__)
            missed = sequence - self._last.pop(i) - 1
        elif len(self._last) >= 2 * max(1, publishers) + 2:
            del self._last[0]
        self._last.append(sequence)
        return missed

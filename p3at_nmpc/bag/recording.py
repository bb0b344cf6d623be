"""
What the recorder records and how it subscribes: its configuration and its decisions.

The recorder node (:mod:`p3at_nmpc.ros.recorder_node`) is glue around these pure functions:
:class:`RecorderConfig` is its parameter schema, :class:`TopicSelector` decides which
discovered topics to record, and :func:`subscription_qos` picks the subscription QoS that
matches every publisher of a topic (as rosbag2 does), so that best-effort and
transient-local topics are recorded too.
"""

from __future__ import annotations

from dataclasses import dataclass
import datetime
import re
from typing import Iterable, Sequence

from .qos import QosProfile
from ..config import ConfigError, param

__all__ = ['RecorderConfig', 'TopicSelector', 'SUBSCRIPTION_DEPTH', 'default_output',
           'matches_all', 'subscription_qos']

#: Queue depth of the recorder's subscriptions (rosbag2 uses 10; bursts need more).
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


def subscription_qos(offers: Sequence[QosProfile]) -> QosProfile:
    """
    Return the subscription QoS that matches every offered profile and loses the least.

    Reliable only if every publisher is reliable, transient-local only if every publisher
    is (then the latched messages are received too); keep-last with a deep queue.
    """
    reliable = bool(offers) and all(o.reliability == 'reliable' for o in offers)
    latched = bool(offers) and all(o.durability == 'transient_local' for o in offers)
    return QosProfile(history='keep_last', depth=SUBSCRIPTION_DEPTH,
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

"""
QoS profiles as rosbag2 stores them, in plain Python (no rclpy).

rosbag2 records the QoS that the publishers of a topic offered, once in each MCAP channel's
metadata (a YAML string) and once in ``metadata.yaml`` (a YAML list).  Jazzy (metadata
version 9) writes the policies as words and durations as ``{sec, nsec}``; its "infinite"
duration is the largest signed 64-bit nanosecond count.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import yaml

__all__ = ['INFINITE_NS', 'QosProfile', 'dump_qos_profiles', 'parse_qos_profiles']

#: rmw's RMW_DURATION_INFINITE in nanoseconds: written as sec 9223372036, nsec 854775807.
INFINITE_NS = 2**63 - 1

_POLICY_WORDS = {
    'history': ('keep_last', 'keep_all', 'system_default', 'unknown'),
    'reliability': ('reliable', 'best_effort', 'system_default', 'best_available', 'unknown'),
    'durability': ('volatile', 'transient_local', 'system_default', 'best_available',
                   'unknown'),
    'liveliness': ('automatic', 'manual_by_topic', 'system_default', 'best_available',
                   'unknown'),
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


@dataclass(frozen=True)
class QosProfile:
    """One QoS profile: policies as rosbag2's words, durations in nanoseconds."""

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: int = INFINITE_NS
    lifespan: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        """Refuse a policy word rmw does not know, or a negative depth or duration."""
        for policy, words in _POLICY_WORDS.items():
            if getattr(self, policy) not in words:
                raise ValueError(f'QoS {policy} {getattr(self, policy)!r} is not one of '
                                 f'{", ".join(words)}')
        for name in ('depth',) + _DURATIONS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f'QoS {name} {value!r} is not a non-negative integer')

    def to_dict(self) -> dict[str, Any]:
        """Return the profile in the layout of rosbag2's v9 YAML, keys in rosbag2's order."""
        out: dict[str, Any] = {}
        for name in ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
                     'liveliness', 'liveliness_lease_duration',
                     'avoid_ros_namespace_conventions'):
            value = getattr(self, name)
            if name in _DURATIONS:
                sec, nsec = divmod(value, 10**9)
                value = {'sec': sec, 'nsec': nsec}
            out[name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> QosProfile:
        """Build a profile from rosbag2's v9 YAML layout (ValueError if malformed)."""
        try:
            kwargs = {name: data[name]
                      for name in ('history', 'depth', 'reliability', 'durability',
                                   'liveliness', 'avoid_ros_namespace_conventions')}
            for name in _DURATIONS:
                kwargs[name] = int(data[name]['sec']) * 10**9 + int(data[name]['nsec'])
        except (KeyError, TypeError) as err:
            raise ValueError(f'QoS profile {dict(data)!r} lacks {err}') from None
        return cls(**kwargs)


def dump_qos_profiles(profiles: Iterable[QosProfile]) -> str:
    """Return profiles as the YAML string rosbag2 puts in an MCAP channel's metadata."""
    return yaml.safe_dump([p.to_dict() for p in profiles], sort_keys=False)


def parse_qos_profiles(text: str) -> tuple[QosProfile, ...]:
    """Parse the YAML string of :func:`dump_qos_profiles` (ValueError if malformed)."""
    if not text.strip():
        return ()
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(f'offered_qos_profiles is not YAML: {err}') from None
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f'offered_qos_profiles is not a list of profiles: {text!r}')
    return tuple(QosProfile.from_dict(i) for i in items)

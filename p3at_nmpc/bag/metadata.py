"""
The rosbag2 bag description (metadata version 9, as ROS 2 Jazzy writes and reads it).

The same mapping goes to ``metadata.yaml`` beside the MCAP file (under the key
``rosbag2_bagfile_information``) and into the MCAP file itself, as the ``serialized_metadata``
of a metadata record named ``rosbag2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from typing import Any, Mapping, Sequence

import yaml

from .msgdefs import MessageDefinition
from .qos import QosProfile

__all__ = ['METADATA_FILE', 'METADATA_VERSION', 'TopicInfo', 'bag_metadata', 'dump_metadata',
           'write_metadata_file']

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'


@dataclass(frozen=True)
class TopicInfo:
    """A recorded topic: absolute name, message type and definition, offered QoS profiles."""

    name: str
    definition: MessageDefinition
    offered_qos: tuple[QosProfile, ...] = field(default=())

    @property
    def type_name(self) -> str:
        """Return the message type, ``pkg/msg/Type``."""
        return self.definition.type_name


def bag_metadata(file_name: str, topics: Sequence[TopicInfo], counts: Mapping[str, int],
                 start_ns: int, end_ns: int,
                 custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
    """
    Return the v9 description of a one-file MCAP bag (times are log times in ns).

    ``custom_data`` (string to string, rosbag2's field for a recorder's own notes) is null
    when empty, as rosbag2 writes it.
    """
    total = sum(counts.get(t.name, 0) for t in topics)
    if total == 0:
        start_ns = end_ns = 0
    duration = {'nanoseconds': end_ns - start_ns}
    starting_time = {'nanoseconds_since_epoch': start_ns}
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': duration,
        'starting_time': starting_time,
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name,
                                'type': t.type_name,
                                'serialization_format': 'cdr',
                                'offered_qos_profiles': [q.to_dict() for q in t.offered_qos],
                                'type_description_hash': t.definition.type_hash},
             'message_count': counts.get(t.name, 0)}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name, 'starting_time': dict(starting_time),
                   'duration': dict(duration), 'message_count': total}],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


def dump_metadata(metadata: Mapping[str, Any]) -> str:
    """Return the description as YAML (the ``serialized_metadata`` of the MCAP record)."""
    return yaml.safe_dump(dict(metadata), sort_keys=False)


def write_metadata_file(bag_dir: str | os.PathLike[str], metadata: Mapping[str, Any]) -> str:
    """Write ``bag_dir/metadata.yaml`` atomically (temporary file, fsync, rename); return path."""
    path = os.path.join(bag_dir, METADATA_FILE)
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(dump_metadata({'rosbag2_bagfile_information': dict(metadata)}))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path

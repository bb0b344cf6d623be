"""
A crash-tolerant rosbag2 MCAP bag writer working on CDR bytes.

A bag is a directory ``DIR`` holding ``DIR/<name>_0.mcap`` and, once closed,
``DIR/metadata.yaml``.  The MCAP file follows rosbag2's ``ros2`` profile: one ``ros2msg``
schema per message type, one ``cdr`` channel per topic whose metadata carries the offered QoS
profiles and the type hash, small uncompressed chunks, and at close a summary plus a
``rosbag2`` metadata record.  :meth:`BagWriter.flush` writes the chunk in progress to the file,
so a process killed mid-recording loses at most what arrived since the last flush;
:func:`p3at_nmpc.bag.repair.repair` then completes the file.
"""

from __future__ import annotations

import os
from typing import Any

from mcap.writer import CompressionType, Writer

from .metadata import bag_metadata, dump_metadata, TopicInfo, write_metadata_file
from .qos import dump_qos_profiles

__all__ = ['BagWriter', 'CHUNK_SIZE', 'mcap_file_name']

CHUNK_SIZE = 16 * 1024
PROFILE = 'ros2'
LIBRARY = 'p3at_nmpc'
_U32 = 2**32
_U64 = 2**64


def mcap_file_name(bag_dir: str | os.PathLike[str]) -> str:
    """Return rosbag2's name for the first file of a bag directory: ``<name>_0.mcap``."""
    return os.path.basename(os.path.normpath(bag_dir)) + '_0.mcap'


class BagWriter:
    """
    Write one rosbag2 MCAP bag; create it on construction, complete it with :meth:`close`.

    ``bag_dir`` must not exist yet or be an empty directory (FileExistsError otherwise), as
    with ``ros2 bag record``.  Chunks are uncompressed, as rosbag2's default.  Use it as a
    context manager or call :meth:`close`.
    """

    def __init__(self, bag_dir: str | os.PathLike[str], *, file_name: str | None = None) -> None:
        """Create ``bag_dir`` and start its MCAP file (``file_name`` defaults to rosbag2's)."""
        self.bag_dir = os.fspath(bag_dir)
        if os.path.exists(self.bag_dir) and not (os.path.isdir(self.bag_dir)
                                                 and not os.listdir(self.bag_dir)):
            raise FileExistsError(f'{self.bag_dir} exists and is not an empty directory')
        os.makedirs(self.bag_dir, exist_ok=True)
        self.file_name = file_name or mcap_file_name(self.bag_dir)
        self.path = os.path.join(self.bag_dir, self.file_name)
        self._file = open(self.path, 'xb')
        self._mcap = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.NONE)
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        self._file.flush()
        self._topics: dict[str, TopicInfo] = {}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.message_count = 0
        self.flush_count = 0
        self._pending = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        self.closed = False

    @property
    def topics(self) -> tuple[TopicInfo, ...]:
        """Return the topics added so far, in order."""
        return tuple(self._topics.values())

    @property
    def bytes_written(self) -> int:
        """Return the number of MCAP bytes handed to the file so far."""
        return self._file.tell() if not self._file.closed else os.path.getsize(self.path)

    def add_topic(self, topic: TopicInfo) -> None:
        """Register a topic (its schema once per type); re-adding the same topic is a no-op."""
        self._check_open()
        known = self._topics.get(topic.name)
        if known is not None:
            if known.type_name != topic.type_name:
                raise ValueError(f'topic {topic.name} is already recorded as '
                                 f'{known.type_name}, not {topic.type_name}')
            return
        definition = topic.definition
        schema_id = self._schemas.get(definition.type_name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(definition.type_name, definition.encoding,
                                                   definition.text.encode('utf-8'))
            self._schemas[definition.type_name] = schema_id
        metadata = {'offered_qos_profiles': dump_qos_profiles(topic.offered_qos),
                    'topic_type_hash': definition.type_hash}
        self._channels[topic.name] = self._mcap.register_channel(topic.name, 'cdr', schema_id,
                                                                 metadata)
        self._topics[topic.name] = topic
        self.counts[topic.name] = 0

    def write(self, topic: str, log_time_ns: int, data: bytes,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """
        Append one CDR-serialized message of an added topic, stamped with its log time.

        A publish time MCAP cannot store (negative, as from a sender whose clock is before
        1970, or beyond 64 bits) is replaced by the log time, so the message is still kept.
        """
        self._check_open()
        channel = self._channels.get(topic)
        if channel is None:
            raise KeyError(f'topic {topic} was not added to the bag')
        if log_time_ns < 0:
            raise ValueError(f'log time {log_time_ns} of a message on {topic} is negative')
        publish = publish_time_ns if publish_time_ns is not None and 0 <= publish_time_ns < _U64 \
            else log_time_ns
        self._mcap.add_message(channel, log_time_ns, bytes(data), publish, sequence % _U32)
        self.counts[topic] += 1
        self.message_count += 1
        self._pending += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns,
                                                                        log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)

    def flush(self) -> bool:
        """Write the chunk in progress to the file; return whether there was anything new."""
        self._check_open()
        if not self._pending:
            return False
        self._mcap.flush()
        self._pending = 0
        self.flush_count += 1
        return True

    def metadata(self) -> dict[str, Any]:
        """Return the bag's rosbag2 description (metadata version 9) as it stands now."""
        start = self._start_ns if self._start_ns is not None else 0
        return bag_metadata(self.file_name, self.topics, self.counts, start, self._end_ns)

    def close(self) -> dict[str, Any]:
        """
        Complete the MCAP file (summary, ``rosbag2`` record), write metadata.yaml; return it.

        Closing twice is harmless.
        """
        metadata = self.metadata()
        if self.closed:
            return metadata
        self.closed = True
        try:
            self._mcap.add_metadata('rosbag2', {'serialized_metadata': dump_metadata(metadata)})
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        write_metadata_file(self.bag_dir, metadata)
        return metadata

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(f'bag {self.bag_dir} is closed')

    def __enter__(self) -> BagWriter:
        """Return the writer itself."""
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Close the bag, also when the block raised."""
        self.close()

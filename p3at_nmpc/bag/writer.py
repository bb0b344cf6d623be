"""
A crash-tolerant rosbag2 MCAP bag writer working on CDR bytes.

A bag is a directory ``DIR`` holding ``DIR/<name>_0.mcap`` and, once closed,
``DIR/metadata.yaml``.  The MCAP file follows rosbag2's ``ros2`` profile: one ``ros2msg``
schema per message type, one ``cdr`` channel per topic whose metadata carries the offered QoS
profiles and the type hash, small uncompressed chunks, and at close a summary plus a
``rosbag2`` metadata record.  :meth:`BagWriter.flush` writes the chunk in progress to the file,
so a process killed mid-recording loses at most what arrived since the last flush;
:func:`p3at_nmpc.bag.repair.repair` then completes the file.

The room of every write and of closing is secured first (:mod:`.space`): when the disk is
full, or the bag would grow beyond ``max_size``, :meth:`BagWriter.write` raises
:class:`~.space.BagFullError` before anything changed, and :meth:`BagWriter.close` still
writes a complete bag of what was kept.
"""

from __future__ import annotations

import os
from typing import Any, BinaryIO

from mcap.opcode import Opcode
from mcap.writer import CompressionType, Writer

from .metadata import bag_metadata, dump_metadata, TopicInfo, write_metadata_file
from .qos import dump_qos_profiles
from .space import BagFullError, SpaceKeeper

__all__ = ['BagFullError', 'BagWriter', 'CHUNK_SIZE', 'mcap_file_name']

CHUNK_SIZE = 16 * 1024
PROFILE = 'ros2'
LIBRARY = 'p3at_nmpc'
_U32 = 2**32
_U64 = 2**64
#: Bytes of the summary per chunk index (and per channel in it), and around it.
_CHUNK_INDEX_BYTES, _CHANNEL_INDEX_BYTES, _CLOSING_BYTES = 80, 10, 8192
_CHUNK_OPCODE = bytes([Opcode.CHUNK])


def mcap_file_name(bag_dir: str | os.PathLike[str]) -> str:
    """Return rosbag2's name for the first file of a bag directory: ``<name>_0.mcap``."""
    return os.path.basename(os.path.normpath(bag_dir)) + '_0.mcap'


class _Tally:
    """The bag file as the MCAP writer sees it: writes pass through, bytes and chunks counted."""

    def __init__(self, file: BinaryIO) -> None:
        self.file = file
        self.position = 0
        self.chunks = 0

    def write(self, data: bytes) -> int:
        self.file.write(data)
        self.position += len(data)
        if data[:1] == _CHUNK_OPCODE:  # the MCAP writer writes a chunk record on its own
            self.chunks += 1
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        self.file.flush()


def _metadata_bound(file_name: str, topic: TopicInfo | None) -> int:
    """
    Return a bound on what ``topic`` adds to the metadata text (None: the text without topics).

    Each topic is dumped alone, once, with counts and times of the most digits they can
    have, its lines indented deeper, as in ``metadata.yaml``: dumping the whole metadata at
    every new topic cost O(topics) each (seconds, with 90 topics on a busy machine, while
    the recorder's executor waited).
    """
    big = 10 ** 19
    if topic is None:
        text = dump_metadata(bag_metadata(file_name, [], {}, big, 2 * big,
                                          {'messages_missed': str(big)}))
        return len(text) + 4 * text.count('\n') + 1024  # room for more custom data
    entry = bag_metadata(file_name, [topic], {topic.name: big}, 0, 0)
    text = dump_metadata({'topics': entry['topics_with_message_count']})
    return len(text) + 4 * text.count('\n') + 64


class BagWriter:
    """
    Write one rosbag2 MCAP bag; create it on construction, complete it with :meth:`close`.

    ``bag_dir`` must not exist yet or be an empty directory (FileExistsError otherwise), as
    with ``ros2 bag record``.  Chunks are uncompressed, as rosbag2's default.  ``max_size``
    (bytes, 0: none) bounds the whole bag, ``metadata.yaml`` included.  Use it as a context
    manager or call :meth:`close`.
    """

    def __init__(self, bag_dir: str | os.PathLike[str], *, file_name: str | None = None,
                 max_size: int = 0) -> None:
        """Create ``bag_dir`` and start its MCAP file (``file_name`` defaults to rosbag2's)."""
        self.bag_dir = os.fspath(bag_dir)
        if os.path.exists(self.bag_dir) and not (os.path.isdir(self.bag_dir)
                                                 and not os.listdir(self.bag_dir)):
            raise FileExistsError(f'{self.bag_dir} exists and is not an empty directory')
        os.makedirs(self.bag_dir, exist_ok=True)
        self.file_name = file_name or mcap_file_name(self.bag_dir)
        self.path = os.path.join(self.bag_dir, self.file_name)
        self._file = open(self.path, 'xb')
        try:
            self._space = SpaceKeeper(self.bag_dir, self._file.fileno(), max_size,
                                      _CLOSING_BYTES)
            self._space.secure(_CLOSING_BYTES, _CLOSING_BYTES)
        except BaseException:
            self._file.close()
            raise
        self._tally = _Tally(self._file)
        self._mcap = Writer(self._tally, chunk_size=CHUNK_SIZE,
                            compression=CompressionType.NONE)
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        self._file.flush()
        self._definition_bytes = 0   # schemas and channels, repeated in the summary
        self._metadata_bytes = _metadata_bound(self.file_name, None)  # written twice at close
        #: Written into ``custom_data`` of the metadata at close (string to string).
        self.custom_data: dict[str, str] = {}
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
        return self._tally.position

    def _closing_size(self) -> int:
        """Return a bound on the bytes that closing writes: summary, record, metadata.yaml."""
        per_chunk = _CHUNK_INDEX_BYTES + _CHANNEL_INDEX_BYTES * len(self._channels)
        return (_CLOSING_BYTES + 2 * (self._definition_bytes + self._metadata_bytes)
                + (self._tally.chunks + 1) * per_chunk)

    def _secure(self, size: int) -> None:
        """
        Secure the room of adding ``size`` bytes and of closing after it (BagFullError).

        The MCAP writer holds at most CHUNK_SIZE bytes before an addition, and writes them
        with the addition, a 49-byte chunk header and message indexes of 16 bytes per
        message (31 bytes at least) and 15 per channel: less than the bound taken here.
        """
        bound = 2 * (CHUNK_SIZE + size) + 4096 + 16 * len(self._channels)
        self._space.secure(self._tally.position + bound, self._closing_size())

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
        schema = definition.text.encode('utf-8')
        metadata = {'offered_qos_profiles': dump_qos_profiles(topic.offered_qos),
                    'topic_type_hash': definition.type_hash}
        size = len(schema) + len(topic.name) + sum(map(len, metadata.values())) + 256
        self._secure(size)
        schema_id = self._schemas.get(definition.type_name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(definition.type_name, definition.encoding,
                                                   schema)
            self._schemas[definition.type_name] = schema_id
        self._channels[topic.name] = self._mcap.register_channel(topic.name, 'cdr', schema_id,
                                                                 metadata)
        self._topics[topic.name] = topic
        self.counts[topic.name] = 0
        self._definition_bytes += size
        self._metadata_bytes += _metadata_bound(self.file_name, topic)

    def write(self, topic: str, log_time_ns: int, data: bytes,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """
        Append one CDR-serialized message of an added topic, stamped with its log time.

        A publish time MCAP cannot store (negative, as from a sender whose clock is before
        1970, or beyond 64 bits) is replaced by the log time, so the message is still kept.
        Raises :class:`BagFullError` (and writes nothing) when the size limit or the disk
        leaves no room for it.
        """
        self._check_open()
        channel = self._channels.get(topic)
        if channel is None:
            raise KeyError(f'topic {topic} was not added to the bag')
        if log_time_ns < 0:
            raise ValueError(f'log time {log_time_ns} of a message on {topic} is negative')
        publish = publish_time_ns if publish_time_ns is not None and 0 <= publish_time_ns < _U64 \
            else log_time_ns
        self._secure(len(data))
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
        return bag_metadata(self.file_name, self.topics, self.counts, start, self._end_ns,
                            self.custom_data)

    def close(self) -> dict[str, Any]:
        """
        Complete the MCAP file (summary, ``rosbag2`` record), write metadata.yaml; return it.

        The room for this was reserved, so that it works on a full disk too.  Closing twice
        is harmless.
        """
        metadata = self.metadata()
        if self.closed:
            return metadata
        self.closed = True
        self._space.release()
        try:
            self._mcap.add_metadata('rosbag2', {'serialized_metadata': dump_metadata(metadata)})
            self._mcap.finish()
            self._file.flush()
            self._space.trim(self._tally.position)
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

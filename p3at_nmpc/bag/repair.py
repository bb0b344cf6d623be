"""
Complete the bag of a recorder that was killed: ``p3at bag-repair DIR``.

A killed :class:`~p3at_nmpc.bag.writer.BagWriter` leaves an MCAP file without its summary (and
so unreadable by rosbag2) and no ``metadata.yaml``.  :func:`repair` reads the file record by
record, keeps every complete chunk (the truncated tail is dropped), writes the same schemas,
channels and messages into a complete MCAP through the same writer, regenerates
``metadata.yaml``, and then replaces the files by rename.  A complete bag is rewritten
unchanged, so repairing twice is harmless.  The reserve file a killed recorder leaves
(:data:`~.space.RESERVE_FILE`) is deleted first, which gives its room back to the repair.

The repaired copy is written beside the original before it replaces it, so it needs about the
bag's size free on the same disk; an error says so, and what to do, on one line.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import errno
import glob
import os
import shutil
import struct
import sys
import tempfile
from typing import BinaryIO, Iterator, Sequence

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC as MCAP_MAGIC
import zstandard

from .metadata import METADATA_FILE, TopicInfo
from .msgdefs import MessageDefinition
from .qos import parse_qos_profiles
from .space import RESERVE_FILE
from .writer import BagWriter

__all__ = ['RepairError', 'RepairReport', 'add_arguments', 'explain', 'main', 'repair', 'run']

DESCRIPTION = ('Complete a rosbag2 MCAP bag whose recorder was killed (kill -9, power loss): '
               'keep every complete chunk, rewrite the summary and metadata.yaml.')

#: What reading a truncated or damaged MCAP tail raises (lz4 raises RuntimeError).
_TRUNCATION_ERRORS = (McapError, struct.error, ValueError, RuntimeError, zstandard.ZstdError)


class RepairError(Exception):
    """A directory that cannot be repaired; the message is one line."""


@dataclass
class RepairReport:
    """What :func:`repair` found and kept."""

    bag_dir: str
    file_name: str
    message_counts: dict[str, int] = field(default_factory=dict)
    was_complete: bool = False  # the input had its footer: nothing was lost
    bytes_dropped: int = 0      # unreadable bytes at the end of the input
    stop_reason: str = ''       # why reading stopped early, if it did

    @property
    def message_count(self) -> int:
        """Return the number of messages kept."""
        return sum(self.message_counts.values())

    def summary(self) -> str:
        """Describe the repair in one line."""
        state = ('the file was complete' if self.was_complete else
                 f'dropped {self.bytes_dropped} unreadable bytes at the end ({self.stop_reason})')
        return (f'repaired {self.bag_dir}: kept {self.message_count} messages on '
                f'{len(self.message_counts)} topics; {state}')


def repair(bag_dir: str | os.PathLike[str]) -> RepairReport:
    """Rewrite the bag in ``bag_dir`` as a complete MCAP plus metadata.yaml; report it."""
    bag_dir = os.fspath(bag_dir)
    source = _find_mcap(bag_dir)
    report = RepairReport(bag_dir=bag_dir, file_name=os.path.basename(source))
    try:
        os.remove(os.path.join(bag_dir, RESERVE_FILE))
    except FileNotFoundError:
        pass
    tmp_dir = tempfile.mkdtemp(prefix='.repair-', dir=bag_dir)
    try:
        with BagWriter(tmp_dir, file_name=report.file_name) as writer:
            _copy(source, writer, report)
        report.message_counts = dict(writer.counts)
        os.replace(os.path.join(tmp_dir, report.file_name), source)
        os.replace(os.path.join(tmp_dir, METADATA_FILE), os.path.join(bag_dir, METADATA_FILE))
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return report


def _find_mcap(bag_dir: str) -> str:
    if not os.path.isdir(bag_dir):
        raise RepairError(f'not a bag directory: {bag_dir} (no such directory)')
    files = sorted(glob.glob(os.path.join(glob.escape(bag_dir), '*.mcap')))
    if not files:
        raise RepairError(f'not a bag directory: {bag_dir} (no .mcap file in it)')
    if len(files) > 1:
        raise RepairError(f'{bag_dir} holds {len(files)} .mcap files; only one-file bags '
                          'can be repaired')
    return files[0]


def _copy(source: str, writer: BagWriter, report: RepairReport) -> None:
    """Copy the readable records of ``source`` into ``writer``."""
    schemas: dict[int, Schema] = {}
    topics: dict[int, str] = {}
    with open(source, 'rb') as f:
        for record in _readable_records(f, source, report):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                topics[record.id] = _add_channel(writer, record, schemas)
            elif isinstance(record, Message):
                if record.channel_id not in topics:
                    raise RepairError(f'{source}: a message refers to unknown channel '
                                      f'{record.channel_id}')
                writer.write(topics[record.channel_id], record.log_time, record.data,
                             record.publish_time, record.sequence)
            elif isinstance(record, Footer):
                report.was_complete = True


def _readable_records(f: BinaryIO, source: str, report: RepairReport) -> Iterator[object]:
    """
    Yield the records of an MCAP file up to the first unreadable one (noted in the report).

    A chunk's records are yielded only once the whole chunk was read and its CRC checked, so
    a truncated chunk yields nothing.
    """
    head = f.read(8)
    f.seek(0)
    if head != MCAP_MAGIC:
        raise RepairError(f'{source} is not an MCAP file')
    records = StreamReader(f, validate_crcs=True).records
    good_end = len(MCAP_MAGIC)
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except _TRUNCATION_ERRORS as err:
            report.stop_reason = _describe(err)
            report.bytes_dropped = os.fstat(f.fileno()).st_size - good_end
            return
        good_end = f.tell()
        yield record


def _add_channel(writer: BagWriter, channel: Channel, schemas: dict[int, Schema]) -> str:
    schema = schemas.get(channel.schema_id)
    if schema is None:
        raise RepairError(f'topic {channel.topic} has no schema (schema id {channel.schema_id})')
    try:
        qos = parse_qos_profiles(channel.metadata.get('offered_qos_profiles', ''))
    except ValueError as err:
        raise RepairError(f'topic {channel.topic}: {err}') from None
    definition = MessageDefinition(type_name=schema.name,
                                   text=schema.data.decode('utf-8', errors='replace'),
                                   type_hash=channel.metadata.get('topic_type_hash', ''),
                                   encoding=schema.encoding)
    writer.add_topic(TopicInfo(name=channel.topic, definition=definition, offered_qos=qos))
    return channel.topic


def _describe(err: Exception) -> str:
    if isinstance(err, (EndOfFile, struct.error)):
        return 'the file ends before its footer: the recorder did not close it'
    return f'{type(err).__name__}: {err}'.strip().rstrip(':')


def explain(err: OSError, bag_dir: str) -> str:
    """Return one line naming why the repair of ``bag_dir`` failed and what to do about it."""
    cause = os.strerror(err.errno) if err.errno else (err.strerror or str(err))
    where = f'cannot repair {bag_dir}: {cause.lower()}'
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        try:
            need = sum(os.path.getsize(f) for f in glob.glob(os.path.join(
                glob.escape(bag_dir), '*.mcap')))
            stat = os.statvfs(bag_dir)
            room = f' about {need} bytes free beside it ({stat.f_bavail * stat.f_frsize} free)'
        except OSError:
            room = ' about its size free beside it'
        return (f'{where}: the repaired copy is written beside the bag and needs{room}; '
                'free space on that disk, or copy the bag to a disk with room and repair '
                'the copy')
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return (f'{where} ({err.filename}): the repair writes into the bag directory; copy '
                'the bag somewhere writable and repair the copy')
    return f'{where}' + (f' ({err.filename})' if err.filename else '')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``p3at bag-repair`` to ``parser``."""
    parser.add_argument('bag_dir', metavar='DIR', help='the bag directory')


def run(args: argparse.Namespace) -> int:
    """Repair ``args.bag_dir``, print what was kept (or one error line); return the status."""
    try:
        report = repair(args.bag_dir)
    except RepairError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    except OSError as err:
        print(f'error: {explain(err, args.bag_dir)}', file=sys.stderr)
        return 1
    print(report.summary())
    for topic, count in sorted(report.message_counts.items()):
        print(f'  {topic}: {count}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``p3at bag-repair DIR`` on its own; return the exit status (0 repaired, 1 error)."""
    parser = argparse.ArgumentParser(prog='p3at bag-repair', description=DESCRIPTION)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())

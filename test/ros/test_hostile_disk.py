"""
A bag on a full disk, or at its size limit, is still a valid bag (issue 16, finding 3).

Measured before: on a full disk the recorder exited 1 with a bare ``[Errno 28]`` and left no
metadata.yaml, and ``p3at bag-repair`` failed in place with the same bare line.  The disk here
is real: a tmpfs of a few hundred kilobytes mounted by the test (we run as root), so ENOSPC
comes from the kernel.  :func:`support.disk.small_disk` mounts it.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
import subprocess
import tempfile

from p3at_nmpc.bag.metadata import METADATA_FILE, TopicInfo
from p3at_nmpc.bag.msgdefs import message_definition
from p3at_nmpc.bag.reader import read_bag
from p3at_nmpc.bag.space import BagFullError, RESERVE_FILE
from p3at_nmpc.bag.writer import BagWriter, CHUNK_SIZE
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2
from support.disk import small_disk
from support.processes import run_module
import yaml


def _cloud(size: int, i: int) -> bytes:
    msg = PointCloud2(height=1, width=size // 16, point_step=16, row_step=size)
    msg.header.frame_id = str(i)
    msg.data = bytes(size)
    return serialize_message(msg)


def _fill(writer: BagWriter, size: int) -> tuple[int, BagFullError]:
    """Write clouds of ``size`` bytes until the writer refuses; return how many it took."""
    writer.add_topic(TopicInfo('/cloud', message_definition('sensor_msgs/msg/PointCloud2')))
    for i in range(100_000):
        try:
            writer.write('/cloud', 1_000_000_000 + i, _cloud(size, i))
        except BagFullError as err:
            return i, err
        if i % 10 == 9:
            writer.flush()
    raise AssertionError('the writer never refused')


def _bag_size(bag: Path) -> int:
    return sum(f.stat().st_size for f in bag.iterdir())


def _assert_valid(bag: Path, written: int) -> None:
    """Assert a closed v9 bag of ``written`` clouds, 0..written-1, read independently."""
    assert sorted(os.listdir(bag)) == [f'{bag.name}_0.mcap', METADATA_FILE]  # no reserve left
    info = yaml.safe_load((bag / METADATA_FILE).read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['message_count'] == written
    assert info['relative_file_paths'] == [f'{bag.name}_0.mcap']
    assert [m.header.frame_id for _, m in read_bag(bag)['/cloud']] == [
        str(i) for i in range(written)]


@pytest.mark.parametrize('message', [200, 10_000])
def test_the_size_limit_is_never_passed_and_the_bag_stays_valid(tmp_path, message):
    limit = 300_000
    bag = tmp_path / 'bag'
    writer = BagWriter(bag, max_size=limit)
    written, err = _fill(writer, message)
    writer.close()
    size = _bag_size(bag)
    print(f'\n{message}-byte messages: {written} written, bag {size} bytes of {limit} '
          f'({size / limit:.1%})')
    assert err.errno == errno.EFBIG and 'max_bag_size = 300000 bytes' in str(err)
    # Before a write the writer keeps room for two chunks beyond it and for the close (the
    # summary and the metadata, 16 kB at most with one topic): the bag fills up to that.
    floor = limit - 2 * (CHUNK_SIZE + message) - 4096 - 16 * 1024 - message
    assert floor < size <= limit
    _assert_valid(bag, written)


def test_a_full_disk_still_gives_a_valid_bag_of_everything_written(tmp_path):
    with small_disk(tmp_path / 'disk', 512 * 1024) as disk:
        bag = disk / 'bag'
        writer = BagWriter(bag)
        assert (bag / RESERVE_FILE).stat().st_size > 0  # the room closing needs
        written, err = _fill(writer, 10_000)
        writer.close()
        free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
        print(f'\nfull disk: {written} messages written, bag {_bag_size(bag)} bytes, '
              f'{free} bytes left of {512 * 1024}')
        assert err.errno == errno.ENOSPC and 'no space left on device' in str(err)
        assert written > 30 and free < 0.25 * 512 * 1024
        _assert_valid(bag, written)


def _killed_image(tmp_path: Path, messages: int) -> bytes:
    """Return the MCAP bytes a recorder killed after ``messages`` flushed clouds leaves."""
    writer = BagWriter(tmp_path / 'rec')
    writer.add_topic(TopicInfo('/cloud', message_definition('sensor_msgs/msg/PointCloud2')))
    for i in range(messages):
        writer.write('/cloud', 1_000_000_000 + i, _cloud(10_000, i))
    writer.flush()
    image = (tmp_path / 'rec' / 'rec_0.mcap').read_bytes()
    writer.close()
    return image


def _repair(bag: Path) -> subprocess.CompletedProcess:
    return run_module('p3at_nmpc.bag.repair', str(bag))


def test_repair_on_a_full_disk_says_why_and_what_to_do_in_one_line(tmp_path):
    image = _killed_image(tmp_path, 20)
    with small_disk(tmp_path / 'disk', 3 * len(image)) as disk:
        bag = disk / 'crashed'
        bag.mkdir()
        (bag / 'crashed_0.mcap').write_bytes(image)
        (bag / RESERVE_FILE).write_bytes(bytes(8192))  # as a killed recorder leaves it
        with tempfile.NamedTemporaryFile(dir=disk, delete=False) as filler:
            free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
            filler.write(bytes(free - len(image) // 2))  # room for half a copy
        result = _repair(bag)
        lines = result.stderr.strip().splitlines()
        print('\n' + result.stderr.strip())
        assert result.returncode == 1 and len(lines) == 1 and not result.stdout, result
        assert lines[0].startswith(f'error: cannot repair {bag}: no space left on device:')
        assert f'needs about {len(image)} bytes free' in lines[0]
        assert 'free space on that disk, or copy the bag to a disk with room' in lines[0]
        assert not any(name.startswith('.repair-') for name in os.listdir(bag))
        os.remove(filler.name)  # room again: the same command now repairs it
        result = _repair(bag)
        assert result.returncode == 0, result.stderr
        assert sorted(os.listdir(bag)) == ['crashed_0.mcap', METADATA_FILE]
        assert [m.header.frame_id for _, m in read_bag(bag)['/cloud']] == [
            str(i) for i in range(20)]

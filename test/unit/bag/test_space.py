"""Disk space secured before a bag is written (bag/space.py); the full disk: test_hostile_disk."""

import errno
import os

from p3at_nmpc.bag.space import ALLOCATION_STEP, BagFullError, RESERVE_FILE, SpaceKeeper
import pytest


@pytest.fixture
def bag_file(tmp_path):
    fd = os.open(tmp_path / 'bag_0.mcap', os.O_CREAT | os.O_RDWR, 0o644)
    yield tmp_path, fd
    os.close(fd)


def test_the_reserve_holds_the_room_to_close_until_it_is_released(bag_file):
    bag_dir, fd = bag_file
    keeper = SpaceKeeper(str(bag_dir), fd, closing=4096)
    reserve = bag_dir / RESERVE_FILE
    assert reserve.stat().st_size >= 4096
    keeper.secure(100, 10_000)  # closing needs more now: the reserve grows ahead of it
    assert reserve.stat().st_size >= 10_000
    keeper.release()
    assert not reserve.exists()
    keeper.release()  # twice: nothing to do


def test_room_is_secured_ahead_without_growing_the_file(bag_file):
    bag_dir, fd = bag_file
    keeper = SpaceKeeper(str(bag_dir), fd)
    keeper.secure(1000, 0)
    assert os.fstat(fd).st_size == 0  # the MCAP writer alone decides the file's size
    os.write(fd, b'x' * 1000)
    keeper.trim(1000)
    stat = os.fstat(fd)
    assert stat.st_size == 1000 and stat.st_blocks * 512 < ALLOCATION_STEP


def test_the_size_limit_is_refused_before_anything_is_written(bag_file):
    bag_dir, fd = bag_file
    keeper = SpaceKeeper(str(bag_dir), fd, max_size=50_000, closing=1000)
    keeper.secure(40_000, 1000)
    with pytest.raises(BagFullError) as err:
        keeper.secure(49_500, 1000)
    assert err.value.errno == errno.EFBIG
    assert str(err.value) == 'the bag reached its size limit (max_bag_size = 50000 bytes)'
    keeper.secure(48_000, 1000)  # what was secured stays usable

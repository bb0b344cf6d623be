"""
Disk space for a bag, secured before it is written, so that a full disk still gives a valid bag.

A writer that meets a full disk halfway through a chunk leaves a file it can neither finish
nor trust, and no room for the summary and ``metadata.yaml``.  :class:`SpaceKeeper` avoids
both:

- the MCAP file's blocks are allocated ahead of what is written (``fallocate`` with
  ``FALLOC_FL_KEEP_SIZE``: the blocks are the file's, its size does not change), so the
  disk-full error comes from the allocation, before the MCAP writer's state changes, and a
  write into allocated blocks cannot fail for space;
- a reserve file in the bag directory (:data:`RESERVE_FILE`) holds the bytes that closing the
  bag needs (summary, the ``rosbag2`` metadata record, ``metadata.yaml``); closing deletes it
  first.

Where the filesystem cannot allocate ahead (``EOPNOTSUPP``), its free space is checked with
``statvfs`` instead: the same error, without the guarantee against another writer taking the
space in between.  A size limit (``max_size``) is enforced the same way, so that the bag
never grows beyond it.
"""

from __future__ import annotations

import ctypes
import errno
import os

__all__ = ['ALLOCATION_STEP', 'BagFullError', 'RESERVE_FILE', 'SpaceKeeper']

#: The file in a bag directory that holds the room closing the bag needs while recording.
RESERVE_FILE = '.p3at_reserve'

#: Blocks of the MCAP file are allocated this far ahead of what is written [bytes].
ALLOCATION_STEP = 1 << 20

_KEEP_SIZE = 1  # FALLOC_FL_KEEP_SIZE (linux/falloc.h)
_FULL = (errno.ENOSPC, errno.EDQUOT)
_UNSUPPORTED = (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


class BagFullError(OSError):
    """
    The bag cannot take more: its disk is full or it reached its size limit; one line.

    ``errno`` is ENOSPC or EDQUOT for the disk, EFBIG for the size limit.
    """

    def __str__(self) -> str:
        """Return the reason alone (no ``[Errno N]``)."""
        return str(self.strerror)


def _libc_fallocate():
    try:
        function = ctypes.CDLL(None, use_errno=True).fallocate
    except (AttributeError, OSError):  # not glibc / not Linux
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    function.restype = ctypes.c_int
    return function


_FALLOCATE = _libc_fallocate()


def _fallocate(fd: int, mode: int, offset: int, length: int) -> bool:
    """Call Linux ``fallocate``; return False if the filesystem cannot, raise other errors."""
    if _FALLOCATE is None:
        return False
    if length <= 0 or _FALLOCATE(fd, mode, offset, length) == 0:
        return True
    code = ctypes.get_errno()
    if code in _UNSUPPORTED:
        return False
    raise OSError(code, os.strerror(code))


class SpaceKeeper:
    """
    Secure the room of one bag file (an open binary file) and of closing it.

    :meth:`secure` before each write; :meth:`release` before closing; :meth:`trim` after.
    Raises :class:`BagFullError` when the room is not there, and nothing has been written.
    """

    def __init__(self, bag_dir: str, fd: int, max_size: int = 0, closing: int = 0) -> None:
        """Create the reserve file of ``closing`` bytes (BagFullError if the disk is full)."""
        self.bag_dir = bag_dir
        self.max_size = max_size
        self._fd = fd
        self._allocated = 0      # the MCAP file's blocks are ours up to here
        self._ahead = True       # the filesystem allocates ahead (else statvfs is asked)
        self.reserve_path = os.path.join(bag_dir, RESERVE_FILE)
        self._reserve = os.open(self.reserve_path, os.O_CREAT | os.O_WRONLY | os.O_TRUNC,
                                0o644)
        self._reserved = 0
        self._grow_reserve(closing)

    def _full(self, err: OSError) -> BagFullError:
        return BagFullError(err.errno, f'{os.strerror(err.errno).lower()} for the bag '
                                       f'{self.bag_dir}')

    def secure(self, data_end: int, closing: int) -> None:
        """
        Make sure the MCAP file may grow to ``data_end`` and closing it needs ``closing``.

        Raises :class:`BagFullError` if ``data_end + closing`` is beyond :attr:`max_size`
        (when set) or the disk has not the room; the room already secured stays.
        """
        if self.max_size and data_end + closing > self.max_size:
            raise BagFullError(errno.EFBIG, 'the bag reached its size limit (max_bag_size = '
                                            f'{self.max_size} bytes)')
        if data_end > self._allocated:
            target = data_end + ALLOCATION_STEP
            if self.max_size:
                target = max(data_end, min(target, self.max_size - closing))
            try:
                self._allocate(target)
            except BagFullError:
                self._allocate(data_end)  # what is left may still do for this write
        if closing > self._reserved:
            self._grow_reserve(2 * closing)

    def _allocate(self, target: int) -> None:
        try:
            if self._ahead:
                self._ahead = _fallocate(self._fd, _KEEP_SIZE, self._allocated,
                                         target - self._allocated)
            if not self._ahead:
                stat = os.fstatvfs(self._fd)
                if stat.f_bavail * stat.f_frsize < target - os.fstat(self._fd).st_size:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError as err:
            if err.errno in _FULL:
                raise self._full(err) from None
            raise
        self._allocated = target

    def _grow_reserve(self, size: int) -> None:
        if self._reserve < 0 or size <= self._reserved:
            return
        try:
            os.posix_fallocate(self._reserve, 0, size)
        except OSError as err:
            if err.errno in _FULL:
                raise self._full(err) from None
            if err.errno not in _UNSUPPORTED:
                raise
        self._reserved = size

    def release(self) -> None:
        """Give the reserved room back (delete the reserve file): closing uses it now."""
        if self._reserve >= 0:
            os.close(self._reserve)
            self._reserve = -1
            try:
                os.unlink(self.reserve_path)
            except FileNotFoundError:
                pass

    def trim(self, size: int) -> None:
        """
        Give back the blocks allocated beyond the file's final ``size``.

        Truncating to the size the file has frees them (a hole punched beyond the end of the
        file would not: ext4 clamps the hole to the file's size).
        """
        if self._ahead and self._allocated > size:
            try:
                os.ftruncate(self._fd, max(size, os.fstat(self._fd).st_size))  # never shorter
            except OSError:
                pass  # the blocks stay allocated until the file is deleted: no harm to the bag

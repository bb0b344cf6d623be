"""A small real disk for the tests of a full disk: a tmpfs of a few hundred kilobytes."""

from __future__ import annotations

import contextlib
from pathlib import Path
import subprocess
from typing import Iterator

import pytest

__all__ = ['small_disk']


@contextlib.contextmanager
def small_disk(path: Path, size: int) -> Iterator[Path]:
    """Mount a tmpfs of ``size`` bytes at ``path`` for the block (skip if one cannot)."""
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs',
                              str(path)], capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f'cannot mount a small tmpfs here (needs root and mount(2)): '
                    f'{mounted.stderr.strip()}')
    try:
        yield path
    finally:
        if subprocess.run(['umount', str(path)]).returncode != 0:
            subprocess.run(['umount', '-l', str(path)])

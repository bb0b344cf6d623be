"""The output directory of a command, made (or checked) before any work is done."""

from __future__ import annotations

import os
from pathlib import Path
import tempfile

from ..config import ConfigError

__all__ = ['output_dir']


def output_dir(path: str | os.PathLike) -> Path:
    """
    Make ``path`` a writable directory and return it; ConfigError (one line) if it cannot be.

    A command checks its ``--out`` first, so that a run of minutes does not end in a
    traceback because ``/proc/x`` or a read-only disk cannot take the figures.
    """
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as err:
        raise ConfigError(f'cannot write the output directory {out}: '
                          f'{err.strerror or err}') from None
    return out

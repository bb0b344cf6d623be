"""
Reports of a run: figures in the paper's spirit, ``metrics.json`` and ``metrics.md``.

:func:`report_bag` is ``p3at report BAG_DIR``; :func:`~.figures.write_report` serves a run
of the in-process simulation (``p3at sim``) as well as one rebuilt from a bag
(:func:`~.bag_run.read_run`).
"""

from __future__ import annotations

import os
from typing import Any

from .bag_run import read_run
from .figures import write_report
from ..app.output import output_dir

__all__ = ['read_run', 'write_report', 'report_bag']


def report_bag(bag_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str],
               namespace: str = '', title: str | None = None) -> dict[str, Any]:
    """Write the report of the run recorded in ``bag_dir``; return its metrics dict."""
    recorded = read_run(bag_dir, namespace)
    name = title or os.path.basename(os.path.normpath(bag_dir))
    return write_report(recorded.run, output_dir(out_dir), name, recorded.world,
                        reported=recorded.reported)

"""Run the package's modules as processes from the tests, on this source tree."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

from support.paths import ROOT

__all__ = ['module_env', 'run_module']


def module_env(*first: Path) -> dict[str, str]:
    """Return this environment with ``first`` and the repository at the head of PYTHONPATH."""
    paths = [str(p) for p in (*first, ROOT)] + [os.environ.get('PYTHONPATH', '')]
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in paths if p))


def run_module(*command: str, cwd: Path | None = None,
               timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run ``python -m COMMAND...`` to its end (TimeoutExpired after ``timeout`` seconds)."""
    return subprocess.run([sys.executable, '-m', *command], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=module_env())

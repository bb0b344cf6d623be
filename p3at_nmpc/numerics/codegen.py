"""
Compile-once C code of CasADi Functions, cached by a hash of the generated code.

:func:`compiled` generates C for a Function, compiles it into a shared library in the
user's cache directory (``$XDG_CACHE_HOME/p3at_nmpc``, else ``~/.cache/p3at_nmpc``; the
environment variable ``P3AT_NMPC_CACHE`` overrides both) and loads it with
``casadi.external``.  The file name carries a SHA-256 of everything that determines the
binary: the generated source (which encodes the whole problem), the compiler command and the
CasADi version, so the same problem compiles once per machine and a changed one never
loads a stale library.  Concurrent processes (two nodes starting together) serialise on a
lock file and the library appears atomically.

A cached library is loaded even where no compiler exists.  Where none is cached and no
compiler exists, or compiling or loading fails, the Function itself is returned:
CasADi's virtual machine evaluates the same expression graph, only slower.  The outcome is
reported as :attr:`Compiled.backend` (``'codegen'`` or ``'vm'``) with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
import fcntl
import hashlib
import logging
import os
from pathlib import Path
import shutil
import subprocess
import tempfile

import casadi as ca

__all__ = ['Compiled', 'compiled', 'cache_dir']

_LOG = logging.getLogger(__name__)

#: Optimisation flags: -O2 is portable (no -march=native: a cache may be shared by machines).
CFLAGS = ('-O2', '-fPIC', '-shared')


@dataclass(frozen=True)
class Compiled:
    """A Function ready to call, and how it is evaluated."""

    function: ca.Function
    backend: str  # 'codegen' or 'vm'
    reason: str = ''  # why the VM is used, or the library path


def cache_dir() -> Path:
    """Return the directory of compiled libraries (see the module text)."""
    if os.environ.get('P3AT_NMPC_CACHE'):
        return Path(os.environ['P3AT_NMPC_CACHE'])
    base = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(base) / 'p3at_nmpc'


def compiled(function: ca.Function, libraries: tuple[str, ...] = (),
             compiler: str | None = None, directory: Path | None = None) -> Compiled:
    """
    Return ``function`` compiled to C and cached, or itself (VM) if that is impossible.

    ``libraries`` are linked from CasADi's own directory (``daqp`` for a DAQP QP inside);
    ``compiler`` defaults to ``$CC``, else ``cc``.
    """
    compiler = compiler or os.environ.get('CC') or 'cc'
    casadi_dir = Path(ca.__file__).parent
    flags = list(CFLAGS) + [f'-I{casadi_dir / "include"}', f'-L{casadi_dir}',
                            f'-Wl,-rpath,{casadi_dir}']
    libs = [f'-l{lib}' for lib in libraries] + ['-lm']
    name = function.name()
    with tempfile.TemporaryDirectory(prefix='p3at_nmpc_cg_') as tmp:
        source = Path(tmp) / f'{name}.c'
        try:
            generator = ca.CodeGenerator(source.name, {'with_header': False})
            generator.add(function)
            generator.generate(f'{tmp}/')
            text = source.read_bytes()
        except (RuntimeError, OSError) as err:
            return _vm(function, f'code generation failed: {_first_line(err)}')
        key = hashlib.sha256(text + ' '.join([compiler] + flags + libs).encode() +
                             ca.__version__.encode()).hexdigest()[:16]
        directory = directory or cache_dir()
        library = directory / f'{name}_{key}.so'
        if not library.exists() and shutil.which(compiler) is None:
            return _vm(function, f'no C compiler ({compiler!r} not found)')
        try:
            directory.mkdir(parents=True, exist_ok=True)
            with open(directory / f'{name}_{key}.lock', 'w') as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if not library.exists():
                    _compile(compiler, source, flags, libs, library)
        except (OSError, subprocess.SubprocessError) as err:
            return _vm(function, f'compilation failed: {_first_line(err)}')
    try:
        return Compiled(ca.external(name, str(library)), 'codegen', str(library))
    except RuntimeError as err:
        return _vm(function, f'loading {library} failed: {_first_line(err)}')


def _compile(compiler: str, source: Path, flags: list[str], libs: list[str],
             library: Path) -> None:
    """Compile ``source`` into ``library`` atomically (a temporary name, then a rename)."""
    partial = library.with_suffix(f'.{os.getpid()}.tmp')
    try:
        subprocess.run([compiler, *flags, str(source), '-o', str(partial), *libs], check=True,
                       capture_output=True, timeout=600)
        os.replace(partial, library)
    except subprocess.CalledProcessError as err:
        message = err.stderr.decode(errors='replace').strip().splitlines()
        raise subprocess.SubprocessError(message[0] if message else str(err)) from None
    finally:
        partial.unlink(missing_ok=True)


def _vm(function: ca.Function, reason: str) -> Compiled:
    _LOG.warning('%s: using the CasADi virtual machine (%s)', function.name(), reason)
    return Compiled(function, 'vm', reason)


def _first_line(err: Exception) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__

"""Tests of the compile-once C code cache and its fallback to the CasADi VM."""

from pathlib import Path

import casadi as ca
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.numerics.codegen import cache_dir, compiled


def small_function(scale: float = 2.0) -> ca.Function:
    x = ca.SX.sym('x', 3)
    return ca.Function('p3at_test_small', [x], [scale * ca.sin(x)])


def test_compiles_once_and_reuses_the_library(tmp_path):
    first = compiled(small_function(), directory=tmp_path)
    assert first.backend == 'codegen'
    library = Path(first.reason)
    assert library.parent == tmp_path and library.exists()
    stamp = library.stat().st_mtime_ns
    again = compiled(small_function(), directory=tmp_path)
    assert again.reason == first.reason and library.stat().st_mtime_ns == stamp
    other = compiled(small_function(3.0), directory=tmp_path)  # another problem, another key
    assert other.reason != first.reason
    x = np.array([0.1, -0.4, 2.0])
    np.testing.assert_allclose(np.asarray(first.function(x)).ravel(), 2.0 * np.sin(x))
    np.testing.assert_allclose(np.asarray(other.function(x)).ravel(), 3.0 * np.sin(x))


def test_falls_back_to_the_vm_without_a_compiler(tmp_path):
    result = compiled(small_function(), compiler=str(tmp_path / 'no-such-cc'),
                      directory=tmp_path)
    assert result.backend == 'vm' and 'no C compiler' in result.reason
    x = np.array([0.3, 0.2, 0.1])
    np.testing.assert_allclose(np.asarray(result.function(x)).ravel(), 2.0 * np.sin(x))
    assert not list(tmp_path.glob('*.so'))


def test_falls_back_to_the_vm_when_compilation_fails(tmp_path):
    broken = tmp_path / 'broken-cc'
    broken.write_text('#!/bin/sh\necho "broken-cc: internal error" >&2\nexit 1\n')
    broken.chmod(0o755)
    result = compiled(small_function(), compiler=str(broken), directory=tmp_path)
    assert result.backend == 'vm'
    assert 'compilation failed' in result.reason and 'internal error' in result.reason
    assert not list(tmp_path.glob('*.so')) and not list(tmp_path.glob('*.tmp'))


def test_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv('P3AT_NMPC_CACHE', raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert cache_dir() == tmp_path / 'p3at_nmpc'
    monkeypatch.delenv('XDG_CACHE_HOME')
    assert cache_dir() == Path.home() / '.cache' / 'p3at_nmpc'
    monkeypatch.setenv('P3AT_NMPC_CACHE', str(tmp_path / 'elsewhere'))
    assert cache_dir() == tmp_path / 'elsewhere'


def test_nmpc_runs_on_the_vm_where_no_compiler_exists(monkeypatch, tmp_path):
    monkeypatch.setenv('P3AT_NMPC_CACHE', str(tmp_path))  # nothing cached here
    monkeypatch.setenv('CC', str(tmp_path / 'no-such-cc'))
    shared = SharedConfig()
    fallback = NmpcController.from_shared(NmpcConfig(horizon_steps=8), shared)
    assert fallback.backend == 'vm'
    reference = NmpcController.from_shared(NmpcConfig(horizon_steps=8, codegen=False), shared)
    x = np.array(shared.initial_pose)
    for k in range(5):
        u_fallback, info = fallback.compute(x, 0.1 * k)
        u_reference, _ = reference.compute(x, 0.1 * k)
        assert info.status == 'ok'
        np.testing.assert_allclose(u_fallback, u_reference, atol=1e-12)


def test_controller_compiles_into_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.delenv('P3AT_NMPC_CACHE', raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    controller = NmpcController.from_shared(NmpcConfig(horizon_steps=4, max_obstacles=1),
                                            SharedConfig())
    assert controller.backend == 'codegen'
    assert len(list((tmp_path / 'p3at_nmpc').glob('p3at_nmpc_rti_*.so'))) == 1

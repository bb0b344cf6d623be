"""Fixtures of the system tests: the closed loop as processes (``loop``), the NMPC compiled."""

import pytest
from support.fault_loop import compiled_nmpc, loop  # noqa: F401 (fixtures)
from support.system import warm_codegen_cache


@pytest.fixture(scope='module')
def codegen():
    """Build the shipped NMPC once per module, so that its C code is compiled and cached."""
    warm_codegen_cache({})

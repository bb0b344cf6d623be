"""Fixtures of the system tests: the closed loop as processes (``loop``)."""

from support.fault_loop import compiled_nmpc, loop  # noqa: F401 (fixtures)

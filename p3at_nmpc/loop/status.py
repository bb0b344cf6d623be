"""
What a loop reports, without ROS: a status (level, message, values) and log lines.

The levels are those of ``diagnostic_msgs/DiagnosticStatus`` (OK 0, WARN 1, ERROR 2,
STALE 3), so a node publishes a :class:`Status` as it is.  A loop writes its log lines
through a :class:`Log`: the nodes pass one that forwards to the rclpy logger (with its
throttling), the simulation one that keeps them (:class:`MemoryLog`) or drops them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ['OK', 'WARN', 'ERROR', 'STALE', 'Status', 'Log', 'MemoryLog', 'worst']

OK, WARN, ERROR, STALE = 0, 1, 2, 3


@dataclass
class Status:
    """One node's diagnostic status: level, one-line message, key figures (plain values)."""

    level: int
    message: str
    values: dict[str, Any] = field(default_factory=dict)


def worst(errors: list[str], warnings: list[str], ok: str) -> tuple[int, str]:
    """Return the level and message of lists of errors and warnings ('ok' if both empty)."""
    if errors:
        return ERROR, '; '.join(errors + warnings)
    if warnings:
        return WARN, '; '.join(warnings)
    return OK, ok


class Log(Protocol):
    """Where a loop writes what a node would log; ``every`` throttles a repeated line [s]."""

    def info(self, text: str) -> None:
        """Log an informational line."""

    def warning(self, text: str, every: float = 0.0) -> None:
        """Log a warning, at most once per ``every`` seconds for the same call site."""


class NullLog:
    """A :class:`Log` that drops every line (a loop run without a node)."""

    def info(self, text: str) -> None:
        """Drop an informational line."""

    def warning(self, text: str, every: float = 0.0) -> None:
        """Drop a warning."""


class MemoryLog:
    """A :class:`Log` that keeps every line (unthrottled) as ``(level, text)``."""

    def __init__(self) -> None:
        """Start empty."""
        self.lines: list[tuple[str, str]] = []

    def info(self, text: str) -> None:
        """Keep an informational line."""
        self.lines.append(('info', text))

    def warning(self, text: str, every: float = 0.0) -> None:
        """Keep a warning."""
        self.lines.append(('warning', text))

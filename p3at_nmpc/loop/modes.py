"""
The modes of a switching controller in the diagnostics: the mode, its switches, its time.

A controller that switches between laws (the hybrid of :mod:`p3at_nmpc.control.hybrid`)
names the law of each step in ``ControlInfo.mode``; the control loop gives every step's mode
to a :class:`ModeLog`, whose :meth:`ModeLog.values` join the loop's diagnostics
(docs/design.md, section 4):

- ``mode``: that of the last step;
- ``mode_since_s``: when the loop's clock entered it (the node clock, seconds), so that a bag,
  whose diagnostics come once a second, still places every switch to the sample;
- ``mode_switches`` and ``switches_to_<mode>`` for each mode switched to, since the start;
- ``time_<mode>_s`` for each mode run: its steps times the control period.

A controller without modes (an empty ``mode``) adds nothing.
"""

from __future__ import annotations

from typing import Any

__all__ = ['ModeLog']


class ModeLog:
    """Count the switches and the time of each mode, step by step (module text)."""

    def __init__(self, dt: float) -> None:
        """Credit each step with ``dt`` seconds (the control period)."""
        self.dt = float(dt)
        self.mode = ''
        self.since = 0.0
        self.switches: dict[str, int] = {}
        self.time: dict[str, float] = {}

    def note(self, mode: str, now: float) -> bool:
        """Take the mode of the step at ``now`` ('' for none); True: it switched."""
        if not mode:
            return False
        switched = bool(self.mode) and mode != self.mode
        if switched:
            self.switches[mode] = self.switches.get(mode, 0) + 1
        if switched or not self.mode:
            self.mode, self.since = mode, float(now)
        self.time[mode] = self.time.get(mode, 0.0) + self.dt
        return switched

    @property
    def count(self) -> int:
        """Return the switches since the start."""
        return sum(self.switches.values())

    def values(self) -> dict[str, Any]:
        """Return the diagnostic values of the module text (none before a mode is known)."""
        if not self.mode:
            return {}
        values: dict[str, Any] = {'mode': self.mode, 'mode_since_s': round(self.since, 6),
                                  'mode_switches': self.count}
        values.update({f'switches_to_{m}': n for m, n in sorted(self.switches.items())})
        values.update({f'time_{m}_s': round(s, 3) for m, s in sorted(self.time.items())})
        return values

"""
The MHE's window of samples, kept in the layout of the problem's ``p`` and ``w``.

The window holds up to ``N + 1`` nodes (sample times) in the rows of numpy views into the
parameter vector ``p`` and the iterate ``w`` of :mod:`p3at_nmpc.estimation.mhe_problem`, so
a solve copies two flat arrays and nothing else.  The nodes are right-aligned: the newest is
row ``N``.  While the window is not yet full, the rows in front are padding: zero-length
intervals (``F(x, u, 0) = x``) without measurements, so that the problem of ``N`` intervals
serves as the shorter window of the samples seen so far, with the prior (``x_bar``, ``Pi``)
as the arrival cost of the first of them.

Nodes enter at the end (:meth:`MheWindow.append`), or between two nodes when a sample
arrives out of order (:meth:`MheWindow.split`).  When a full window takes a node, the oldest
leaves through ``marginalise``, which folds it into the arrival cost of the next one.
:meth:`MheWindow.reset` empties the window to one node with a new prior (a restart).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .common import pack_measurement
from .mhe_problem import MheLayout
from ..interfaces import Measurement
from ..model import NU, NX

__all__ = ['MheWindow']

#: ``(w row, prior [x_bar, vec(Pi)], p row) -> next prior`` of the node leaving the window.
Marginalise = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class MheWindow:
    """The nodes of the window: times, measurements, commands, intervals and the iterate."""

    def __init__(self, layout: MheLayout, x0: np.ndarray, sigma0: np.ndarray, t0: float,
                 marginalise: Marginalise) -> None:
        """Start with one node at ``t0`` whose arrival cost is the prior ``(x0, sigma0)``."""
        self.layout = layout
        self._marginalise = marginalise
        n, ny = layout.n_intervals, layout.ny
        self.p = np.zeros(layout.np)
        self.prior = self.p[:NX + NX * NX]
        self.header = self.p[NX + NX * NX:layout.header]
        self.nodes = self.p[layout.header:].reshape(n + 1, layout.node_width)
        self.z = self.nodes[:, :ny]
        self.mask = self.nodes[:, ny:2 * ny]
        self.u_cmd = self.nodes[:, 2 * ny:2 * ny + NU]
        self.dt = self.nodes[:, 2 * ny + NU]
        self.rows = np.zeros((n + 1, NX + NU))  # x_k, u_k (the last u is not in w)
        self.w = self.rows.reshape(-1)[:layout.nw]
        self.t = np.full(n + 1, np.nan)
        self.reset(x0, sigma0, t0)

    def reset(self, x0: np.ndarray, sigma0: np.ndarray, t0: float) -> None:
        """Empty the window to one node at ``t0`` whose arrival cost is ``(x0, sigma0)``."""
        self.prior[:NX] = x0
        self.prior[NX:] = np.asarray(sigma0, dtype=float).reshape(-1)
        self.nodes[:] = 0.0
        self.rows[:] = 0.0
        self.rows[:, :NX] = x0
        self.t[:] = np.nan
        self.t[self.layout.n_intervals] = t0
        self.count = 1
        self._rewrap()

    @property
    def newest(self) -> int:
        """Row of the newest node."""
        return self.layout.n_intervals

    @property
    def oldest(self) -> int:
        """Row of the oldest node (rows in front of it are padding)."""
        return self.layout.n_intervals + 1 - self.count

    @property
    def full(self) -> bool:
        """Whether the window spans ``N`` intervals of samples."""
        return self.count == self.layout.n_intervals + 1

    def find(self, t: float, tolerance: float) -> int | None:
        """Return the row of the node at time ``t`` (within ``tolerance``), or None."""
        rows = np.flatnonzero(np.abs(self.t[self.oldest:] - t) <= tolerance)
        return self.oldest + int(rows[0]) if rows.size else None

    def append(self, t: float, u_cmd: np.ndarray, x: np.ndarray,
               u: np.ndarray | None = None) -> None:
        """
        Add a node at ``t`` reached from the newest under ``u_cmd``, its state guess ``x``.

        ``u`` is the guess of the interval's real control (default: the command).
        """
        last = self.newest
        self.u_cmd[last] = u_cmd
        self.dt[last] = t - self.t[last]
        self.rows[last, NX:] = u_cmd if u is None else u
        self._insert(last + 1, t, x, np.zeros(NU), 0.0)

    def split(self, row: int, t: float, x: np.ndarray) -> int:
        """
        Add a node at ``t`` between ``row - 1`` and ``row``; return its row.

        Both halves of the split interval keep its command.
        """
        before = row - 1
        u_cmd = self.u_cmd[before].copy()
        self.dt[before] = t - self.t[before]
        self._insert(row, t, x, u_cmd, self.t[row] - t)
        return row - 1

    def _insert(self, row: int, t: float, x: np.ndarray, u_cmd: np.ndarray,
                dt: float) -> None:
        """
        Shift rows ``1..row-1`` over row 0 and write the new node into row ``row - 1``.

        Row 0 leaves: padding, or (full window) the oldest node, marginalised first.
        """
        if self.full:
            self.prior[:] = self._marginalise(self.rows[0], self.prior, self.nodes[0])
        else:
            self.count += 1
        new = row - 1
        for array in (self.nodes, self.rows, self.t):
            array[:new] = array[1:row].copy()
        self.t[new] = t
        self.nodes[new] = 0.0
        self.u_cmd[new] = u_cmd
        self.dt[new] = dt
        self.rows[new, :NX] = x
        self.rows[new, NX:] = u_cmd
        self._rewrap()

    def merge(self, row: int, z: Measurement) -> tuple[int, int]:
        """Add the usable elements of ``z`` to node ``row``; return (new elements, skipped)."""
        return pack_measurement(z, self.layout.n_landmarks, self.z[row], self.mask[row])

    def _rewrap(self) -> None:
        """Keep the headings near (-pi, pi]: shift them all by the same multiple of 2 pi."""
        turns = np.round(self.prior[2] / (2.0 * np.pi))
        if turns:
            self.prior[2] -= 2.0 * np.pi * turns
            self.rows[:, 2] -= 2.0 * np.pi * turns

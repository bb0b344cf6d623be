"""
Low-overhead calls of CasADi Functions on preallocated numpy buffers.

A plain ``f(a, b)`` call converts every numpy argument into a CasADi matrix and back, which
costs 15-25 us per call, more than the arithmetic of a small estimator step.  A
:class:`BufferedFunction` binds one contiguous float64 array to each input and output of the
Function once (``Function.buffer()``), so a call costs well under a microsecond: write the
inputs in place, :meth:`~BufferedFunction.run`, read the outputs in place.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ['BufferedFunction', 'FUNCTION_OPTIONS']

#: Options of the Functions evaluated per sample: common subexpressions eliminated (-15 %).
FUNCTION_OPTIONS = {'cse': True}


class BufferedFunction:
    """
    A CasADi Function evaluated in place on numpy arrays.

    ``args[i]`` and ``res[j]`` are flat float64 arrays of the sizes of input ``i`` and output
    ``j`` (column-major for matrices).  They are bound to the Function for its lifetime:
    assign into them with ``[:]``, never rebind them.
    """

    def __init__(self, function: ca.Function) -> None:
        """Bind one buffer to every input and output of ``function``."""
        self.function = function
        self.args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.res = [np.zeros(function.nnz_out(j)) for j in range(function.n_out())]
        self._buffer, self._eval = function.buffer()
        for i, a in enumerate(self.args):
            self._buffer.set_arg(i, memoryview(a))
        for j, r in enumerate(self.res):
            self._buffer.set_res(j, memoryview(r))

    def run(self) -> None:
        """Evaluate the Function on the current inputs; raise RuntimeError if it fails."""
        self._eval()
        if self._buffer.ret() != 0:
            raise RuntimeError(f'CasADi Function {self.function.name()} failed')

"""
Input guards that both controllers apply before computing anything.

A pose or time that is not finite, or lies beyond any workspace or mission, is refused: the
controller answers it with zero velocity and the status ``invalid_input`` instead of letting
numbers that overflow when squared reach the law or the solver.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['MAX_POSITION', 'MAX_TIME', 'valid_input']

#: Positions farther out than this are refused [m].
MAX_POSITION = 1e6

#: Trajectory times beyond this are refused [s] (about 30 years).
MAX_TIME = 1e9


def valid_input(x_hat: np.ndarray, t: float) -> bool:
    """Return whether a pose (3,) and a trajectory time are finite and within range."""
    return (x_hat.shape == (3,) and math.isfinite(t) and abs(t) <= MAX_TIME and
            math.isfinite(x_hat[2]) and abs(x_hat[0]) <= MAX_POSITION and
            abs(x_hat[1]) <= MAX_POSITION)

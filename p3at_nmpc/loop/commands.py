"""
Latency compensation: carry an estimate from its sample time to the control instant.

An estimate on ``odometry/filtered`` is the pose at the sensor sample it fused (its header
stamp), and the controller's timer fires at its own phase, up to one control period later
(plus the transport).  At 0.5 m/s a pose 50 ms old is 2.5 cm behind the robot, and a
controller that takes it for the pose at its tick drives 2.5 cm ahead of the reference.  So
the controller predicts the pose to the tick with the unicycle (1), under the commands it
has itself sent since the sample (zero-order hold, as the plant applies them; known exactly,
unlike the estimate's twist), the same prediction the estimators make.

A prediction is only made over ``[0, horizon]``: an estimate stamped after the tick (clocks
that disagree) or longer ago than the horizon (a stamp from another clock, a replayed bag)
is taken as it is.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque

import numpy as np

from ..model import rk4_np

__all__ = ['CommandHistory']


class CommandHistory:
    """The commands a controller sent over the last ``horizon`` seconds, to predict with."""

    def __init__(self, horizon: float) -> None:
        """Keep the commands of the last ``horizon`` seconds [s]."""
        self.horizon = float(horizon)
        self._times: deque[float] = deque()
        self._commands: deque[np.ndarray] = deque()

    def record(self, t: float, u: np.ndarray) -> None:
        """Note that command ``u = [v, w]`` was sent at time ``t`` [s] (times increase)."""
        if self._times and t < self._times[-1]:  # a clock that went back: start afresh
            self.clear()
        self._times.append(float(t))
        self._commands.append(np.array(u, dtype=float))
        while len(self._times) > 1 and self._times[1] < t - self.horizon:
            self._times.popleft()
            self._commands.popleft()

    def clear(self) -> None:
        """Forget every command (the robot is taken as standing before the next one)."""
        self._times.clear()
        self._commands.clear()

    def predict(self, pose: np.ndarray, t_pose: float, t_now: float) -> np.ndarray:
        """
        Return ``pose`` (at ``t_pose``) carried to ``t_now`` under the commands sent (1).

        Before the first command kept, the robot stands.  Outside ``[0, horizon]`` seconds
        of prediction, ``pose`` is returned as it is.
        """
        pose = np.array(pose, dtype=float)
        span = t_now - t_pose
        if not 0.0 < span <= self.horizon or not self._times:
            return pose
        times = list(self._times)
        i = bisect_right(times, t_pose) - 1
        t = t_pose
        while t < t_now:
            end = min(t_now, times[i + 1]) if i + 1 < len(times) else t_now
            if i >= 0 and end > t:
                pose = rk4_np(pose, self._commands[i], end - t)
            t, i = end, i + 1
        return pose

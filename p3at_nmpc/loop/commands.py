"""
The commands a loop has seen, as the P3-AT applies them: a zero-order hold with a watchdog.

One :class:`CommandHistory` serves both loops:

- the controller loop records what it sends and carries an estimate from its stamp (the
  sensor sample) to the control tick with the unicycle (1) under those commands
  (:meth:`CommandHistory.predict`): latency compensation.  At 0.5 m/s a pose 50 ms old is
  2.5 cm behind the robot, and a controller that took it for the pose at its tick would
  drive 2.5 cm ahead of the reference;
- the estimator loop records the ``cmd_vel`` it hears and predicts a sample with the time
  average of the held commands since the last one (:meth:`CommandHistory.mean`).

A command holds until the next one, but no longer than ``timeout`` seconds: then the robot's
watchdog has stopped it, and the command counts as zero.  A prediction is made only over
``[0, horizon]`` seconds: an estimate stamped after the tick (clocks that disagree) or
longer ago than the horizon (a stamp from another clock) is taken as it is.
"""

from __future__ import annotations

from bisect import bisect_right
import math

import numpy as np

from ..model import rk4_np

__all__ = ['CommandHistory']


class CommandHistory:
    """Commands ``[v, w]`` by time [s], held for at most ``timeout`` seconds each."""

    def __init__(self, timeout: float = math.inf, horizon: float = math.inf) -> None:
        """Hold each command ``timeout`` [s]; predict and keep over ``horizon`` [s]."""
        self.timeout = float(timeout)
        self.horizon = float(horizon)
        self._times: list[float] = []
        self._commands: list[np.ndarray] = []

    def __len__(self) -> int:
        """Return the number of commands kept."""
        return len(self._times)

    def record(self, t: float, u: np.ndarray) -> None:
        """
        Note command ``u = [v, w]`` at time ``t`` [s] (kept in time order).

        Commands older than ``horizon`` before the newest are forgotten, but for the one in
        effect at that time.
        """
        i = bisect_right(self._times, t)
        self._times.insert(i, float(t))
        self._commands.insert(i, np.array(u, dtype=float))
        if math.isfinite(self.horizon):
            self.forget_before(self._times[-1] - self.horizon)

    def forget_before(self, t: float) -> None:
        """Forget the commands that ended before ``t`` (the one in effect at ``t`` stays)."""
        k = max(bisect_right(self._times, t) - 1, 0)
        if k:
            del self._times[:k]
            del self._commands[:k]

    def clear(self) -> None:
        """Forget every command (the robot is taken as standing before the next one)."""
        self._times.clear()
        self._commands.clear()

    def _pieces(self, start: float, stop: float):
        """Yield ``(t0, t1, u)``: the held command over each part of ``[start, stop)``."""
        times = self._times
        i = bisect_right(times, start) - 1
        t = start
        while t < stop:
            end = min(stop, times[i + 1]) if i + 1 < len(times) else stop
            if i >= 0:
                held = min(end, times[i] + self.timeout)
                if held > t:
                    yield t, held, self._commands[i]
            t, i = end, i + 1

    def mean(self, start: float, stop: float) -> np.ndarray:
        """Return the time average of the held command over ``[start, stop)`` (zero: none)."""
        total = np.zeros(2)
        if stop <= start:
            return self.at(start)
        for t0, t1, u in self._pieces(start, stop):
            total += u * (t1 - t0)
        return total / (stop - start)

    def at(self, t: float) -> np.ndarray:
        """Return the command in effect at ``t`` (zero before the first or once timed out)."""
        i = bisect_right(self._times, t) - 1
        if i < 0 or t - self._times[i] > self.timeout:
            return np.zeros(2)
        return self._commands[i].copy()

    def predict(self, pose: np.ndarray, t_pose: float, t_now: float) -> np.ndarray:
        """
        Return ``pose`` (at ``t_pose``) carried to ``t_now`` under the held commands (1).

        Before the first command kept, and after one timed out, the robot stands.  Outside
        ``(0, horizon]`` seconds of prediction, ``pose`` is returned as it is.
        """
        pose = np.array(pose, dtype=float)
        if not 0.0 < t_now - t_pose <= self.horizon or not self._times:
            return pose
        for t0, t1, u in self._pieces(t_pose, t_now):
            pose = rk4_np(pose, u, t1 - t0)
        return pose

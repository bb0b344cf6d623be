"""
The control loop's supervision: the trajectory clock and the tracking-error monitor.

The controller loop (:class:`~p3at_nmpc.loop.control_loop.ControlLoop`) keeps both, in the
nodes and in the simulation alike.

Trajectory clock (:class:`TrajectoryClock`).  The reference is a schedule: ``t`` counts from
the first valid odometry, but only while the loop drives.  While it holds the robot still
for a fault, the clock stands still too, and the reference waits where the robot stopped:

- the loop has no fresh odometry (``odom_timeout``), or its ticks stopped (a frozen
  process: the robot's watchdog has stopped it meanwhile);
- the controller answers with zero velocity and a status other than ``ok``: avoidance
  infeasible, the solver given up after ``max_fallback_steps``, an invalid pose;
- the tracking-error stop below.

When the loop drives again the reference resumes from where it stopped, instead of being
metres ahead, so the controller does not sprint at ``v_max`` to catch up after a sensor
dropout or an estimator restart.  A controller that chooses zero velocity itself (status
``ok``, a stall in front of an obstacle) does not stop the clock: that is tracking, however
badly, and the tracking error says so.  The cost: after a hold, the mission ends later by the
time held.

Tracking error (:class:`TrackingMonitor`).  The distance between the estimate and the nominal
reference (``ControlInfo.reference``, not a detour) at every step.  Above
``tracking_error_warn`` for ``tracking_error_time`` seconds it is a warning.  Above
``tracking_error_stop`` for ``tracking_error_time`` seconds the loop stops: it commands zero
velocity (the controller still runs, so its plan stays current) and the clock stands still. Why
stop: an error that large and lasting means the robot no longer does what the controller's
model predicts (a failing drive, a wheel blocked, a robot held or pushed by someone else's
commands), so the predictions behind the obstacle avoidance are wrong too, and the robot is
where the mission did not plan it to be (Nav2's controller server likewise aborts a goal after
``failure_tolerance`` or a progress checker's ``movement_time_allowance``, and the robot
stops).  The stop holds for ``tracking_error_time`` seconds (ERROR, so a monitor and an
operator see it); then the mission resumes by itself where it safely can: the trajectory clock
is set to the time whose reference lies nearest the robot (within half a period, or a minute of
an open curve), the controller starts afresh from there, and the monitor watches anew.  A fault
that persists stops the robot again (``tracking_stops`` counts them); ``tracking_error_stop`` 0
turns the stop off.  The error counts against the nominal reference, so a detour counts too.
With the defaults, 0.5 m and 1 m for 3 s, passing the shipped obstacle raises nothing (at most
0.33 m with the NMPC, 0.56 m for under 1 s with the DFL), and an obstacle of radius 1 m on the
path the warning but not the stop (above 1 m for 1.4 s with the NMPC, 2 s with the DFL); raise
the bounds for larger obstacles on the path.
"""

from __future__ import annotations

from typing import Any


__all__ = ['TrajectoryClock', 'TrackingMonitor']


class TrajectoryClock:
    """
    Trajectory time: the loop's time since :meth:`start`, less the time held.

    Times are seconds on any monotonic clock (the node clock, the simulation's time).
    """

    def __init__(self) -> None:
        """Not started: :meth:`start` (or the first :meth:`run`) starts it."""
        self.origin: float | None = None
        self.held = 0.0  # total time held so far [s]
        self._held_since: float | None = None

    @property
    def started(self) -> bool:
        """Whether the clock has started."""
        return self.origin is not None

    @property
    def holding(self) -> bool:
        """Whether the clock stands still."""
        return self._held_since is not None

    def start(self, now: float) -> None:
        """Start at ``now`` (t = 0), unless started already."""
        if self.origin is None:
            self.origin = float(now)

    def hold(self, now: float) -> None:
        """Stand still from ``now`` on (nothing before the start, nothing if held already)."""
        if self.origin is not None and self._held_since is None:
            self._held_since = float(now)

    def run(self, now: float) -> float:
        """Run again if held, and return the trajectory time at ``now`` [s]."""
        self.start(now)
        if self._held_since is not None:
            self.held += max(float(now) - self._held_since, 0.0)
            self._held_since = None
        return self.time(now)

    def jump(self, now: float, t: float) -> None:
        """Run on from trajectory time ``t`` at ``now`` (a jump, forwards or back)."""
        self.start(now)
        self._held_since = None
        self.held = float(now) - self.origin - float(t)

    def time(self, now: float) -> float:
        """Return the trajectory time at ``now`` [s] (standing still while held)."""
        if self.origin is None:
            return 0.0
        end = self._held_since if self._held_since is not None else float(now)
        return end - self.origin - self.held


class TrackingMonitor:
    """The tracking-error warning and stop of the module text."""

    def __init__(self, config: Any) -> None:
        """
        Watch with the bounds of ``config`` (replace :attr:`config` to change them).

        ``config`` has ``tracking_error_warn``, ``tracking_error_stop`` and
        ``tracking_error_time`` (a :class:`~.control_loop.ControlLoopConfig`).
        """
        self.config = config
        self.error = 0.0  # the latest tracking error [m]
        self.stopped = False
        self.stops = 0  # stops since the start
        self._now = 0.0
        self._stopped_at = 0.0
        self._above_warn: float | None = None  # since when above each bound [s]
        self._above_stop: float | None = None

    def update(self, error: float, now: float) -> None:
        """Take the tracking error [m] of the step at loop time ``now`` [s]."""
        c = self.config
        self.error = float(error)
        self._now = float(now)
        self._above_warn = _since(self._above_warn, c.tracking_error_warn, error, now)
        self._above_stop = _since(self._above_stop, c.tracking_error_stop, error, now)
        if self.stopped:
            release = c.tracking_error_warn or c.tracking_error_stop
            if not c.tracking_error_stop or error < release:
                self.stopped = False
        elif (self._above_stop is not None and
              now - self._above_stop >= c.tracking_error_time):
            self.stopped = True
            self.stops += 1
            self._stopped_at = self._now

    def resume_due(self) -> bool:
        """Whether the robot has stood stopped for ``tracking_error_time``: time to resume."""
        return self.stopped and self._now - self._stopped_at >= self.config.tracking_error_time

    def resume(self) -> None:
        """Start watching afresh (the reference was moved to the robot)."""
        self.stopped = False
        self._above_warn = self._above_stop = None

    @property
    def warning(self) -> bool:
        """Whether the error has been above ``tracking_error_warn`` for the time."""
        return (self._above_warn is not None and
                self._now - self._above_warn >= self.config.tracking_error_time)

    def describe(self) -> str:
        """Return the state in words for a diagnostic message ('' when nothing to say)."""
        c = self.config
        if self.stopped:
            held = self._now - self._above_stop if self._above_stop is not None else 0.0
            return (f'tracking error {self.error:.2f} m above tracking_error_stop '
                    f'{c.tracking_error_stop:g} m for {held:.1f} s: stopped (stop '
                    f'{self.stops}; it resumes from the nearest point of the reference after '
                    f'{c.tracking_error_time:g} s)')
        if self.warning:
            return (f'tracking error {self.error:.2f} m above tracking_error_warn '
                    f'{c.tracking_error_warn:g} m for {self._now - self._above_warn:.1f} s')
        return ''


def _since(since: float | None, bound: float, error: float, now: float) -> float | None:
    """Return since when ``error`` has been above ``bound`` (None: it is not, or bound 0)."""
    if not bound or not error > bound:
        return None
    return now if since is None else since

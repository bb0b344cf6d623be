"""
One commander: which command the robot obeys (the plant's side; twist_mux's rule).

The robot takes motion commands from ``command.sources``, topics in priority order (default
``cmd_vel`` alone; for example ``[teleop/cmd_vel, cmd_vel]`` lets a joystick override the
controller while it publishes).  A source **has a say** while its last command is younger than
``cmd_vel_timeout``.  At each integration step the first source with a say decides:

- **contested** -- its topic has more than one publisher (counted from the ROS graph: a second
  controller, a forgotten ``ros2 topic pub``, an intruder).  DDS does not tell a subscriber
  which publisher sent a message, so none of the source's commands can be trusted: the robot
  is held still and the status is ERROR, naming the publishers.  It drives again as soon as one
  publisher is left;
- **flooded** -- its commands arrive faster than ``command.max_rate`` (counted from the DDS
  publication sequence numbers, so also those the node never took): refused and held likewise
  for :data:`FLOOD_HOLD` seconds after the last such window, then on probation until one window
  of :data:`RATE_WINDOW` seconds shows a sane rate;
- otherwise its command drives the robot.

A source without a say gives way to the next; no source with a say: the watchdog has stopped
the robot (``watchdog_stops`` counts each time it happens while driving).

A **stale** command -- stamped (TwistStamped) longer than ``cmd_vel_timeout`` before it
arrives: held in a queue, retransmitted after a lossy stretch of a wireless link, delivered
when an outage ends -- is refused as if it had not come (counted in ``cmd_vel_stale``): the
controller that sent it has long since sent others, and the robot is not to catch up on
them.  An unstamped Twist, or a zero stamp (unknown time), is taken as it comes.

The **e-stop** overrides all of it: engaged (``e_stop: true``) it holds the robot until an
``e_stop: false`` releases it, whoever sent either and whether or not the sender is still
there (latched).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from .status import Log
from ..config import ConfigError, param

__all__ = ['CommandConfig', 'CommandMux', 'Selection', 'FLOOD_HOLD', 'RATE_WINDOW']

#: The shortest span a source's message rate is measured over [s].
RATE_WINDOW = 0.2
#: How long a flooded source stays refused after its last window above the rate [s].
FLOOD_HOLD = 1.0


@dataclass(frozen=True)
class CommandConfig:
    """Where the robot takes its commands from (the plant reads these)."""

    sources: tuple[str, ...] = param(
        ('cmd_vel',), 'topics the robot takes Twist commands from, highest priority first: the '
        'first one with a command younger than cmd_vel_timeout drives', name='command.sources',
        runtime=False)
    max_rate: float = param(
        500.0, 'commands arriving faster than this on a source are refused as a flood [Hz]; '
        'the node also takes at most this many per second from each source',
        name='command.max_rate', lo=1.0, hi=1e5, runtime=False)

    def __post_init__(self) -> None:
        """Check that there is a source and that no topic is listed twice."""
        names = [s.strip('/') for s in self.sources]
        if not names or not all(names):
            raise ConfigError("parameter 'command.sources' must name at least one topic, "
                              f'none empty: got {list(self.sources)}')
        if len(set(names)) != len(names):
            raise ConfigError("parameter 'command.sources' lists a topic twice: "
                              f'{list(self.sources)}')


@dataclass(frozen=True)
class Selection:
    """The command in effect: the driving source (None: held or silent) and why."""

    u: np.ndarray
    source: int | None
    reason: str  # '' (a source drives), 'e_stop', 'contested', 'flooded' or 'silent'


class _RateMeter:
    """
    How many messages a topic's publishers send per second, whether the node took them or not.

    Each DDS writer numbers its messages 1, 2, 3, ...; a message continues the writer whose
    last number is the largest below its own (two writers' numbers lie apart, or interleave
    harmlessly for the sum).  Each writer's rate is its advance over the time between its
    messages; every :data:`RATE_WINDOW` seconds (at least) the sum is the topic's rate.
    Without numbers (None: the in-process simulation) it counts the messages.
    """

    def __init__(self) -> None:
        self._start: float | None = None
        self._count = 0
        #: Per writer: (number, time) at the window's start, (number, time) last heard, and
        #: whether it was heard in this window.
        self._writers: list[list[float]] = []

    def add(self, now: float, sequence: int | None) -> float | None:
        """Count one message at ``now`` [s]; return the rate [1/s] when a window closes."""
        if self._start is None:
            self._start = now
        self._count += 1
        if sequence is not None:
            below = [w for w in self._writers if w[2] < sequence]
            if below:
                writer = max(below, key=lambda w: w[2])
                writer[2:] = [sequence, now, True]
            else:  # a new writer (or one that restarted)
                self._writers.append([sequence, now, sequence, now, True])
        span = now - self._start
        if span < RATE_WINDOW:
            return None
        if sequence is None:
            rate = self._count / span
        else:
            rate = sum((n - n0) / (t - t0) for n0, t0, n, t, _ in self._writers if t > t0)
        # The next window starts here; a writer not heard in this one has gone.
        self._writers = [[n, t, n, t, False] for _, _, n, t, heard in self._writers if heard]
        self._start, self._count = now, 0
        return rate


class _Source:
    """One command topic: its last command, its publishers and its message rate."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.command = np.zeros(2)
        self.received: float | None = None  # the last valid command's arrival [s]
        self.heard: float | None = None  # the last message's arrival, valid or not [s]
        self.publishers: tuple[str, ...] = ()
        self.unmatched: tuple[str, ...] = ()
        self.writers = 0
        self.rate = 0.0  # [msgs/s] over the last complete window
        self.flood_until = -math.inf
        self.flood_rate = 0.0
        self.probation = False
        self._meter = _RateMeter()

    def contested(self) -> bool:
        return self.writers > 1

    def live(self, now: float, timeout: float) -> bool:
        """Whether a message came within ``timeout`` (the source has a say)."""
        return self.heard is not None and now - self.heard <= timeout

    def flooded(self, now: float) -> bool:
        return now < self.flood_until or self.probation

    def restart_meter(self) -> None:
        self._meter = _RateMeter()

    def meter(self, now: float, sequence: int | None, max_rate: float) -> bool:
        """Count one message; return True when a window just showed a flood."""
        rate = self._meter.add(now, sequence)
        if rate is None:
            return False
        self.rate = rate
        if rate > max_rate:
            self.flood_until = now + FLOOD_HOLD
            self.flood_rate = rate
            self.probation = True
            return True
        if now >= self.flood_until:
            self.probation = False
        return False


class CommandMux:
    """The sources of the module text, the e-stop, and the command in effect."""

    def __init__(self, config: CommandConfig, timeout: float, log: Log) -> None:
        """Take commands from ``config.sources``; ``timeout`` is ``cmd_vel_timeout`` [s]."""
        self.config = config
        self.timeout = float(timeout)
        self.log = log
        self.sources = [_Source(t) for t in config.sources]
        self.e_stop_engaged = False
        self.e_stops = 0
        self.commands_rejected = 0
        self.commands_refused = 0
        self.commands_stale = 0
        self.watchdog_stops = 0
        self._driving: int | None = None
        self._stopped = True  # no command yet, or the watchdog stopped the robot

    # --- inputs --------------------------------------------------------------------------

    def on_command(self, index: int, u: np.ndarray | None, now: float, reason: str = '',
                   sequence: int | None = None, stamp: float | None = None) -> bool:
        """
        Take a message of source ``index`` arriving at ``now`` [s]; False if it is stale.

        ``u`` None is one that could not be read (``reason`` says why): counted, and the
        source's command becomes zero.  ``sequence`` is the message's DDS publication
        sequence number (None where there is none: the in-process simulation).  ``stamp``
        is its header stamp [s] (None: unstamped); a stale one is refused (module text).
        """
        source = self.sources[index]
        if source.meter(now, sequence, self.config.max_rate):
            self.log.warning(f'{source.topic} flooded: {source.rate:,.0f} messages/s '
                             f'(command.max_rate {self.config.max_rate:g} Hz): refusing it',
                             every=5.0)
        if stamp is not None and now - stamp > self.timeout:
            self.commands_stale += 1
            self.log.warning(f'refused a {source.topic} stamped {now - stamp:.2f} s ago '
                             f'(cmd_vel_timeout {self.timeout:g} s; {self.commands_stale} so '
                             'far): it is stale', every=1.0)
            return False
        source.heard = float(now)
        if self.e_stop_engaged or source.contested() or source.flooded(now):
            self.commands_refused += 1
        if u is None:
            self.commands_rejected += 1
            source.command = np.zeros(2)
            self.log.warning(f'rejected {source.topic} ({self.commands_rejected} so far): '
                             f'{reason}; stopping', every=1.0)
            return True
        source.command = np.asarray(u, dtype=float)
        source.received = float(now)
        return True

    def set_publishers(self, index: int, names: Sequence[str], writers: int | None = None,
                       unmatched: Sequence[str] = ()) -> None:
        """
        Give source ``index``'s publishers from the graph.

        ``names`` are the nodes whose publishers reach the robot, ``writers`` the number DDS
        has matched (the graph may not name them all yet), ``unmatched`` one line per
        publisher that cannot reach it (wrong type or QoS: its commands are lost).
        """
        source = self.sources[index]
        source.publishers = tuple(sorted(names))
        count = max(len(names), writers or 0)
        if count > 1 and not source.contested():
            self.log.warning(f'{source.topic} has {count} publishers '
                             f'({self._named(source)}): holding the robot while they last')
        elif count <= 1 and source.contested():
            self.log.info(f'{source.topic} has one publisher again')
        source.writers = count
        if tuple(unmatched) != source.unmatched and unmatched:
            self.log.warning(f'on {source.topic}: {"; ".join(unmatched)}: those commands '
                             'never reach the robot')
        source.unmatched = tuple(unmatched)

    def e_stop(self, engaged: bool, now: float) -> None:
        """Engage (latched) or release the e-stop at ``now`` [s]."""
        if engaged and not self.e_stop_engaged:
            self.e_stops += 1
            self.log.warning('e_stop engaged: the robot is held until e_stop is released')
        elif not engaged and self.e_stop_engaged:
            self.log.info('e_stop released')
        self.e_stop_engaged = bool(engaged)

    # --- the command in effect -----------------------------------------------------------

    def select(self, now: float) -> Selection:
        """Return the command in effect at ``now`` [s] (see the module text)."""
        selection = self._select(now)
        if selection.source is not None:
            if selection.source != self._driving and len(self.sources) > 1:
                self.log.info(f'{self.sources[selection.source].topic} drives the robot')
            self._driving, self._stopped = selection.source, False
        elif selection.reason == 'silent':
            if not self._stopped and self._driving is not None:
                self.watchdog_stops += 1
                source = self.sources[self._driving]
                age = now - source.received if source.received is not None else math.inf
                self.log.warning(f'no valid cmd_vel for {age:.2f} s (cmd_vel_timeout '
                                 f'{self.timeout:g} s): stopping the robot')
            self._driving, self._stopped = None, True
        else:
            self._driving = None
        return selection

    def _select(self, now: float) -> Selection:
        zero = np.zeros(2)
        if self.e_stop_engaged:
            return Selection(zero, None, 'e_stop')
        for i, source in enumerate(self.sources):
            if not source.live(now, self.timeout):
                continue
            if source.contested():
                return Selection(zero, None, 'contested')
            if source.flooded(now):
                return Selection(zero, None, 'flooded')
            if source.received is not None and now - source.received <= self.timeout:
                return Selection(source.command, i, '')
            return Selection(zero, None, 'silent')  # only unreadable messages lately
        return Selection(zero, None, 'silent')

    def command_of(self, index: int) -> np.ndarray:
        """Return source ``index``'s last command (zero after one that could not be read)."""
        return self.sources[index].command

    @property
    def stopped(self) -> bool:
        """Whether the watchdog has stopped the robot (no source with a say)."""
        return self._stopped

    def flooded(self, index: int, now: float) -> bool:
        """Whether source ``index`` is refused as a flood at ``now`` (its node may shed it)."""
        return now < self.sources[index].flood_until

    def listening_again(self, index: int) -> None:
        """
        Note that source ``index``'s node subscribed it again after shedding it.

        What was sent meanwhile is not a rate: the measurement starts afresh (the source
        stays on probation until a window shows a sane rate).
        """
        self.sources[index].restart_meter()

    # --- what the plant reports ----------------------------------------------------------

    def assess(self, now: float) -> tuple[list[str], list[str], dict[str, object]]:
        """Return the errors, the warnings and the values of the plant's status."""
        errors: list[str] = []
        warnings: list[str] = []
        if self.e_stop_engaged:
            warnings.append('e_stop engaged: holding the robot until it is released')
        for source in self.sources:
            if source.contested():
                text = (f'{source.topic} has {source.writers} publishers '
                        f'({self._named(source)}): their commands cannot be told apart')
                if source.live(now, self.timeout):
                    errors.append(text + '; holding the robot')
                else:
                    warnings.append(text + ' (none is publishing)')
            if source.unmatched:
                warnings.append(f'on {source.topic}: {"; ".join(source.unmatched)}: never '
                                'reaches the robot')
            if now < source.flood_until or (source.probation
                                            and source.live(now, self.timeout)):
                by = f' by {self._named(source)}' if source.writers else ''
                errors.append(f'{source.topic} flooded{by} at {source.flood_rate:,.0f} '
                              f'messages/s (command.max_rate {self.config.max_rate:g} Hz): '
                              'refused')
        driving = self._driving
        values: dict[str, object] = {
            'command_source': self.sources[driving].topic if driving is not None else 'none',
            'e_stop': self.e_stop_engaged, 'e_stops': self.e_stops,
            'commands_refused': self.commands_refused, 'cmd_vel_stale': self.commands_stale}
        for source in self.sources:
            values[f'{source.topic}.publishers'] = source.writers
            values[f'{source.topic}.rate_hz'] = round(source.rate, 1)
        return errors, warnings, values

    @staticmethod
    def _named(source: _Source) -> str:
        names = ', '.join(source.publishers)
        unnamed = source.writers - len(source.publishers)
        if unnamed > 0:
            names += (', ' if names else '') + f'{unnamed} not yet named'
        return names

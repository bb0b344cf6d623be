"""
The estimator's loop: everything between received sensor messages and a published estimate.

``ekf_node`` and ``mhe_node`` (:mod:`p3at_nmpc.ros.estimator_node`) and the in-process
:class:`~p3at_nmpc.loop.simulation.Simulation` run the same :class:`EstimatorLoop` around
the same estimator object.  A node converts messages and calls:

- :meth:`EstimatorLoop.on_command` with each ``cmd_vel``;
- :meth:`EstimatorLoop.on_heading` / :meth:`EstimatorLoop.on_landmarks` with the parsed
  ``sensors/heading`` and ``sensors/landmarks`` (:meth:`EstimatorLoop.reject` for a
  malformed one), and :meth:`EstimatorLoop.poll` every ``pair_timeout / 2``;

each returns the :class:`Estimate` messages to publish on ``odometry/filtered``.  Times are
integer nanoseconds on one clock (the node clock, the simulation's); the estimator itself
sees seconds since the first sample, so no precision is lost to float seconds since 1970.

Samples.  The plant stamps the heading and the landmarks of one sample alike.  The two are
paired by stamp and fused as one measurement; one that waits longer than ``pair_timeout``
for its partner is fused alone (the partner, if it comes, is fused on its own: the EKF
fuses it at the same time, the MHE places it by its stamp).  A sample newer than the
estimate is first predicted to, under the time average of the zero-order-held commands in
between (a command older than ``cmd_vel_timeout`` counts as a stop, as the P3-AT's watchdog
does; :class:`.commands.CommandHistory`); a sample older than the estimate is handed to the
estimator, which places it (MHE) or drops and counts it (EKF, and the MHE beyond its
window).  A sample that carries nothing usable (no finite heading, no usable landmark) is
not an update: nothing is predicted, nothing published.

An estimate is published after every processed sample once the estimator is localised (a
sample has fixed the pose or confirmed the prior: a heading-only first sample leaves the
position at the prior, which a controller must not act on), stamped with the time of the
newest sample used, with the pose covariance (x, y, yaw) and, as twist, the command in
effect.  A malformed message (a stamp unset, or more than ``max_stamp_ahead`` ahead of the
loop's clock; what :mod:`p3at_nmpc.ros.conversions` refuses) is rejected and counted; the
estimate is untouched by it, and its partner is fused alone.  A non-finite ``cmd_vel`` is
counted too, and taken as a stop, as the plant takes it.

The estimator checks every sample itself (:mod:`p3at_nmpc.estimation.consistency`): a
heading or landmark beyond its innovation gate is not fused and counts in
``messages_rejected`` (its sample, once) and ``elements_gated``; a prior or an estimate
grossly inconsistent with a sample is replaced by the pose that sample fixes, which is
logged and counted in ``reinitialisations``.  A warning of the estimator (the MHE's possible
actuator fault) is reported as WARN, held until the next publication of the status so that
a short episode is not missed.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any

import numpy as np

from .command_mux import CommandConfig, CommandMux
from .commands import CommandHistory
from .status import Log, NullLog, OK, Status, WARN
from ..config import param, SharedConfig
from ..interfaces import Measurement

__all__ = ['EstimatorLoopConfig', 'EstimatorLoop', 'Estimate']

NS = 1_000_000_000
_STALE = 1.0  # [s] without a sample: the status warns


@dataclass(frozen=True)
class EstimatorLoopConfig:
    """How ``ekf_node`` and ``mhe_node`` handle their messages (the same in both)."""

    pair_timeout: float = param(
        0.05, 'the heading and the landmarks of one stamp are fused together; one waits at '
        'most this long for the other [s] (0: fuse every message at once)', lo=0.0, hi=1.0,
        runtime=False)
    cmd_vel_timeout: float = param(
        0.5, 'a command older than this counts as a stop, as the P3-AT watchdog does [s] '
        "(set it to the plant's cmd_vel_timeout)", lo=0.0, lo_open=True, hi=60.0)
    max_message_bytes: int = param(
        65536, 'a sensors/landmarks message longer than this is refused unread [bytes] (the '
        'default holds 2,700 landmarks)', lo=1024, hi=1 << 30)
    max_stamp_ahead: float = param(
        1.0, "a sample stamped more than this ahead of the node's clock is refused: fused, it "
        'would make every later, rightly stamped sample too old to use [s]', lo=0.0,
        lo_open=True, hi=1e6)


@dataclass
class Estimate:
    """One ``odometry/filtered`` message: the pose at ``stamp`` [ns], and the command then."""

    stamp: int
    pose: np.ndarray  # [x, y, theta]
    covariance: np.ndarray  # (3, 3)
    v: float
    w: float


@dataclass
class _Sample:
    """The well-formed messages of one stamp received so far (None: not yet)."""

    received: int  # [ns] loop time of the first part
    heading: float | None = None
    landmarks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    parts: int = 0

    @property
    def usable(self) -> bool:
        """Whether the sample carries anything to fuse."""
        return self.heading is not None or (self.landmarks is not None and
                                            len(self.landmarks[0]) > 0)


class EstimatorLoop:
    """An estimator behind the loop of the module text."""

    def __init__(self, estimator: Any, shared: SharedConfig, config: EstimatorLoopConfig,
                 log: Log | None = None, commands: CommandConfig = CommandConfig()) -> None:
        """Run ``estimator`` (built for ``shared``) with the loop's ``config``."""
        self.estimator = estimator
        self.shared = shared
        self.config = config
        self.log = log or NullLog()
        self._samples: dict[int, _Sample] = {}
        self.mux = CommandMux(commands, config.cmd_vel_timeout, self.log)
        self.commands = CommandHistory(timeout=config.cmd_vel_timeout)
        self._origin: int | None = None  # the first sample's stamp: the estimator's t = 0
        self._latest: int | None = None  # stamp of the estimate
        self._now = 0
        self.messages_rejected = 0
        self._rejected: tuple[int, str] | None = None  # since the last status: count, last
        self.points_skipped = 0
        self._reinitialisations = 0
        self._gated = 0
        self._warning = ''  # the estimator's latest warning, held until published
        self.update_time = 0.0
        self.update_time_max = 0.0

    def configure(self, shared: SharedConfig, config: EstimatorLoopConfig) -> None:
        """Take runtime changes: the shared noise and landmarks, the loop's timeouts."""
        self.shared = shared
        self.config = config
        self.commands.timeout = self.mux.timeout = config.cmd_vel_timeout

    def _seconds(self, ns: int) -> float:
        """Return a sample's stamp ``ns`` as the estimator's time: seconds since the first."""
        return (ns - self._origin) / NS

    # --- inputs ------------------------------------------------------------------------

    def on_command(self, u: np.ndarray | None, stamp: int | None, now: int, source: int = 0,
                   sequence: int | None = None) -> None:
        """
        Take a command of ``source`` heard at ``now`` [ns]; record the command in effect.

        ``stamp`` is its header stamp (TwistStamped; None or 0: use ``now``); ``u`` None
        stands for a command that could not be read: it counts, and as a stop.  The command
        recorded is the one the robot obeys (:class:`~.command_mux.CommandMux`, as the plant
        decides), clipped to (15) as the plant clips it; a stale one (stamped longer ago than
        ``cmd_vel_timeout``) the robot refuses, and so does the estimator.
        """
        self._now = now
        if self.mux.on_command(source, u, now / NS, 'could not be read', sequence,
                               stamp / NS if stamp else None):
            self._record(stamp or now)

    def commands_changed(self, now: int) -> None:
        """Record the command in effect at ``now`` [ns] once its sources changed."""
        self._now = max(self._now, now)
        self._record(now)

    def _record(self, at: int) -> None:
        u = self.mux.select(self._now / NS).u
        s = self.shared
        u = np.clip(np.asarray(u, dtype=float), [s.v_min, -s.w_max], [s.v_max, s.w_max])
        self.commands.record(at / NS, u)

    def reject(self, topic: str, reason: str) -> None:
        """Count a message of ``topic`` that could not be read (the status names the last)."""
        self.messages_rejected += 1
        count = self._rejected[0] + 1 if self._rejected else 1
        self._rejected = (count, f'{topic}: {reason}')
        self.log.warning(f'rejected a {topic} message ({self.messages_rejected} so far): '
                         f'{reason}', every=5.0)

    def on_heading(self, stamp: int, heading: float, now: int) -> list[Estimate]:
        """File a heading sample stamped ``stamp`` [ns]; return what to publish."""
        if not self._stamp_ok('sensors/heading', stamp, now):
            return []
        return self._receive(stamp, now, heading=heading)

    def on_landmarks(self, stamp: int, landmarks: tuple[np.ndarray, np.ndarray, np.ndarray],
                     skipped: int, now: int) -> list[Estimate]:
        """File landmark ids, ranges and bearings (``skipped`` unusable points dropped)."""
        if not self._stamp_ok('sensors/landmarks', stamp, now):
            return []
        self.points_skipped += skipped
        return self._receive(stamp, now, landmarks=landmarks)

    def poll(self, now: int) -> list[Estimate]:
        """Fuse the samples whose partner has not come within ``pair_timeout``."""
        self._now = now
        late = now - int(self.config.pair_timeout * NS)
        out: list[Estimate] = []
        for stamp in sorted(s for s, sample in self._samples.items() if sample.received <= late):
            out += self._fuse(stamp, self._samples.pop(stamp))
        return out

    def _stamp_ok(self, topic: str, stamp: int, now: int) -> bool:
        """Refuse (and count) an unset stamp or one too far ahead of the loop's clock."""
        self._now = now
        if stamp == 0:
            self.reject(topic, 'header.stamp is not set')
            return False
        ahead = self.config.max_stamp_ahead
        if now > 0 and stamp - now > ahead * NS:
            self.reject(topic, f'stamped {(stamp - now) / NS:.6g} s ahead of the clock '
                               f'(max_stamp_ahead {ahead:g} s)')
            return False
        return True

    def _receive(self, stamp: int, now: int, **part: Any) -> list[Estimate]:
        """File one part of the sample stamped ``stamp``; fuse it when it is complete."""
        sample = self._samples.setdefault(stamp, _Sample(received=now))
        for key, value in part.items():
            setattr(sample, key, value)
        sample.parts += 1
        if sample.parts < 2 and self.config.pair_timeout > 0.0:
            return []
        out: list[Estimate] = []
        for earlier in sorted(s for s in self._samples if s <= stamp):
            out += self._fuse(earlier, self._samples.pop(earlier))
        return out

    def _fuse(self, ns: int, sample: _Sample) -> list[Estimate]:
        """Predict to the sample (if newer), correct with it; the estimate to publish."""
        if not sample.usable:
            return []
        start = time.perf_counter()
        est = self.estimator
        if self._latest is None:
            self._origin = self._latest = ns
        if ns > self._latest:
            u = self.commands.mean(self._latest / NS, ns / NS)
            est.predict(u, (ns - self._latest) / NS)
            self._latest = ns
        dropped = est.stats.measurements_dropped
        heading = float('nan') if sample.heading is None else sample.heading
        if sample.landmarks is None:
            z = Measurement(t=self._seconds(ns), heading=heading)
        else:
            ids, ranges, bearings = sample.landmarks
            z = Measurement(t=self._seconds(ns), heading=heading, landmark_ids=ids,
                            ranges=ranges, bearings=bearings)
        est.correct(z)
        self.update_time = time.perf_counter() - start
        self.update_time_max = max(self.update_time_max, self.update_time)
        self.commands.forget_before(self._latest / NS)
        self._report(est)
        if est.stats.measurements_dropped != dropped or not est.localised:
            return []
        x, cov = est.estimate()
        v, w = self.commands.at(self._latest / NS)
        return [Estimate(self._latest, x, cov, float(v), float(w))]

    def _report(self, est: Any) -> None:
        """Log what the estimator's checks did with the sample; hold its warning."""
        stats = est.stats
        if stats.reinitialisations != self._reinitialisations:
            self._reinitialisations = stats.reinitialisations
            self.log.warning(est.consistency.last_event)
        if stats.measurements_gated != self._gated:
            self._gated = stats.measurements_gated
            self.log.warning(f'refused {stats.elements_gated} headings / landmarks so far: '
                             'beyond the innovation gate', every=5.0)
        warning = est.warning
        if warning and warning != self._warning:
            self.log.warning(warning, every=5.0)
        self._warning = warning or self._warning

    # --- status ------------------------------------------------------------------------

    def published(self) -> None:
        """Note that the status went out: forget a warning that has been published."""
        self._warning = self.estimator.warning
        self._rejected = None

    def status(self) -> Status:
        """Return the diagnostic status: docs/design.md section 4 keys, then the counters."""
        est = self.estimator
        stats = est.stats
        level, message = OK, 'running'
        if self._latest is None:
            level, message = WARN, 'waiting for sensors/heading and sensors/landmarks'
        elif self._now - self._latest > _STALE * NS:
            level, message = WARN, f'no sensor sample for more than {_STALE:g} s'
        elif not est.localised:
            level, message = WARN, ('not publishing: waiting for a sample that fixes the pose '
                                    '(the heading and a landmark, or two landmarks)')
        elif self._warning or est.warning:
            level, message = WARN, self._warning or est.warning
        if self._rejected is not None:
            count, last = self._rejected
            text = f'rejected {count} messages since the last status (the last: {last})'
            message = text if level == OK else f'{message}; {text}'
            level = max(level, WARN)
        return Status(level, message, {
            'update_time_ms': round(self.update_time * 1e3, 4),
            'update_time_ms_max': round(self.update_time_max * 1e3, 4),
            'measurements_used': stats.measurements_used,
            'messages_rejected': (self.messages_rejected + stats.measurements_dropped
                                  + stats.measurements_gated),
            'messages_malformed': self.messages_rejected,
            'measurements_dropped': stats.measurements_dropped,
            'elements_skipped': stats.elements_skipped + self.points_skipped,
            'elements_gated': stats.elements_gated,
            'reinitialisations': stats.reinitialisations,
            **est.diagnostics()})

"""
One robot across two hosts (:class:`~support.netns.TwoHosts`), faults on the link between.

The robot's namespace runs ``p3at launch --only plant`` and a second recorder,
``robot_recorder``, which keeps what the robot itself saw -- its ground truth whole through an
outage, and each ``cmd_vel`` as it arrived (receive time beside the command's stamp); the base
station's runs ``p3at launch --only estimator,controller,recorder`` (EKF + NMPC), whose bag is
the run's record as any operator would have it.  Commands are stamped (``cmd_vel_stamped``),
as they should be over a wireless link, so that the plant can refuse a stale one.

:func:`run_across` starts both, waits until the base reports every node up, applies the
:class:`Fault` list at its times, and stops everything in order once the base's run is over.
Times are the wall clock (``time.time()``), the clock of the nodes' stamps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import functools
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Callable

import numpy as np
from p3at_nmpc.bag.reader import read_bag
from p3at_nmpc.evaluation.metrics import compute_metrics, Metrics
from p3at_nmpc.report.bag_run import BagRun, read_run
from support.netns import TwoHosts

__all__ = ['Fault', 'Arrivals', 'CrossHostRun', 'run_across', 'ROBOT_RECORDER']

#: The robot-side recorder's node name (the base's is ``p3at_recorder``).
ROBOT_RECORDER = 'robot_recorder'
#: What the robot-side recorder keeps.
ROBOT_TOPICS = ('/cmd_vel', '/ground_truth/odom', '/diagnostics')
#: Seconds the base may take until every node reports (the NMPC's C code is cached).
STARTUP_TIMEOUT = 120.0
#: Seconds a launch or a recorder may take to stop after SIGINT.
STOP_TIMEOUT = 60.0


@dataclass(frozen=True)
class Fault:
    """``apply(hosts)`` at ``at`` seconds after every node of the base is up; ``name`` it."""

    at: float
    name: str
    apply: Callable[[TwoHosts], None]


@dataclass
class Arrivals:
    """The ``cmd_vel`` messages that reached the robot: receive time, stamp, v [s, s, m/s]."""

    received: np.ndarray
    stamp: np.ndarray
    v: np.ndarray

    @property
    def age(self) -> np.ndarray:
        """Return each command's age when it arrived [s]."""
        return self.received - self.stamp


@dataclass
class CrossHostRun:
    """What one run left: both bags, when each fault was applied (wall clock)."""

    out: Path
    up: float  # when the base reported every node up
    applied: dict[str, float] = field(default_factory=dict)
    uplink_kbit: float = math.nan  # what the robot sent over the link, while the base ran
    downlink_kbit: float = math.nan  # what the base sent

    @property
    def base_bag(self) -> Path:
        """Return the base station's bag (the run's record)."""
        return self.out / 'base' / 'bag'

    @property
    def robot_bag(self) -> Path:
        """Return the robot-side bag (ground truth, commands as they arrived)."""
        return self.out / 'robot_bag'

    @functools.cached_property
    def base(self) -> tuple[BagRun, Metrics]:
        """Return the base's bag read back as a run, and its metrics."""
        bag = read_run(self.base_bag)
        return bag, compute_metrics(bag.run, bag.world)

    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the robot's ground truth as the robot side recorded it, whole through faults.

        Stamps [s] (wall clock), true speed [m/s], true position (K, 2) [m].
        """
        messages = read_bag(self.robot_bag, ['/ground_truth/odom'])['/ground_truth/odom']
        stamps = np.array([_seconds(m.header.stamp) for _, m in messages])
        return (stamps, np.array([m.twist.twist.linear.x for _, m in messages]),
                np.array([[m.pose.pose.position.x, m.pose.pose.position.y]
                          for _, m in messages]))

    def arrivals(self) -> Arrivals:
        """Return the commands the robot received (robot side)."""
        messages = read_bag(self.robot_bag, ['/cmd_vel'])['/cmd_vel']
        return Arrivals(np.array([t * 1e-9 for t, _ in messages]),
                        np.array([_seconds(m.header.stamp) for _, m in messages]),
                        np.array([m.twist.linear.x for _, m in messages]))

    def plant_status(self, until: float) -> dict[str, str]:
        """Return the plant's last diagnostics received by ``until`` (robot side, wall clock)."""
        messages = read_bag(self.robot_bag, ['/diagnostics'])['/diagnostics']
        statuses = [{kv.key: kv.value for kv in status.values}
                    for t, array in messages if t * 1e-9 <= until
                    for status in array.status if status.name == 'p3at_plant']
        assert statuses, f'no plant diagnostics in {self.robot_bag} before {until}'
        return statuses[-1]


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _launch(out: Path, *options: str) -> list[str]:
    return [sys.executable, '-m', 'p3at_nmpc.app.cli', 'launch', '--out', str(out),
            '--set', 'cmd_vel_stamped=true', *options]


def _stop(processes: list[subprocess.Popen]) -> None:
    """SIGINT to all at once, then wait for each; SIGKILL what does not stop."""
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    for process in processes:
        try:
            process.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def run_across(hosts: TwoHosts, out: Path, duration: float, faults: list[Fault] = (),
               ) -> CrossHostRun:
    """
    Run the robot across ``hosts`` for ``duration`` seconds once the base is up; see the module.

    Every fault is cleared before the robot side is stopped, so that its plant hears the
    controller's last zero and the recorders their last messages.
    """
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    out.mkdir(parents=True, exist_ok=True)
    base_log = out / 'base.out'
    robot = [hosts.popen(hosts.robot, _launch(out / 'robot', '--only', 'plant', '--duration',
                                              '3600'), env, out / 'robot.out'),
             hosts.popen(hosts.robot, [sys.executable, '-m', 'p3at_nmpc.ros.recorder_node',
                                       '--ros-args', '-r', f'__node:={ROBOT_RECORDER}',
                                       '-p', f'output:={out / "robot_bag"}',
                                       '-p', f'topics:=[{", ".join(ROBOT_TOPICS)}]'],
                         env, out / 'robot_recorder.out')]
    base = hosts.popen(hosts.base, _launch(out / 'base', '--only',
                                           'estimator,controller,recorder', '--estimator',
                                           'ekf', '--no-report', '--duration', f'{duration:g}'),
                       env, base_log)
    try:
        start = time.monotonic()
        while 'every node is up' not in base_log.read_text(errors='replace'):
            assert base.poll() is None, f'the base stopped at start:\n{_tails(out)}'
            assert time.monotonic() - start < STARTUP_TIMEOUT, f'no start:\n{_tails(out)}'
            time.sleep(0.05)
        run = CrossHostRun(out, time.time())
        sent = [hosts.sent_bytes(hosts.robot), hosts.sent_bytes(hosts.base)]
        for fault in sorted(faults, key=lambda f: f.at):
            time.sleep(max(0.0, run.up + fault.at - time.time()))
            fault.apply(hosts)
            run.applied[fault.name] = time.time()
        time.sleep(max(0.0, run.up + duration - time.time()))
        seconds = time.time() - run.up
        run.uplink_kbit, run.downlink_kbit = (
            8e-3 * (hosts.sent_bytes(host) - before) / seconds
            for host, before in zip((hosts.robot, hosts.base), sent))
        base.wait(STOP_TIMEOUT)
    finally:
        hosts.lose(0.0)
        hosts.cap(None)
        hosts.link(True)
        _stop([base])  # the controller's last zero reaches the plant, the base records it
        _stop(robot)
    assert base.returncode == 0, f'the base exited with {base.returncode}:\n{_tails(out)}'
    assert [p.returncode for p in robot] == [130, 0], _tails(out)
    return run


def _tails(out: Path, last: int = 1500) -> str:
    """Return the end of every output and node log of a run."""
    logs = sorted(out.glob('*.out')) + sorted(out.glob('*/logs/*.log'))
    return '\n'.join(f'--- {p.relative_to(out)}:\n{p.read_text(errors="replace")[-last:]}'
                     for p in logs)

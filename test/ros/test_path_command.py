"""``p3at path send`` over real DDS: latched and volatile readers, an empty path, refusals."""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time

from nav_msgs.msg import Path as PathMsg
import numpy as np
from p3at_nmpc.ros.conversions import poses_from_path, stamp_to_seconds
from p3at_nmpc.ros.qos import LATCHED, LATEST
import pytest
from support.rosprobe import Probe

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Starting Python, rclpy and DDS discovery on the loaded 2-core machine [s].
STARTUP = 15.0


class Readers:
    """A transient-local and a volatile reader of one topic, each with its own list."""

    def __init__(self, probe: Probe, topic: str) -> None:
        self.probe = probe
        self.latched: list[PathMsg] = []
        self.volatile: list[PathMsg] = []
        self._subs = [probe.node.create_subscription(PathMsg, topic, self.latched.append,
                                                     LATCHED),
                      probe.node.create_subscription(PathMsg, topic, self.volatile.append,
                                                     LATEST)]

    def close(self) -> None:
        for sub in self._subs:
            self.probe.node.destroy_subscription(sub)


@pytest.fixture(scope='module')
def probe():
    probe = Probe('path_command_probe')
    yield probe
    probe.close()


def _start(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-m', 'p3at_nmpc.app.cli', 'path', 'send', *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _send(probe: Probe, *argv: str, timeout: float = 60.0
          ) -> tuple[int, str, str, float]:
    """Run ``p3at path send ARGV`` while the probe spins; return status, output, seconds."""
    start = time.monotonic()
    process = _start(*argv)
    try:
        probe.spin_until(lambda: process.poll() is not None, timeout)
        out, err = process.communicate(timeout=5)
    finally:
        process.kill()
    probe.spin_for(0.2)  # what the readers acknowledged is taken
    return process.returncode, out, err, time.monotonic() - start


def _lines(text: str) -> list[str]:
    return text.splitlines()


def test_points_reach_a_latched_and_a_volatile_reader(probe):
    readers = Readers(probe, 'plan')
    try:
        before = time.time()
        status, out, err, _ = _send(probe, '0,0', '1,1', '2,0')
        assert status == 0, out + err
        assert re.fullmatch(r'p3at path send: 3 poses in frame odom on /plan, acknowledged '
                            r'by 2 subscriptions( \(/path_command_probe\))?\n', out), out
        assert err == ''
        assert len(readers.latched) == 1 and len(readers.volatile) == 1
        for msg in (readers.latched[0], readers.volatile[0]):
            assert msg.header.frame_id == 'odom'
            assert before - 1.0 <= stamp_to_seconds(msg.header.stamp) <= time.time()
            poses, _ = poses_from_path(msg)
            np.testing.assert_allclose(poses, [[0, 0, math.pi / 4], [1, 1, -math.pi / 4],
                                               [2, 0, -math.pi / 4]], atol=1e-9)
            assert all(p.header.frame_id == 'odom' for p in msg.poses)
    finally:
        readers.close()


def test_a_file_under_a_namespace_in_its_frame_and_an_empty_path(probe, tmp_path):
    readers = Readers(probe, '/robot7/route')
    try:
        path = tmp_path / 'route.yaml'
        path.write_text('frame_id: map\nposes: [[0, 0, 1.0], [-1.5, 2, -2.0]]\n')
        status, out, err, _ = _send(probe, '--file', str(path), '--namespace', 'robot7',
                                    '--topic', 'route')
        assert status == 0, out + err
        assert '2 poses in frame map on /robot7/route' in out
        poses, _ = poses_from_path(readers.volatile[-1])
        np.testing.assert_allclose(poses, [[0, 0, 1.0], [-1.5, 2, -2.0]], atol=1e-9)
        assert readers.latched[-1].header.frame_id == 'map'
        status, out, err, _ = _send(probe, '--empty', '--namespace', '/robot7/',
                                    '--topic', 'route', '--frame', 'odom')
        assert status == 0, out + err
        assert 'an empty path (no route) in frame odom on /robot7/route' in out
        assert len(readers.latched) == len(readers.volatile) == 2
        for msg in (readers.latched[-1], readers.volatile[-1]):
            assert list(msg.poses) == [] and msg.header.frame_id == 'odom'
    finally:
        readers.close()


def test_a_volatile_writer_reaches_only_the_volatile_reader(probe):
    readers = Readers(probe, 'plan_v')
    try:
        status, out, err, _ = _send(probe, '--volatile', '--topic', 'plan_v', '-1,2,0.25',
                                    '-3,-4,0.5')
        assert status == 0, out + err
        assert 'acknowledged by 1 subscription' in out and '2 poses' in out
        assert readers.latched == [] and len(readers.volatile) == 1
        poses, _ = poses_from_path(readers.volatile[0])
        np.testing.assert_allclose(poses, [[-1, 2, 0.25], [-3, -4, 0.5]], atol=1e-9)
    finally:
        readers.close()


def test_no_subscriber_is_status_1_within_the_wait(probe):
    status, out, err, seconds = _send(probe, '1,1', '2,2', '--topic', 'nobody', '--wait', '2')
    assert status == 1 and out == ''
    assert _lines(err) == ['error: no subscriber on /nobody within 2 s (is a controller with '
                           'trajectory.kind path running under this namespace?)']
    assert 2.0 <= seconds < 2.0 + STARTUP


def test_a_recorder_is_no_follower(probe):
    recorder = Probe('p3at_recorder')  # p3at launch's recorder subscribes every topic
    try:
        recorder.node.create_subscription(PathMsg, '/recorded', lambda msg: None, LATEST)
        status, out, err, _ = _send(probe, '0,0', '1,0', '--topic', 'recorded', '--wait', '5')
        assert status == 1 and out == ''
        assert err.startswith('error: no subscriber on /recorded but a recorder '
                              '(/p3at_recorder) within 5 s'), err
        readers = Readers(probe, 'recorded')
        try:
            status, out, err, _ = _send(probe, '0,0', '1,0', '--topic', 'recorded')
            assert status == 0, out + err
            assert 'acknowledged by 3 subscriptions' in out
            assert len(readers.latched) == len(readers.volatile) == 1
        finally:
            readers.close()
    finally:
        recorder.close()


@pytest.mark.parametrize('argv, words', [
    (['0,0', '1,x'], "error: points: '1,x' is not x,y or x,y,yaw"),
    (['0,0', '1,1,1'], 'all alike'),
    ([], 'error: give POINTs, --file FILE or --empty'),
    (['0,0', '1,1', '--empty'], 'not POINT and --empty'),
    (['--file', '/nonexistent/route.csv'], 'error: cannot read path file /nonexistent/route.csv'),
    (['--empty', '--wait', 'nan'], 'error: --wait nan'),
    (['--empty', '--topic', 'a//b'], "error: --topic 'a//b': Invalid topic name"),
    (['--empty', '--namespace', 'a-b'], "error: --namespace 'a-b': Invalid namespace"),
])
def test_bad_input_is_status_2_and_one_line(probe, argv, words):
    status, out, err, _ = _send(probe, *argv)
    assert status == 2 and out == '', err
    assert len(_lines(err)) == 1 and words in err, err


def test_ctrl_c_while_waiting_exits_130_without_a_traceback(probe):
    process = _start('0,0', '1,0', '--topic', 'interrupted', '--wait', '60')
    try:
        assert probe.spin_until(
            lambda: probe.node.get_publishers_info_by_topic('/interrupted'), STARTUP)
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=10)
    finally:
        process.kill()
    assert process.returncode == 130 and out == '' and err == '', err

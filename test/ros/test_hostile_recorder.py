"""
The recorder under a flood, at its size limit and on a full disk (issue 16, finding 3).

Measured before, under a flood of 24,000 Twists/s for 10 s, it kept 3.7 % of ``cmd_vel`` and 44
of 277 clouds of 1e6 points while reporting OK; its RSS grew from 79 to 689 MB and stayed; on
a full disk it exited 1 with a bare ``[Errno 28]``, no metadata.yaml, and ``p3at launch`` then
stopped the whole mission.  The recorder runs here as a real process over real DDS; the test
process floods it, watches its ``/diagnostics`` and its memory (``/proc``), and reads the
bag with the independent reader.  The disk is a real tmpfs (:func:`support.disk.small_disk`).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from p3at_nmpc.bag.reader import read_bag
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import PointCloud2, PointField
from support.disk import small_disk
from support.processes import module_env
import yaml

pytestmark = pytest.mark.ros

ERROR, WARN = 2, 1


class Recorder:
    """A recorder process, a test-side node that publishes to it, and its diagnostics."""

    def __init__(self, tmp_path: Path, bag: Path, *parameters: str) -> None:
        """Start ``recorder_node`` writing ``bag`` with ``-p`` ``parameters``."""
        self.log = tmp_path / 'recorder.log'
        env = module_env()
        args = ['-p', f'output:={bag}', '-p', 'discovery_period:=0.2']
        for p in parameters:
            args += ['-p', p]
        with open(self.log, 'wb') as log:
            self.process = subprocess.Popen(
                [sys.executable, '-m', 'p3at_nmpc.ros.recorder_node', '--ros-args', *args],
                stdout=log, stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('hostile_publisher', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.statuses = []  # the recorder's DiagnosticStatus, in arrival order
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      QoSProfile(depth=50))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.statuses += [s for s in msg.status if s.name == 'p3at_recorder']

    def level(self, status=None) -> int:
        """Return the level of a status (rclpy gives it as one byte)."""
        return ord((status or self.statuses[-1]).level)

    def values(self, status=None) -> dict[str, str]:
        status = status or self.statuses[-1]
        return {kv.key: kv.value for kv in status.values}

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until(self, predicate, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            assert self.process.poll() is None, self.log.read_text()
            assert time.monotonic() < deadline, self.log.read_text()
            self.executor.spin_once(timeout_sec=0.02)

    def publisher(self, msg_type: type, topic: str):
        """Return a publisher the recorder has subscribed (its side of the match settled)."""
        pub = self.node.create_publisher(msg_type, topic, QoSProfile(depth=10))
        self.spin_until(lambda: pub.get_subscription_count() > 0, 30.0)
        self.spin(0.5)
        return pub

    def memory(self, field: str = 'VmRSS') -> int:
        """Return the recorder's resident memory now (VmRSS) or at its peak (VmHWM) [MB]."""
        for line in Path(f'/proc/{self.process.pid}/status').read_text().splitlines():
            if line.startswith(field + ':'):
                return int(line.split()[1]) // 1024
        raise AssertionError(field)

    def stop(self) -> int:
        """SIGINT the recorder; return its exit status (SIGKILL after 20 s)."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            return self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            return self.process.wait()


def _cloud(points: int) -> PointCloud2:
    msg = PointCloud2(height=1, width=points, point_step=16, row_step=16 * points,
                      is_dense=True, fields=[PointField(name=n, offset=4 * i, datatype=7, count=1)
                                             for i, n in enumerate('xyzi')])
    msg.data = bytes(16 * points)
    return msg


def _metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _counts(info: dict) -> dict[str, int]:
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


@pytest.mark.slow
def test_a_flood_is_counted_message_for_message_and_reported(tmp_path):
    bag = tmp_path / 'bag'
    recorder = Recorder(tmp_path, bag)
    try:
        cmd_vel = recorder.publisher(Twist, 'cmd_vel')
        sent = 0
        for _ in range(20):  # a calm start: the recorder knows the sender's numbers
            cmd_vel.publish(Twist())
            sent += 1
            recorder.spin(0.02)
        start = time.monotonic()
        while time.monotonic() - start < 4.0:  # the flood, as fast as rclpy publishes
            for _ in range(200):
                cmd_vel.publish(Twist())
            sent += 200
        rate = (sent - 20) / (time.monotonic() - start)
        recorder.spin(2.0)
        cmd_vel.publish(Twist())  # one last message: every gap before it is closed
        sent += 1
        recorder.spin_until(lambda: recorder.statuses and int(recorder.values().get(
            'messages_missed', 0)) > 0, 10.0)
        recorder.spin(1.5)
        warned = recorder.statuses[-1]
    finally:
        status = recorder.stop()
    info = _metadata(bag)
    recorded = len(read_bag(bag, ['/cmd_vel'])['/cmd_vel'])
    missed = int(info['custom_data']['messages_missed'])
    print(f'\nflood of {rate:.0f} Twists/s: {sent} sent, {recorded} recorded '
          f'({recorded / sent:.1%}), {missed} counted missed; diagnostics: {warned.message}')
    assert status == 0, recorder.log.read_text()
    assert recorded == _counts(info)['/cmd_vel'] and recorded < sent
    assert recorded + missed == sent  # every message is either in the bag or counted
    assert recorder.level(warned) == WARN
    assert 'messages missed (most on /cmd_vel)' in warned.message
    assert int(recorder.values(warned)['messages_missed']) == missed


@pytest.mark.slow
def test_a_flood_of_big_clouds_keeps_the_memory_bounded(tmp_path):
    points, queue_memory = 1_000_000, 16 * 2**20  # 16 MB clouds; a queue 1 deep
    bag = tmp_path / 'bag'
    recorder = Recorder(tmp_path, bag, f'queue_memory:={queue_memory}')
    try:
        clouds = recorder.publisher(PointCloud2, 'sensors/big')
        msg = _cloud(points)
        recorder.spin(1.0)
        before = recorder.memory()
        start, sent = time.monotonic(), 0
        while time.monotonic() - start < 6.0:
            clouds.publish(msg)
            sent += 1
        recorder.spin(3.0)
        after, peak = recorder.memory(), recorder.memory('VmHWM')
    finally:
        status = recorder.stop()
    recorded = _counts(_metadata(bag))['/sensors/big']
    print(f'\n{sent} clouds of {16 * points / 1e6:g} MB in 6 s: {recorded} recorded; '
          f'RSS {before} MB before, peak {peak} MB, {after} MB after')
    assert status == 0, recorder.log.read_text()
    assert 'its queue is now 1 deep' in recorder.log.read_text()
    # Its queue holds 16 MiB; a message is copied a few times on its way to disk; and before
    # the first one shrinks the queue, it is 100 deep for a moment.
    assert peak - before < 300 and after - before < 100, (before, peak, after)


@pytest.mark.parametrize('limit', ['disk', 'max_bag_size'])
@pytest.mark.slow
def test_a_full_bag_is_closed_valid_and_the_recorder_goes_on(tmp_path, limit):
    room = small_disk(tmp_path / 'disk', 1024 * 1024) if limit == 'disk' else \
        contextlib.nullcontext(tmp_path)
    with room as disk:
        bag = disk / 'bag'
        parameters = ['max_bag_size:=500000'] if limit == 'max_bag_size' else []
        recorder = Recorder(tmp_path, bag, *parameters)
        try:
            clouds = recorder.publisher(PointCloud2, 'sensors/landmarks')
            msg = _cloud(1000)  # 16 kB
            recorder.spin_until(lambda: recorder.statuses, 10.0)
            for _ in range(200):  # 3.2 MB in about 4 s: more than either room
                clouds.publish(msg)
                recorder.spin(0.02)
            recorder.spin_until(lambda: recorder.level() == ERROR, 10.0)
            stopped = len(recorder.statuses)
            for _ in range(50):
                clouds.publish(msg)
                recorder.spin(0.02)
            recorder.spin_until(lambda: len(recorder.statuses) >= stopped + 2, 10.0)
            last = recorder.statuses[-1]
            alive = recorder.process.poll() is None
        finally:
            status = recorder.stop()
        size = sum(f.stat().st_size for f in bag.iterdir())
        info = _metadata(bag)
        read = read_bag(bag)
    log = recorder.log.read_text()
    print(f'\n{limit}: bag {size} bytes, {_counts(info)}; {last.message}; '
          f'dropped {recorder.values(last)["messages_dropped"]}')
    cause = 'no space left on device' if limit == 'disk' else 'max_bag_size = 500000 bytes'
    assert alive and status == 0 and 'Traceback' not in log, log
    assert recorder.level(last) == ERROR
    assert cause in last.message and 'closed and valid' in last.message
    assert int(recorder.values(last)['messages_dropped']) >= 50
    assert info['version'] == 9 and info['relative_file_paths'] == ['bag_0.mcap']
    assert {topic: len(messages) for topic, messages in read.items()} == _counts(info)
    assert _counts(info)['/sensors/landmarks'] > 20 and cause in info['custom_data']['stopped']
    if limit == 'max_bag_size':
        assert 400_000 < size <= 500_000


@pytest.mark.slow
def test_a_full_disk_does_not_stop_the_mission(tmp_path):
    out = tmp_path / 'run'
    with small_disk(out / 'bag', 384 * 1024):
        result = subprocess.run(
            [sys.executable, '-m', 'p3at_nmpc.app.cli', 'launch', '--out', str(out),
             '--duration', '12', '--no-report'], capture_output=True, text=True, timeout=400)
        output = result.stdout + result.stderr
        info = _metadata(out / 'bag')
        read = read_bag(out / 'bag', ['/ground_truth/odom'])['/ground_truth/odom']
    recorded_for = (read[-1][0] - read[0][0]) / 1e9
    print(f'\nbag on a 384 kB disk: the run went on for 12 s; the bag holds '
          f'{recorded_for:.1f} s of ground truth, {info["message_count"]} messages')
    assert result.returncode == 0, output
    assert 'stopped during the run' not in output and 'exited with' not in output, output
    assert 't =  10.' in output, output  # the progress of a run that went on
    assert 'warning: the recorder reported: stopped recording: no space left on device' \
        in output, output
    assert 'no space left on device' in info['custom_data']['stopped']
    # Something was recorded before the disk filled, and it filled long before the end: in a
    # fresh-clone CI run the 384 kB held 0.87 s of ground truth (the latched messages and
    # the start-up's burst come first), elsewhere 1-2 s.
    assert 0.5 < recorded_for < 12.0

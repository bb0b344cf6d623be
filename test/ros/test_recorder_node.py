"""
The recorder node as users run it: a separate process on real DDS, stopped by signals.

Publishers live in the test process.  Messages counted as "must be recorded" are published
only once the recorder's subscription has matched (``get_subscription_count``, plus a short
settle time for the recorder's side of the match, ros-toolchain note G8).
"""

import signal
import subprocess
import sys
import time

from geometry_msgs.msg import Twist
from p3at_nmpc.bag.reader import read_bag
from p3at_nmpc.bag.repair import main as repair_main
import pytest
import rclpy
from rclpy.context import Context
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from support.processes import module_env
from visualization_msgs.msg import Marker, MarkerArray
import yaml

pytestmark = pytest.mark.ros

SETTLE = 0.3      # s after the publisher saw the match, for the recorder's side of it
FLUSH = 0.25      # s, the recorder's flush_period in these tests
SLACK = 0.1       # s, delivery latency plus timer jitter on a loaded machine
DIAGNOSTIC_KEYS = {'messages_recorded', 'topics', 'bytes_written', 'flushes', 'messages_missed',
                   'messages_dropped'}


def _own_node(name):
    context = Context()
    rclpy.init(context=context)
    test_node = rclpy.create_node(name, context=context)
    yield test_node
    test_node.destroy_node()
    rclpy.shutdown(context=context)


@pytest.fixture
def node():
    """Return an rclpy node in its own context (DDS participant), for the test's publishers."""
    yield from _own_node('recorder_test_publisher')


@pytest.fixture
def other_node():
    """Return a second node in another participant (one may not use two types per topic)."""
    yield from _own_node('recorder_test_other')


def start_recorder(tmp_path, *ros_args):
    """Start ``python -m p3at_nmpc.ros.recorder_node --ros-args ...`` with logs in tmp_path."""
    env = module_env()
    log = open(tmp_path / 'recorder.log', 'wb')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'p3at_nmpc.ros.recorder_node', '--ros-args', *ros_args],
        cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    return proc


def stop(proc, signum):
    """Send ``signum`` and wait for the recorder to exit; return its exit status."""
    if proc.poll() is None:
        proc.send_signal(signum)
    try:
        return proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


def wait_matched(proc, tmp_path, *publishers, timeout=15.0):
    """Wait until every publisher has a subscriber, then let the recorder's side settle."""
    deadline = time.monotonic() + timeout
    while not all(p.get_subscription_count() for p in publishers):
        log = (tmp_path / 'recorder.log').read_text(errors='replace')
        assert proc.poll() is None, f'recorder exited early:\n{log}'
        assert time.monotonic() < deadline, f'recorder never subscribed:\n{log}'
        time.sleep(0.02)
    time.sleep(SETTLE)


def twist(i):
    msg = Twist()
    msg.linear.x = float(i)
    return msg


def cloud(i):
    msg = PointCloud2()
    msg.header.frame_id = str(i)
    return msg


def _metadata(bag):
    with open(bag / 'metadata.yaml') as f:
        meta = yaml.safe_load(f)['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}


def test_records_every_topic_with_the_qos_of_its_publishers(node, tmp_path):
    latched = node.create_publisher(
        MarkerArray, 'world/markers', QoSProfile(depth=1,
                                                 durability=DurabilityPolicy.TRANSIENT_LOCAL))
    latched.publish(MarkerArray(markers=[Marker(ns='obstacles', id=7)]))  # before the recorder
    cmd_vel = node.create_publisher(Twist, 'cmd_vel', QoSProfile(depth=10))
    landmarks = node.create_publisher(
        PointCloud2, 'sensors/landmarks',
        QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    bag = tmp_path / 'bag'
    started = time.time_ns()
    proc = start_recorder(tmp_path, '-p', f'output:={bag}', '-p', 'discovery_period:=0.2')
    try:
        wait_matched(proc, tmp_path, cmd_vel, landmarks, latched)
        for i in range(75):  # 1.5 s at 50 Hz
            cmd_vel.publish(twist(i))
            if i % 5 == 0:
                landmarks.publish(cloud(i))
            time.sleep(0.02)
        time.sleep(0.5)  # delivery; the 1 Hz diagnostics went out during the 1.5 s
    finally:
        status = stop(proc, signal.SIGINT)
    log = (tmp_path / 'recorder.log').read_text()
    assert status == 0, log
    assert 'Traceback' not in log

    read = read_bag(bag)
    assert [int(m.linear.x) for _, m in read['/cmd_vel']] == list(range(75))
    assert [m.header.frame_id for _, m in read['/sensors/landmarks']] == [
        str(i) for i in range(0, 75, 5)]
    assert [(m.markers[0].ns, m.markers[0].id) for _, m in read['/world/markers']] == [
        ('obstacles', 7)]
    assert not {'/rosout', '/parameter_events'} & set(read)
    times = [t for messages in read.values() for t, _ in messages]
    assert started < min(times) and max(times) < time.time_ns()
    assert [t for t, _ in read['/cmd_vel']] == sorted(t for t, _ in read['/cmd_vel'])

    ours = [m.status[0] for _, m in read['/diagnostics'] if m.status[0].name == 'p3at_recorder']
    assert ours, 'the recorder recorded no diagnostics of its own'
    values = {kv.key: kv.value for kv in ours[-1].values}
    assert set(values) == DIAGNOSTIC_KEYS and all(v.isdigit() for v in values.values())
    assert int(values['messages_recorded']) > 0 and int(values['flushes']) > 0

    topics = _metadata(bag)
    for name, reliability, durability in [('/cmd_vel', 'reliable', 'volatile'),
                                          ('/sensors/landmarks', 'best_effort', 'volatile'),
                                          ('/world/markers', 'reliable', 'transient_local')]:
        offered = topics[name]['topic_metadata']['offered_qos_profiles']
        assert [(q['reliability'], q['durability']) for q in offered] == [
            (reliability, durability)], name
        assert topics[name]['message_count'] == len(read[name])


def test_kill_9_then_repair_keeps_everything_older_than_the_flush_period(node, tmp_path):
    cmd_vel = node.create_publisher(Twist, 'cmd_vel', QoSProfile(depth=10))
    bag = tmp_path / 'bag'
    proc = start_recorder(tmp_path, '-p', f'output:={bag}', '-p', f'flush_period:={FLUSH}',
                          '-p', 'discovery_period:=0.2')
    try:
        wait_matched(proc, tmp_path, cmd_vel)
        sent = []
        for i in range(100):  # 2 s at 50 Hz
            cmd_vel.publish(twist(i))
            sent.append(time.monotonic())
            time.sleep(0.02)
        killed_at = time.monotonic()
        proc.kill()
    finally:
        stop(proc, signal.SIGKILL)
    assert not (bag / 'metadata.yaml').exists()  # it really died before closing the bag

    assert repair_main([str(bag)]) == 0
    got = [int(m.linear.x) for _, m in read_bag(bag).get('/cmd_vel', [])]
    old_enough = sum(t < killed_at - FLUSH - SLACK for t in sent)
    assert got == list(range(len(got)))  # in order, no gaps
    assert len(got) >= old_enough > 50


@pytest.mark.parametrize('argument, words', [
    ('flush_period:=2.0', "parameter 'flush_period' = 2.0 is invalid: allowed (0, 0.5]"),
    ('topic_regex:=(odom', "parameter 'topic_regex' = '(odom' is invalid"),
    ('topics:=cmd_vel', "parameter 'topics' = 'cmd_vel' is invalid (not a list)"),
])
def test_a_bad_parameter_stops_the_node_with_one_line(tmp_path, argument, words):
    proc = start_recorder(tmp_path, '-p', f'output:={tmp_path / "bag"}', '-p', argument)
    try:
        status = proc.wait(timeout=15)
    finally:
        stop(proc, signal.SIGKILL)
    lines = (tmp_path / 'recorder.log').read_text().splitlines()
    assert status != 0
    assert len(lines) == 1 and words in lines[0], lines
    assert not (tmp_path / 'bag').exists()


def test_a_namespaced_recorder_records_its_relative_topics_until_sigterm(node, tmp_path):
    mine = node.create_publisher(Twist, '/robot1/cmd_vel', QoSProfile(depth=10))
    other = node.create_publisher(Twist, '/cmd_vel', QoSProfile(depth=10))
    bag = tmp_path / 'bag'
    proc = start_recorder(tmp_path, '-r', '__ns:=/robot1', '-p', f'output:={bag}',
                          '-p', 'topics:=[cmd_vel]', '-p', 'discovery_period:=0.2')
    try:
        wait_matched(proc, tmp_path, mine)
        assert other.get_subscription_count() == 0
        for i in range(20):
            mine.publish(twist(i))
            other.publish(twist(100 + i))
            time.sleep(0.01)
        time.sleep(0.3)
    finally:
        status = stop(proc, signal.SIGTERM)
    assert status == 0, (tmp_path / 'recorder.log').read_text()
    read = read_bag(bag)
    assert list(read) == ['/robot1/cmd_vel']
    assert [int(m.linear.x) for _, m in read['/robot1/cmd_vel']] == list(range(20))


def test_a_weaker_publisher_is_recorded_and_a_mixed_topic_refused(node, other_node, tmp_path):
    reliable = node.create_publisher(Twist, 'cmd_vel', QoSProfile(depth=10))
    node.create_publisher(Twist, 'mixed', QoSProfile(depth=10))
    other_node.create_publisher(PointCloud2, 'mixed', QoSProfile(depth=10))
    bag = tmp_path / 'bag'
    proc = start_recorder(tmp_path, '-p', f'output:={bag}', '-p', 'discovery_period:=0.2')
    try:
        wait_matched(proc, tmp_path, reliable)
        for i in range(10):
            reliable.publish(twist(i))
        time.sleep(0.5)  # taken before the weaker publisher makes the recorder subscribe anew
        best_effort = node.create_publisher(
            Twist, 'cmd_vel', QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        wait_matched(proc, tmp_path, best_effort, reliable)
        for i in range(10, 20):
            reliable.publish(twist(i))
            best_effort.publish(twist(100 + i))
            time.sleep(0.01)
        time.sleep(1.0)  # and a diagnostics message
    finally:
        status = stop(proc, signal.SIGINT)
    log = (tmp_path / 'recorder.log').read_text()
    assert status == 0, log
    assert 'cannot record /mixed: it is published as ' in log
    assert 'a new publisher on /cmd_vel offers a weaker QoS' in log
    read = read_bag(bag)
    assert read.get('/mixed', []) == []  # recorded as one of its types at most, never mixed
    assert sorted(int(m.linear.x) for _, m in read['/cmd_vel']) == (
        list(range(20)) + list(range(110, 120)))
    ours = [m.status[0] for _, m in read['/diagnostics'] if m.status[0].name == 'p3at_recorder']
    assert ours[-1].level == 1 and ours[-1].message == '1 topics not (fully) recorded'

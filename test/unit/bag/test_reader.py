"""
The independent reader (``rosbags``): our writer's bags read back, in log-time order.

The sample bag of :mod:`support.bag_samples` is real rclpy CDR; every field of every message
must come back through ``read_bag``, and every way a bag cannot be read must end in one
:class:`BagReadError` line (``p3at report`` prints it).
"""

from geometry_msgs.msg import Twist
from p3at_nmpc.bag.metadata import TopicInfo
from p3at_nmpc.bag.msgdefs import message_definition
from p3at_nmpc.bag.reader import BagReadError, read_bag
from p3at_nmpc.bag.writer import BagWriter
import pytest
from rclpy.serialization import serialize_message
from support.bag_samples import assert_same, N, TYPES, write_sample_bag


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """Write the sample bag; return (dir, written, metadata)."""
    bag_dir = tmp_path_factory.mktemp('bags') / 'run1'
    written, metadata = write_sample_bag(bag_dir)
    return bag_dir, written, metadata


def test_rosbags_reads_every_message_and_field(bag):
    bag_dir, written, _ = bag
    read = read_bag(bag_dir)
    assert {t: len(m) for t, m in read.items()} == {t: N for t in TYPES}
    for topic, messages in written.items():
        for (t_want, want), (t_got, got) in zip(messages, read[topic]):
            assert t_got == t_want
            assert_same(want, got, topic)


def test_read_bag_selects_topics(bag):
    bag_dir, _, _ = bag
    assert list(read_bag(bag_dir, topics=['/cmd_vel'])) == ['/cmd_vel']
    both = read_bag(bag_dir, topics=['/cmd_vel', '/diagnostics'])
    assert set(both) == {'/cmd_vel', '/diagnostics'} and len(both['/diagnostics']) == N
    assert read_bag(bag_dir, topics=['/nothing']) == {}
    assert read_bag(bag_dir, topics=[]) == {}


def _twist(v: float) -> bytes:
    msg = Twist()
    msg.linear.x = v
    return serialize_message(msg)


def test_messages_come_in_log_time_order_whatever_order_they_were_written(tmp_path):
    times = [50, 10, 40, 20, 30]
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic(TopicInfo('/a', message_definition('geometry_msgs/msg/Twist')))
        for k, t in enumerate(times):
            writer.write('/a', t, _twist(float(t)))
            if k == 2:
                writer.flush()  # two chunks whose time ranges overlap
    read = read_bag(tmp_path / 'b')['/a']
    assert [t for t, _ in read] == sorted(times)
    assert [m.linear.x for _, m in read] == [float(t) for t in sorted(times)]


def test_read_bag_reports_a_missing_bag(tmp_path):
    with pytest.raises(BagReadError, match='cannot read bag'):
        read_bag(tmp_path / 'missing')


def test_an_unclosed_or_cut_bag_is_one_bag_read_error(bag, tmp_path):
    writer = BagWriter(tmp_path / 'open')
    writer.add_topic(TopicInfo('/a', message_definition('geometry_msgs/msg/Twist')))
    writer.write('/a', 1, _twist(1.0))
    writer.flush()  # a killed recorder: no metadata.yaml, no summary
    with pytest.raises(BagReadError) as err:
        read_bag(tmp_path / 'open')
    assert '\n' not in str(err.value) and str(tmp_path / 'open') in str(err.value)
    writer.close()
    cut = tmp_path / 'cut'
    cut.mkdir()
    bag_dir = bag[0]
    (cut / 'metadata.yaml').write_bytes((bag_dir / 'metadata.yaml').read_bytes())
    data = (bag_dir / 'run1_0.mcap').read_bytes()
    (cut / 'run1_0.mcap').write_bytes(data[:len(data) // 2])
    with pytest.raises(BagReadError, match='cannot read bag'):
        read_bag(cut)

"""
The bag writer, checked through two readers that share none of its code.

A bag of real CDR messages (serialized by rclpy, :mod:`support.bag_samples`) is read back
with ``mcap`` + ``mcap_ros2`` (and, in test_reader, with ``rosbags``); every field of every
message must survive, the channels and the metadata must carry every field Jazzy's reader
needs, and a flush must put every message so far into the file.
"""

import io
import os
import time

from geometry_msgs.msg import Twist
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from p3at_nmpc.bag.metadata import TopicInfo
from p3at_nmpc.bag.msgdefs import message_definition
from p3at_nmpc.bag.qos import parse_qos_profiles
from p3at_nmpc.bag.reader import read_bag
from p3at_nmpc.bag.writer import BagWriter, mcap_file_name
import pytest
from rclpy.serialization import serialize_message
from support.bag_samples import assert_same, N, QOS, T0, TYPES, write_sample_bag
import yaml

TWIST = message_definition('geometry_msgs/msg/Twist')


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """Write the sample bag; return (dir, written, metadata)."""
    bag_dir = tmp_path_factory.mktemp('bags') / 'run1'
    written, metadata = write_sample_bag(bag_dir)
    return bag_dir, written, metadata


def _twist_bytes(v: float) -> bytes:
    msg = Twist()
    msg.linear.x = v
    return serialize_message(msg)


def _messages(path):
    with open(path, 'rb') as f:
        return [(channel.topic, message) for _, channel, message in
                make_reader(f).iter_messages(log_time_order=False)]


def test_layout_is_a_rosbag2_directory(bag):
    bag_dir, _, _ = bag
    assert sorted(os.listdir(bag_dir)) == ['metadata.yaml', 'run1_0.mcap']


def test_mcap_ros2_reads_every_message_and_field(bag):
    bag_dir, written, _ = bag
    got = {topic: [] for topic in TYPES}
    with open(bag_dir / 'run1_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == N * len(TYPES)
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert (schema.encoding, channel.message_encoding) == ('ros2msg', 'cdr')
            assert schema.name == TYPES[channel.topic]
            assert message.publish_time == message.log_time - 5
            assert message.sequence == len(got[channel.topic])
            got[channel.topic].append((message.log_time, decoded))
    for topic, messages in written.items():
        assert len(got[topic]) == N
        for (t_want, want), (t_got, decoded) in zip(messages, got[topic]):
            assert t_got == t_want
            assert_same(want, decoded, topic)


def test_channels_carry_qos_and_type_hash(bag):
    bag_dir, _, _ = bag
    with open(bag_dir / 'run1_0.mcap', 'rb') as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == set(TYPES)
    for topic, channel in channels.items():
        assert parse_qos_profiles(channel.metadata['offered_qos_profiles']) == QOS[topic]
        assert channel.metadata['topic_type_hash'] == message_definition(TYPES[topic]).type_hash
        schema = summary.schemas[channel.schema_id]
        assert schema.data.decode() == message_definition(TYPES[topic]).text


def test_metadata_yaml_has_every_v9_field(bag):
    bag_dir, _, returned = bag
    with open(bag_dir / 'metadata.yaml') as f:
        doc = yaml.safe_load(f)
    assert list(doc) == ['rosbag2_bagfile_information']
    meta = doc['rosbag2_bagfile_information']
    assert meta == returned
    top = {'version': int, 'storage_identifier': str, 'duration': dict, 'starting_time': dict,
           'message_count': int, 'topics_with_message_count': list, 'compression_format': str,
           'compression_mode': str, 'relative_file_paths': list, 'files': list,
           'custom_data': type(None), 'ros_distro': str}
    assert {k: type(v) for k, v in meta.items()} == top
    assert meta['version'] == 9
    assert (meta['storage_identifier'], meta['ros_distro']) == ('mcap', 'jazzy')
    first, last = T0, T0 + (N - 1) * 10_000_000 + len(TYPES) - 1
    assert meta['starting_time'] == {'nanoseconds_since_epoch': first}
    assert meta['duration'] == {'nanoseconds': last - first}
    assert meta['message_count'] == N * len(TYPES)
    assert meta['relative_file_paths'] == ['run1_0.mcap']
    assert meta['files'] == [{'path': 'run1_0.mcap', 'starting_time': meta['starting_time'],
                              'duration': meta['duration'], 'message_count': N * len(TYPES)}]
    qos_keys = {'history': str, 'depth': int, 'reliability': str, 'durability': str,
                'deadline': dict, 'lifespan': dict, 'liveliness': str,
                'liveliness_lease_duration': dict, 'avoid_ros_namespace_conventions': bool}
    by_topic = {}
    for entry in meta['topics_with_message_count']:
        assert set(entry) == {'topic_metadata', 'message_count'}
        topic = entry['topic_metadata']
        assert {k: type(v) for k, v in topic.items()} == {
            'name': str, 'type': str, 'serialization_format': str,
            'offered_qos_profiles': list, 'type_description_hash': str}
        assert topic['serialization_format'] == 'cdr'
        assert topic['type_description_hash'].startswith('RIHS01_')
        for profile in topic['offered_qos_profiles']:
            assert {k: type(v) for k, v in profile.items()} == qos_keys
        by_topic[topic['name']] = (topic, entry['message_count'])
    assert {name: (t['type'], n) for name, (t, n) in by_topic.items()} == {
        name: (type_name, N) for name, type_name in TYPES.items()}
    landmarks = by_topic['/sensors/landmarks'][0]['offered_qos_profiles'][0]
    assert (landmarks['reliability'], landmarks['durability'], landmarks['depth']) == (
        'best_effort', 'volatile', 5)
    assert landmarks['lifespan'] == {'sec': 9223372036, 'nsec': 854775807}
    diagnostics = by_topic['/diagnostics'][0]['offered_qos_profiles'][0]
    assert diagnostics['durability'] == 'transient_local'
    assert diagnostics['deadline'] == {'sec': 1, 'nsec': 500_000_000}


def test_rosbag2_metadata_record_matches_metadata_yaml(bag):
    bag_dir, _, returned = bag
    with open(bag_dir / 'run1_0.mcap', 'rb') as f:
        records = [m for m in make_reader(f).iter_metadata() if m.name == 'rosbag2']
    assert len(records) == 1
    assert yaml.safe_load(records[0].metadata['serialized_metadata']) == returned


def test_writer_refuses_bad_use(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('')
    with pytest.raises(FileExistsError, match='not an empty directory'):
        BagWriter(tmp_path / 'full')
    with pytest.raises(FileExistsError, match='not an empty directory'):
        BagWriter(tmp_path / 'full' / 'x')
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic(TopicInfo('/a', message_definition('geometry_msgs/msg/Twist')))
        writer.add_topic(TopicInfo('/a', message_definition('geometry_msgs/msg/Twist')))
        with pytest.raises(ValueError, match='already recorded as geometry_msgs/msg/Twist'):
            writer.add_topic(TopicInfo('/a', message_definition('nav_msgs/msg/Odometry')))
        with pytest.raises(KeyError, match='not added'):
            writer.write('/b', T0, b'')
    with pytest.raises(ValueError, match='closed'):
        writer.write('/a', T0, serialize_message(Twist()))


def test_empty_bag_is_valid(tmp_path):
    with BagWriter(tmp_path / 'empty') as writer:
        writer.add_topic(TopicInfo('/a', message_definition('geometry_msgs/msg/Twist')))
    assert read_bag(tmp_path / 'empty') == {'/a': []}
    meta = writer.metadata()
    assert (meta['message_count'], meta['starting_time']['nanoseconds_since_epoch']) == (0, 0)


def test_the_file_is_named_as_rosbag2_names_it():
    assert mcap_file_name('/data/run7') == 'run7_0.mcap'
    assert mcap_file_name('/data/run7/') == 'run7_0.mcap'
    assert mcap_file_name('relative/x') == 'x_0.mcap'


def test_a_flush_hands_every_message_so_far_to_the_file(tmp_path):
    writer = BagWriter(tmp_path / 'b')
    writer.add_topic(TopicInfo('/a', TWIST))
    assert writer.flush() is False  # nothing new: no chunk written
    empty = writer.bytes_written
    for i in range(3):
        writer.write('/a', T0 + i, _twist_bytes(i))
    assert writer.flush() is True and writer.flush() is False
    assert writer.flush_count == 1 and writer.bytes_written > empty
    image = (tmp_path / 'b' / 'b_0.mcap').read_bytes()
    assert len(image) == writer.bytes_written
    writer.write('/a', T0 + 9, _twist_bytes(9.0))  # not flushed: not in the file yet
    assert (tmp_path / 'b' / 'b_0.mcap').read_bytes() == image
    # what a kill leaves now holds the three flushed messages, in whole chunks
    records = StreamReader(io.BytesIO(image), validate_crcs=True).records
    found = []
    with pytest.raises(EndOfFile):
        for record in records:
            if isinstance(record, Message):
                found.append(record.log_time)
    assert found == [T0, T0 + 1, T0 + 2]
    assert not (tmp_path / 'b' / 'metadata.yaml').exists()  # written at close only
    assert writer.close()['message_count'] == 4
    assert (tmp_path / 'b' / 'metadata.yaml').is_file()


def test_counts_times_and_metadata_follow_the_messages_written(tmp_path):
    writer = BagWriter(tmp_path / 'b')
    writer.add_topic(TopicInfo('/a', TWIST))
    writer.add_topic(TopicInfo('/b', TWIST))
    for t in (T0 + 50, T0 + 10, T0 + 30):  # out of log-time order
        writer.write('/a', t, _twist_bytes(0.0))
    writer.write('/b', T0 + 20, _twist_bytes(0.0))
    assert writer.counts == {'/a': 3, '/b': 1} and writer.message_count == 4
    meta = writer.close()
    assert meta['starting_time'] == {'nanoseconds_since_epoch': T0 + 10}
    assert meta['duration'] == {'nanoseconds': 40}
    assert [e['message_count'] for e in meta['topics_with_message_count']] == [3, 1]


def test_a_publish_time_mcap_cannot_hold_becomes_the_log_time(tmp_path):
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic(TopicInfo('/a', TWIST))
        writer.write('/a', T0, _twist_bytes(1.0), publish_time_ns=-3)
        writer.write('/a', T0 + 1, _twist_bytes(2.0), publish_time_ns=2**64)
        writer.write('/a', T0 + 2, _twist_bytes(3.0), publish_time_ns=T0 - 7,
                     sequence=2**32 + 5)
        with pytest.raises(ValueError, match='negative'):
            writer.write('/a', -1, _twist_bytes(4.0))
    messages = [m for _, m in _messages(tmp_path / 'b' / 'b_0.mcap')]
    assert [m.publish_time for m in messages] == [T0, T0 + 1, T0 - 7]
    assert [m.sequence for m in messages] == [0, 0, 5]  # the sequence wraps at 32 bits
    assert writer.message_count == 3  # the refused message is not counted


def test_a_type_is_stored_once_however_many_topics_carry_it(tmp_path):
    with BagWriter(tmp_path / 'b') as writer:
        for name in ('/a', '/b', '/c'):
            writer.add_topic(TopicInfo(name, TWIST))
    with open(tmp_path / 'b' / 'b_0.mcap', 'rb') as f:
        summary = make_reader(f).get_summary()
    assert len(summary.schemas) == 1 and len(summary.channels) == 3
    assert [t.name for t in writer.topics] == ['/a', '/b', '/c']


def test_many_topics_are_added_in_linear_time_and_the_room_to_close_still_suffices(tmp_path):
    """90 topics with their QoS (a fleet): adding one costs the same at the last as the first."""
    writer = BagWriter(tmp_path / 'bag')
    twist = message_definition('geometry_msgs/msg/Twist')
    offers = QOS['/ground_truth/odom'] * 3
    costs = []
    for i in range(90):
        start = time.perf_counter()
        writer.add_topic(TopicInfo(name=f'/robot{i}/cmd_vel', definition=twist,
                                   offered_qos=offers))
        costs.append(time.perf_counter() - start)
        writer.write(f'/robot{i}/cmd_vel', T0 + i, serialize_message(Twist()), T0 + i, i)
    writer.custom_data['messages_missed'] = str(10 ** 12)
    closing = writer._closing_size()
    before = writer.bytes_written
    writer.close()
    metadata = (tmp_path / 'bag' / 'metadata.yaml').read_bytes()
    written = writer.bytes_written - before + len(metadata)
    assert written <= closing, (written, closing)
    assert sum(costs[-10:]) < 3 * sum(costs[:10]) + 0.01, costs

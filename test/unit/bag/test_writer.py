"""
The bag writer, checked through two readers that share none of its code.

A bag of real CDR messages (serialized by rclpy) is read back with ``rosbags`` (the
project's reader, :func:`p3at_nmpc.bag.reader.read_bag`) and with ``mcap`` +
``mcap_ros2``; every field of every message must survive, the metadata must carry every field
Jazzy's reader needs, and the stored definitions must mean what ``rosbags``' Jazzy type store
means.
"""

import os
import struct

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from p3at_nmpc.bag.metadata import TopicInfo
from p3at_nmpc.bag.msgdefs import message_definition, MessageDefinitionError
from p3at_nmpc.bag.qos import dump_qos_profiles, INFINITE_NS, parse_qos_profiles, QosProfile
from p3at_nmpc.bag.reader import BagReadError, read_bag
from p3at_nmpc.bag.writer import BagWriter
import pytest
from rclpy.serialization import serialize_message
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from sensor_msgs.msg import PointCloud2, PointField
import yaml

T0 = 1_700_000_000_000_000_000
N = 40
TYPES = {
    '/cmd_vel': 'geometry_msgs/msg/Twist',
    '/ground_truth/odom': 'nav_msgs/msg/Odometry',
    '/sensors/landmarks': 'sensor_msgs/msg/PointCloud2',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
QOS = {
    '/cmd_vel': (QosProfile(depth=10),),
    '/ground_truth/odom': (QosProfile(), QosProfile(history='unknown', depth=0)),
    '/sensors/landmarks': (QosProfile(reliability='best_effort', depth=5),),
    '/diagnostics': (QosProfile(durability='transient_local', deadline=1_500_000_000),),
}


def _twist(i):
    msg = Twist()
    msg.linear.x = 0.01 * i
    msg.angular.z = -0.5 + 1e-3 * i
    return msg


def _odometry(i):
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 250_000 * i
    msg.header.frame_id = 'odom'
    msg.child_frame_id = 'base_link'
    msg.pose.pose.position.x = 2.0 + i / 7
    msg.pose.pose.orientation.z = 0.1 * (i % 10)
    msg.pose.covariance[0] = 1e-3 * i
    msg.pose.covariance[35] = 0.5
    msg.twist.twist.linear.x = 0.5
    return msg


def _landmarks(i):
    names = ('x', 'y', 'z', 'range', 'bearing')
    msg = PointCloud2()
    msg.header.frame_id = 'base_link'
    msg.fields = [PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1)
                  for k, n in enumerate(names)]
    msg.fields.append(PointField(name='id', offset=20, datatype=PointField.UINT32, count=1))
    points = i % 4 + 1
    msg.height, msg.width, msg.point_step = 1, points, 24
    msg.row_step = 24 * points
    msg.is_dense = True
    msg.data = b''.join(struct.pack('<5fI', 1.0 * k, -1.0 * k, 0.0, 1.5 * k, 0.1 * i, k)
                        for k in range(points))
    return msg


def _diagnostics(i):
    status = DiagnosticStatus(level=bytes([i % 3]), name=f'nmpc_controller: solver {i}',
                              message='ok', hardware_id='p3at')
    status.values = [KeyValue(key='solve_time_ms', value=f'{0.1 * i:.3f}'),
                     KeyValue(key='status', value='Solve_Succeeded')]
    msg = DiagnosticArray(status=[status, DiagnosticStatus(name='second')])
    msg.header.stamp.sec = i
    return msg


MAKERS = {'/cmd_vel': _twist, '/ground_truth/odom': _odometry,
          '/sensors/landmarks': _landmarks, '/diagnostics': _diagnostics}


def _scalar(value):
    if isinstance(value, (bytes, bytearray)) and len(value) == 1:  # a ROS 'byte'
        return value[0]
    return value.item() if hasattr(value, 'item') else value


def assert_same(expected, actual, where='msg'):
    """Assert that a decoded message has every field value of the rclpy original."""
    for name, field_type in expected.get_fields_and_field_types().items():
        want, got, here = getattr(expected, name), getattr(actual, name), f'{where}.{name}'
        if hasattr(want, 'get_fields_and_field_types'):
            assert_same(want, got, here)
        elif field_type.startswith('sequence<') or field_type.endswith(']'):
            want, got = list(want), list(got)
            assert len(want) == len(got), here
            for k, (w, g) in enumerate(zip(want, got)):
                if hasattr(w, 'get_fields_and_field_types'):
                    assert_same(w, g, f'{here}[{k}]')
                else:
                    assert _scalar(w) == _scalar(g), f'{here}[{k}]'
        else:
            assert _scalar(want) == _scalar(got), here


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """Write a bag of N messages per topic (interleaved); return (dir, written, metadata)."""
    bag_dir = tmp_path_factory.mktemp('bags') / 'run1'
    written = {topic: [] for topic in TYPES}
    with BagWriter(bag_dir) as writer:
        for topic, type_name in TYPES.items():
            writer.add_topic(TopicInfo(topic, message_definition(type_name), QOS[topic]))
        for i in range(N):
            for k, (topic, make) in enumerate(MAKERS.items()):
                msg, t = make(i), T0 + i * 10_000_000 + k
                writer.write(topic, t, serialize_message(msg), publish_time_ns=t - 5,
                             sequence=i)
                written[topic].append((t, msg))
            if i % 10 == 9:
                writer.flush()
    metadata = writer.close()  # closing twice is harmless
    return bag_dir, written, metadata


def test_layout_is_a_rosbag2_directory(bag):
    bag_dir, _, _ = bag
    assert sorted(os.listdir(bag_dir)) == ['metadata.yaml', 'run1_0.mcap']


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
    assert read_bag(bag_dir, topics=['/nothing']) == {}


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


@pytest.mark.parametrize('type_name', sorted(set(TYPES.values())))
def test_definition_means_what_rosbags_jazzy_store_means(type_name):
    definition = message_definition(type_name)
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    ours = get_typestore(Stores.EMPTY)
    ours.register(get_types_from_msg(definition.text, type_name))
    assert definition.type_hash == jazzy.hash_rihs01(type_name) == ours.hash_rihs01(type_name)
    assert (ours.generate_msgdef(type_name, ros_version=2)
            == jazzy.generate_msgdef(type_name, ros_version=2))
    assert definition.text.count('\nMSG: ') == len(set(definition.text.split('\nMSG: ')[1:]))


def test_definition_lists_each_dependency_once_in_rosbag2_order():
    text = message_definition('nav_msgs/msg/Odometry').text
    deps = [block.split('\n', 1)[0] for block in text.split('=' * 80 + '\nMSG: ')[1:]]
    assert deps == ['geometry_msgs/PoseWithCovariance', 'geometry_msgs/Pose',
                    'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                    'geometry_msgs/TwistWithCovariance', 'geometry_msgs/Twist',
                    'geometry_msgs/Vector3', 'std_msgs/Header', 'builtin_interfaces/Time']


@pytest.mark.parametrize('type_name, words', [
    ('geometry_msgs/Twist', 'not a message type name'),
    ('no_such_msgs/msg/Thing', "package 'no_such_msgs' not found"),
    ('geometry_msgs/msg/NoSuchType', 'cannot read message definition'),
])
def test_unknown_types_give_a_clear_error(type_name, words):
    with pytest.raises(MessageDefinitionError, match=words):
        message_definition(type_name)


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


def test_qos_profiles_round_trip_and_refuse_unknown_words():
    profiles = (QosProfile(), QosProfile('keep_all', 0, 'best_effort', 'transient_local',
                                         1, 2, 'manual_by_topic', INFINITE_NS, True))
    text = dump_qos_profiles(profiles)
    assert parse_qos_profiles(text) == profiles
    assert text.startswith('- history: keep_last\n  depth: 10\n  reliability: reliable\n')
    assert '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n' in text
    with pytest.raises(ValueError, match='reliability'):
        QosProfile(reliability='sometimes')
    with pytest.raises(ValueError, match='lacks'):
        parse_qos_profiles('- {history: keep_last}')


def test_read_bag_reports_a_missing_bag(tmp_path):
    with pytest.raises(BagReadError, match='cannot read bag'):
        read_bag(tmp_path / 'missing')

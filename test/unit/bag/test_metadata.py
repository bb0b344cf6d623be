"""The rosbag2 v9 description of a bag: its figures, its layout and its atomic file."""

import os

from p3at_nmpc.bag.metadata import (bag_metadata, dump_metadata, METADATA_FILE, TopicInfo,
                                    write_metadata_file)
from p3at_nmpc.bag.msgdefs import MessageDefinition
from p3at_nmpc.bag.qos import QosProfile
import pytest
import yaml

TWIST = MessageDefinition('geometry_msgs/msg/Twist', 'Vector3 linear\nVector3 angular\n',
                          'RIHS01_' + '1' * 64)
ODOM = MessageDefinition('nav_msgs/msg/Odometry', 'std_msgs/Header header\n',
                         'RIHS01_' + '2' * 64)
TOPICS = (TopicInfo('/cmd_vel', TWIST, (QosProfile(depth=3),)),
          TopicInfo('/odom', ODOM, (QosProfile(), QosProfile(reliability='best_effort'))),
          TopicInfo('/silent', TWIST))


def test_topic_info_takes_its_type_from_the_definition():
    assert TOPICS[0].type_name == 'geometry_msgs/msg/Twist'
    assert TOPICS[2].offered_qos == ()


def test_totals_times_and_topics_describe_the_messages():
    meta = bag_metadata('b_0.mcap', TOPICS, {'/cmd_vel': 5, '/odom': 2, '/ghost': 9},
                        start_ns=1_000, end_ns=4_500)
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == 7  # a topic not in the bag does not count
    assert meta['starting_time'] == {'nanoseconds_since_epoch': 1_000}
    assert meta['duration'] == {'nanoseconds': 3_500}
    assert meta['relative_file_paths'] == ['b_0.mcap']
    assert meta['files'] == [{'path': 'b_0.mcap', 'starting_time': meta['starting_time'],
                              'duration': meta['duration'], 'message_count': 7}]
    entries = meta['topics_with_message_count']
    assert [(e['topic_metadata']['name'], e['message_count']) for e in entries] == [
        ('/cmd_vel', 5), ('/odom', 2), ('/silent', 0)]
    odom = entries[1]['topic_metadata']
    assert odom == {'name': '/odom', 'type': 'nav_msgs/msg/Odometry',
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': [q.to_dict() for q in TOPICS[1].offered_qos],
                    'type_description_hash': 'RIHS01_' + '2' * 64}
    assert (meta['ros_distro'], meta['custom_data']) == ('jazzy', None)
    assert (meta['compression_format'], meta['compression_mode']) == ('', '')


def test_a_bag_without_messages_starts_and_lasts_zero():
    meta = bag_metadata('e_0.mcap', TOPICS, {}, start_ns=123, end_ns=456)
    assert meta['message_count'] == 0
    assert meta['starting_time'] == {'nanoseconds_since_epoch': 0}
    assert meta['duration'] == {'nanoseconds': 0}
    assert meta['files'][0]['message_count'] == 0


def test_the_file_holds_the_description_under_rosbag2_s_key(tmp_path):
    meta = bag_metadata('b_0.mcap', TOPICS, {'/cmd_vel': 1}, 10, 10)
    path = write_metadata_file(tmp_path, meta)
    assert path == os.path.join(tmp_path, METADATA_FILE)
    assert os.listdir(tmp_path) == [METADATA_FILE]  # the temporary file is gone
    assert yaml.safe_load((tmp_path / METADATA_FILE).read_text()) == {
        'rosbag2_bagfile_information': meta}
    # rosbag2 reads the keys in its own order; the dump keeps them as given
    keys = [line.split(':')[0] for line in dump_metadata(meta).splitlines()
            if line[:1] not in ('', ' ', '-')]
    assert keys == list(meta)
    assert keys[:2] == ['version', 'storage_identifier']


def test_rewriting_replaces_the_file_whole(tmp_path):
    write_metadata_file(tmp_path, bag_metadata('b_0.mcap', TOPICS, {'/cmd_vel': 9}, 0, 9))
    write_metadata_file(tmp_path, bag_metadata('b_0.mcap', TOPICS[:1], {'/cmd_vel': 1}, 0, 0))
    meta = yaml.safe_load((tmp_path / METADATA_FILE).read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 1 and len(meta['topics_with_message_count']) == 1


def test_a_missing_bag_directory_is_an_os_error_and_leaves_nothing(tmp_path):
    with pytest.raises(OSError):
        write_metadata_file(tmp_path / 'missing', bag_metadata('b_0.mcap', (), {}, 0, 0))
    assert not (tmp_path / 'missing').exists()

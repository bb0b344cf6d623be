"""
Message definitions and RIHS01 hashes as rosbag2 stores them, from the installed interfaces.

``rosbags``' Jazzy type store is an independent statement of the same definitions: the text
we store must mean to it what its own store means, with the same hash.
"""

import os

from p3at_nmpc.bag.msgdefs import message_definition, MessageDefinitionError, SEPARATOR
import pytest
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from support.bag_samples import TYPES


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


def test_the_root_text_is_the_installed_msg_file_and_each_block_the_dependency_s():
    definition = message_definition('std_msgs/msg/Header')
    share = os.path.join(os.environ['AMENT_PREFIX_PATH'].split(os.pathsep)[0], 'share')
    with open(os.path.join(share, 'std_msgs', 'msg', 'Header.msg')) as f:
        header = f.read()
    with open(os.path.join(share, 'builtin_interfaces', 'msg', 'Time.msg')) as f:
        time = f.read()
    assert definition.text == f'{header}\n{SEPARATOR}MSG: builtin_interfaces/Time\n{time}'
    assert (definition.type_name, definition.encoding) == ('std_msgs/msg/Header', 'ros2msg')
    assert definition.type_hash.startswith('RIHS01_') and len(definition.type_hash) == 71


def test_a_type_without_dependencies_is_its_own_text_and_definitions_are_cached():
    twist = message_definition('geometry_msgs/msg/Twist')
    vector = message_definition('geometry_msgs/msg/Vector3')
    assert 'MSG: ' not in vector.text
    assert twist.text.count(SEPARATOR) == 1 and 'MSG: geometry_msgs/Vector3' in twist.text
    assert message_definition('geometry_msgs/msg/Twist') is twist
    assert twist.type_hash != vector.type_hash


@pytest.mark.parametrize('type_name, words', [
    ('geometry_msgs/Twist', 'not a message type name'),
    ('geometry_msgs/msg/Twist/extra', 'not a message type name'),
    ('no_such_msgs/msg/Thing', "package 'no_such_msgs' not found"),
    ('geometry_msgs/msg/NoSuchType', 'cannot read message definition'),
])
def test_unknown_types_give_a_clear_error(type_name, words):
    with pytest.raises(MessageDefinitionError, match=words) as err:
        message_definition(type_name)
    assert '\n' not in str(err.value)
    assert isinstance(err.value, LookupError)

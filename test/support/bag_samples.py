"""
A bag of real CDR messages (serialized by rclpy) written by our writer, for the bag tests.

Four topics of the system's types, ``N`` messages each, interleaved and flushed in groups,
each topic with its own offered QoS; :func:`assert_same` compares a decoded message (from
``rosbags`` or ``mcap_ros2``) field by field with the rclpy original.
"""

from __future__ import annotations

import os
import struct
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from p3at_nmpc.bag.metadata import TopicInfo
from p3at_nmpc.bag.msgdefs import message_definition
from p3at_nmpc.bag.qos import QosProfile
from p3at_nmpc.bag.writer import BagWriter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2, PointField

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


def _twist(i: int) -> Twist:
    msg = Twist()
    msg.linear.x = 0.01 * i
    msg.angular.z = -0.5 + 1e-3 * i
    return msg


def _odometry(i: int) -> Odometry:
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


def _landmarks(i: int) -> PointCloud2:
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


def _diagnostics(i: int) -> DiagnosticArray:
    status = DiagnosticStatus(level=bytes([i % 3]), name=f'nmpc_controller: solver {i}',
                              message='ok', hardware_id='p3at')
    status.values = [KeyValue(key='solve_time_ms', value=f'{0.1 * i:.3f}'),
                     KeyValue(key='status', value='Solve_Succeeded')]
    msg = DiagnosticArray(status=[status, DiagnosticStatus(name='second')])
    msg.header.stamp.sec = i
    return msg


MAKERS = {'/cmd_vel': _twist, '/ground_truth/odom': _odometry,
          '/sensors/landmarks': _landmarks, '/diagnostics': _diagnostics}


def write_sample_bag(bag_dir: str | os.PathLike[str]
                     ) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, Any]]:
    """
    Write N messages per topic, interleaved, flushed every 10; return (written, metadata).

    Message ``i`` of the ``k``-th topic is logged at ``T0 + i * 10 ms + k`` and published
    5 ns before, with sequence number ``i``.
    """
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
    return written, metadata


def _scalar(value: Any) -> Any:
    if isinstance(value, (bytes, bytearray)) and len(value) == 1:  # a ROS 'byte'
        return value[0]
    return value.item() if hasattr(value, 'item') else value


def assert_same(expected: Any, actual: Any, where: str = 'msg') -> None:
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

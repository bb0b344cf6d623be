"""
A foreign node for the system tests: it publishes one message on a topic, at a rate or flat out.

Run as ``python -m support.publisher NAME TOPIC KIND SECONDS [--rate HZ] [--value V ...]
[--latched]``: node ``NAME`` publishes ``KIND`` (``twist``: linear.x, angular.z from
``--value``; ``bool``: ``--value`` 1 or 0) on ``TOPIC`` for ``SECONDS`` (once ``--readers``
subscriptions have matched), ``--rate`` times a second, or as fast as it can with ``--rate 0``;
it prints ``sent N`` and exits.  :func:`start` runs it beside the nodes under test.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Sequence

from geometry_msgs.msg import Twist
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool


def start(name: str, topic: str, kind: str, seconds: float, rate: float = 50.0,
          value: Sequence[float] = (), latched: bool = False,
          readers: int = 1) -> subprocess.Popen:
    """
    Start the publisher as a process (its output, ``sent N``, on its stdout).

    It begins once ``readers`` subscriptions have matched (at most 10 s).
    """
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(Path(__file__).parents[1]),
                                         env.get('PYTHONPATH', '')])
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    cmd = [sys.executable, '-m', 'support.publisher', name, topic, kind, str(seconds),
           '--rate', str(rate), '--readers', str(readers)]
    cmd += ['--value', *map(str, value)] if value else []
    return subprocess.Popen(cmd + (['--latched'] if latched else []), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _message(kind: str, value: Sequence[float]) -> Twist | Bool:
    if kind == 'twist':
        msg = Twist()
        msg.linear.x, msg.angular.z = (list(value) + [0.0, 0.0])[:2]
        return msg
    return Bool(data=bool(value and value[0]))


def main() -> None:
    """Publish as the command line says."""
    parser = argparse.ArgumentParser()
    parser.add_argument('name')
    parser.add_argument('topic')
    parser.add_argument('kind', choices=['twist', 'bool'])
    parser.add_argument('seconds', type=float)
    parser.add_argument('--rate', type=float, default=50.0)
    parser.add_argument('--value', type=float, nargs='*', default=[])
    parser.add_argument('--latched', action='store_true')
    parser.add_argument('--readers', type=int, default=1)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node(args.name)
    msg = _message(args.kind, args.value)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=(DurabilityPolicy.TRANSIENT_LOCAL if args.latched
                                 else DurabilityPolicy.VOLATILE))
    pub = node.create_publisher(type(msg), args.topic, qos)
    deadline = time.monotonic() + 10.0
    while pub.get_subscription_count() < args.readers and time.monotonic() < deadline:
        time.sleep(0.05)
    sent, end = 0, time.monotonic() + args.seconds
    while time.monotonic() < end:
        pub.publish(msg)
        sent += 1
        if args.rate > 0.0:
            time.sleep(1.0 / args.rate)
    print(f'sent {sent}', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()

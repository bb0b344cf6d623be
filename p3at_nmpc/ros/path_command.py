"""
``p3at path send``: give a running controller a route, as a planner would (one nav_msgs/Path).

The route is the command line's points (``x,y`` or ``x,y,yaw``; a point without a heading
points along the route), a path file (``--file``, YAML or CSV:
:mod:`p3at_nmpc.app.path_file`), or nothing (``--empty``: the controller drops its route and
stops).  It goes out once on ``plan`` (``--topic``) under ``--namespace``, stamped now, in
``--frame`` (default: the file's ``frame_id``, else ``odom``), from a reliable transient-local
writer of depth 1 (a latched planner; ``--volatile``: a reliable volatile one).  The controller
nodes read both kinds (:func:`p3at_nmpc.ros.qos.subscribe_any_durability`).

The command waits up to ``--wait`` seconds for a subscriber that follows routes (a recorder,
which subscribes every topic, does not count: a plan sent as ``p3at launch`` starts would
otherwise reach the recorder only), and once one has matched, for the other readers already
discovered; then it publishes, waits up to ``--wait`` seconds more until every matched
reader has acknowledged the message, prints one line and exits.  Exit status: 0 delivered;
1 no subscriber (but a recorder) within ``--wait``, or not acknowledged; 2 bad input (one
line: an unreadable point or file, a bad name); 128 + N stopped by signal N (Ctrl-C: 130).
A point may start with a minus: ``-1,2`` is a point, not an option.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import re
import sys
import time

from nav_msgs.msg import Path as PathMsg
import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import NameValidationException
from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_full_topic_name import validate_full_topic_name
from rclpy.validate_namespace import validate_namespace

from .conversions import ODOM_FRAME, path_msg
from .qos import LATCHED, LATEST
from ..app import roster
from ..app.launcher import StopSignals
from ..app.path_file import parse_points, read_path_file
from ..config import ConfigError

__all__ = ['add_arguments', 'run', 'PATH_TYPE']

#: The type name of the route's topic, as the ROS graph reports it.
PATH_TYPE = 'nav_msgs/msg/Path'

#: After the first follower matched, how long the other readers discovered may take [s].
SETTLE = 1.0

#: How long a reader's node may stay unnamed in the graph before it counts as a follower [s].
UNNAMED = 3.0

#: Nodes that subscribe every topic but follow no route: ``p3at launch``'s and ``ros2 bag``'s.
RECORDERS = frozenset({roster.entry('recorder_node').node, 'rosbag2_recorder'})

#: What the ROS graph calls a node whose name it does not know yet.
UNKNOWN = '_UNKNOWN_'

_POLL = 0.02


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``p3at path``'s actions: ``send``."""
    actions = parser.add_subparsers(dest='action', required=True, metavar='ACTION')
    text = "publish one route (nav_msgs/Path) on a controller's plan topic"
    send = actions.add_parser('send', help=text, description=text)
    # '-1,2' is a point: only '-' followed by a letter (or '--') starts an option.
    send._negative_number_matcher = re.compile(r'^-\.?\d')
    send.add_argument('points', nargs='*', metavar='POINT', help='x,y or x,y,yaw [m, m, rad]')
    send.add_argument('--file', type=Path, default=None,
                      help='a path file (YAML or CSV) instead of points')
    send.add_argument('--empty', action='store_true',
                      help='send an empty path: the controller drops its route and stops')
    send.add_argument('--namespace', default='', metavar='NS',
                      help="the robot's namespace (as p3at launch)")
    send.add_argument('--topic', default='plan', help='topic (default plan; relative names '
                                                      'resolve under --namespace)')
    send.add_argument('--frame', default=None,
                      help=f"header.frame_id (default: the file's frame_id, else {ODOM_FRAME})")
    send.add_argument('--volatile', action='store_true',
                      help='a volatile writer (default: transient local, as a latched planner)')
    send.add_argument('--wait', type=float, default=10.0, metavar='SECONDS',
                      help='seconds to wait for a subscriber (a recorder does not count), '
                           'then for the acknowledgements (default 10)')


def _node_name() -> str:
    return f'p3at_path_send_{os.getpid()}'


def _namespace(text: str) -> str:
    return '/' + text.strip('/') if text.strip('/') else ''


def _check_names(args: argparse.Namespace) -> None:
    """Refuse a bad ``--namespace`` or ``--topic`` with one line (ConfigError)."""
    namespace = _namespace(args.namespace)
    try:
        validate_namespace(namespace or '/')
    except NameValidationException as err:
        raise ConfigError(f'--namespace {args.namespace!r}: {_first_line(err)}') from None
    try:
        validate_full_topic_name(expand_topic_name(args.topic, _node_name(), namespace or '/'))
    except (NameValidationException, ValueError) as err:
        raise ConfigError(f'--topic {args.topic!r}: {_first_line(err)}') from None


def _first_line(err: Exception) -> str:
    """Return rclpy's message of a bad name as one line (without rcl's source position)."""
    text = str(err).strip().splitlines()[0].split(', at /')[0].rstrip(':')
    return text or type(err).__name__


def _route(args: argparse.Namespace) -> tuple[np.ndarray, str]:
    """Return the poses and frame to send (ConfigError with one line)."""
    given = [name for name, on in (('POINT', bool(args.points)), ('--file', args.file),
                                   ('--empty', args.empty)) if on]
    if len(given) != 1:
        raise ConfigError('give POINTs, --file FILE or --empty' if not given else
                          f'give one of POINTs, --file and --empty, not {" and ".join(given)}')
    if not (math.isfinite(args.wait) and args.wait >= 0.0):
        raise ConfigError(f'--wait {args.wait:g}: expected seconds >= 0')
    _check_names(args)
    frame = ODOM_FRAME
    if args.empty:
        poses = np.zeros((0, 3))
    elif args.file is not None:
        poses, frame = read_path_file(args.file)
        if not len(poses):
            raise ConfigError(f'{args.file}: the file holds no poses (--empty sends an empty '
                              'path)')
    else:
        poses = parse_points(args.points)
    return poses, args.frame if args.frame is not None else frame


def run(args: argparse.Namespace) -> int:
    """Send the route; return the exit status of the module docstring."""
    with StopSignals() as signals:
        try:
            poses, frame = _route(args)
        except ConfigError as err:
            print(f'error: {err}', file=sys.stderr)
            return 2
        if signals.requested:
            return signals.exit_status
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            node = Node(_node_name(), namespace=_namespace(args.namespace),
                        start_parameter_services=False)
            publisher = node.create_publisher(PathMsg, args.topic,
                                              LATEST if args.volatile else LATCHED)
            return _send(node, publisher, poses, frame, args, signals)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()


def _readers(node: Node, topic: str, volatile: bool) -> dict[str, str]:
    """Return the discovered readers of ``topic`` this writer can match: gid -> node name."""
    found = {}
    for info in node.get_subscriptions_info_by_topic(topic):
        if info.topic_type != PATH_TYPE:
            continue
        if volatile and info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
            continue  # a volatile writer offers less than a transient-local reader asks
        name = info.node_name
        known = name and UNKNOWN not in name and UNKNOWN not in info.node_namespace
        found[str(info.endpoint_gid)] = (f'{info.node_namespace.rstrip("/")}/{name}'
                                         if known else '')
    return found


class _Readers:
    """The readers seen so far, and which of them follow routes (not a recorder)."""

    def __init__(self, node: Node, topic: str, volatile: bool) -> None:
        self.node, self.topic, self.volatile = node, topic, volatile
        self.names: dict[str, str] = {}
        self.seen: dict[str, float] = {}
        self.first_follower: float | None = None

    def update(self, now: float) -> None:
        self.names = _readers(self.node, self.topic, self.volatile)
        for gid in self.names:
            self.seen.setdefault(gid, now)
        if self.first_follower is None and self.followers(now):
            self.first_follower = now

    def followers(self, now: float) -> list[str]:
        """Return the readers that are no recorder (unnamed ones after :data:`UNNAMED`)."""
        return [gid for gid, name in self.names.items()
                if (name.rsplit('/', 1)[-1] not in RECORDERS if name
                    else now - self.seen[gid] >= UNNAMED)]

    def shown(self) -> str:
        names = sorted(set(filter(None, self.names.values())))
        return f' ({", ".join(names)})' if names else ''


def _wait_for_readers(publisher, readers: _Readers, wait: float, signals: StopSignals) -> bool:
    """Wait until a follower has matched, and the other readers discovered with it."""
    deadline = time.monotonic() + wait
    while not signals.requested:
        now = time.monotonic()
        matched = publisher.get_subscription_count()
        readers.update(now)
        if matched and readers.first_follower is not None and (
                matched >= len(readers.names) or now - readers.first_follower >= SETTLE):
            return True
        if now >= deadline:
            return False
        time.sleep(_POLL)
    return False


def _plural(count: int, word: str) -> str:
    return f'{count} {word}{"s" if count != 1 else ""}'


def _send(node: Node, publisher, poses: np.ndarray, frame: str, args: argparse.Namespace,
          signals: StopSignals) -> int:
    topic = publisher.topic_name
    readers = _Readers(node, topic, args.volatile)
    ready = _wait_for_readers(publisher, readers, args.wait, signals)
    if signals.requested:
        return signals.exit_status
    if not ready:
        only = (f' but a recorder{readers.shown()}' if publisher.get_subscription_count()
                else '')
        print(f'error: no subscriber on {topic}{only} within {args.wait:g} s (is a controller '
              'with trajectory.kind path running under this namespace?)', file=sys.stderr)
        return 1
    publisher.publish(path_msg(node.get_clock().now().to_msg(), poses, frame))
    patience = max(args.wait, 1.0)
    deadline = time.monotonic() + patience
    acked = False
    while not signals.requested and not acked:
        acked = publisher.wait_for_all_acked(Duration(seconds=0.1))
        if not acked and time.monotonic() >= deadline:
            break
    if signals.requested:
        return signals.exit_status
    readers.update(time.monotonic())
    what = 'an empty path (no route)' if not len(poses) else _plural(len(poses), 'pose')
    to = _plural(publisher.get_subscription_count(), 'subscription') + readers.shown()
    if not acked:
        print(f'error: {what} on {topic} was not acknowledged by every one of {to} within '
              f'{patience:g} s', file=sys.stderr)
        return 1
    print(f'p3at path send: {what} in frame {frame} on {topic}, acknowledged by {to}')
    return 0

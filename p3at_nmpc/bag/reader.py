"""
The project's independent bag reader: ``rosbags``, sharing no code with our writer.

Reports and tests read bags through this module, so that a bug in
:mod:`p3at_nmpc.bag.writer` cannot hide itself by being read back the same way.  Messages are
decoded with the type definitions stored in the bag (``rosbags`` checks them against the
stored RIHS01 hashes); the ROS 2 Jazzy type store serves a bag that stores none.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import get_typestore, Stores

__all__ = ['BagReadError', 'read_bag']


class BagReadError(Exception):
    """A bag that cannot be read; the message is one line."""


def read_bag(bag_dir: str | os.PathLike[str],
             topics: Iterable[str] | None = None) -> dict[str, list[tuple[int, Any]]]:
    """
    Return ``{topic: [(log_time_ns, message), ...]}`` of a rosbag2 bag, in log-time order.

    Messages are ``rosbags`` dataclasses with the ROS field names.  ``topics`` limits the
    result to those topic names; every selected topic is a key, also one without messages.
    """
    wanted = None if topics is None else set(topics)
    try:
        with AnyReader([Path(bag_dir)],
                       default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            connections = [c for c in reader.connections
                           if wanted is None or c.topic in wanted]
            out: dict[str, list[tuple[int, Any]]] = {c.topic: [] for c in connections}
            for connection, t_ns, raw in (reader.messages(connections=connections)
                                          if connections else ()):
                out[connection.topic].append((t_ns, reader.deserialize(raw, connection.msgtype)))
    except (AnyReaderError, OSError) as err:
        raise BagReadError(f'cannot read bag {os.fspath(bag_dir)}: {err}') from None
    return out

r"""
``python -m p3at_nmpc.ros.node_host``: several of the package's nodes in one process.

A fleet on a small machine: each node process costs its own Python interpreter, its CasADi
and its DDS participant (docs/performance.md, "A fleet in one world").  Here the nodes of a
robot -- or of several robots -- share one process, one rclpy context, one participant::

    python -m p3at_nmpc.ros.node_host \
        plant_node --ros-args --params-file p3at.yaml -r __ns:=/robot1 -- \
        ekf_node --ros-args --params-file p3at.yaml -r __ns:=/robot1 -- \
        dfl_node --ros-args --params-file p3at.yaml -r __ns:=/robot1

Each node is named by its executable (the roster's, docs/design.md section 3) followed by
its own ``--ros-args ... --``, exactly what it would be given alone: parameter files,
``-p``, remaps and ``__ns``, so that it has the same names, parameters and diagnostics as
in a process of its own.  The nodes of one namespace -- a robot -- share a
``SingleThreadedExecutor``; a robot's executor spins in a thread of its own
(:func:`~p3at_nmpc.ros.node_base.run_nodes`).  SIGINT, SIGTERM and SIGHUP stop every node:
each gives its last words (a controller's zero command, acknowledged) in the reverse order of
the command line, so a robot's controller before its plant.  A node whose callback raises
dies alone, as its own process would: its traceback, its last words, and the others run on
(the exit status is then 1).  ``p3at launch --process-per robot`` starts a robot so.
"""

from __future__ import annotations

from functools import partial
import sys
from typing import Callable

from rclpy.node import Node

from .node_base import run_nodes
from ..app import roster

__all__ = ['HostedNode', 'parse', 'main']

USAGE = ('usage: python -m p3at_nmpc.ros.node_host EXECUTABLE [--ros-args ... --] '
         '[EXECUTABLE [--ros-args ... --] ...]')


class HostedNode:
    """One node of the command line: its roster entry and its own ``--ros-args``."""

    def __init__(self, executable: str, ros_args: list[str]) -> None:
        """Look ``executable`` up in the roster (KeyError with the known ones)."""
        self.entry = roster.entry(executable)
        self.ros_args = ros_args

    @property
    def namespace(self) -> str:
        """Return the namespace its ``__ns`` remap gives ('' for none: the root)."""
        found = ''
        for flag, value in zip(self.ros_args, self.ros_args[1:]):
            if flag in ('-r', '--remap') and value.startswith('__ns:='):
                found = value[len('__ns:='):].strip('/')
        return found

    def factory(self) -> Callable[[], Node]:
        """Return what builds the node, with its arguments."""
        return partial(roster.load(self.entry.node_class), cli_args=self.ros_args)


def parse(args: list[str]) -> list[HostedNode]:
    """
    Split a command line (without the program) into its nodes.

    An executable starts a node; ``--ros-args`` opens its arguments and ``--`` (or the next
    ``--ros-args`` section's end, the end of the line) closes them.  ValueError if empty or
    if a word outside ``--ros-args`` names no executable.
    """
    nodes: list[HostedNode] = []
    inside = False
    for arg in args:
        if inside:
            if arg == '--':
                inside = False
            else:
                nodes[-1].ros_args.append(arg)
        elif arg == '--ros-args' and nodes:
            inside = True
            nodes[-1].ros_args.append(arg)
        else:
            try:
                nodes.append(HostedNode(arg, []))
            except KeyError as err:
                raise ValueError(err.args[0]) from None
    if not nodes:
        raise ValueError('no node to run')
    return nodes


def main(args: list[str] | None = None) -> None:
    """Run the nodes of the command line, an executor per namespace (exit status 2: usage)."""
    args = sys.argv if args is None else args
    try:
        nodes = parse(args[1:])
    except ValueError as err:
        print(f'error: {err}\n{USAGE}', file=sys.stderr)
        sys.exit(2)
    groups: dict[str, list[Callable[[], Node]]] = {}
    for node in nodes:
        groups.setdefault(node.namespace, []).append(node.factory())
    run_nodes(list(groups.values()), args[:1], [n.ros_args for n in nodes])


if __name__ == '__main__':
    main()

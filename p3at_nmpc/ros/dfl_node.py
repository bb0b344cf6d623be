"""
``dfl_node`` (node ``dfl_controller``): the DFL law (24) behind the controller topics.

See :mod:`p3at_nmpc.ros.controller_node` for the topics, the trajectory clock and the
odometry timeout, and :mod:`p3at_nmpc.control.dfl` for the law, the detour and their
parameters.
"""

from __future__ import annotations

from typing import Any

from .controller_node import ControllerNode
from .node_base import run_node
from ..app import roster

__all__ = ['DflNode', 'main']

ENTRY = roster.entry('dfl_node')


class DflNode(ControllerNode):
    """The DFL controller node."""

    def __init__(self, **kwargs: Any) -> None:
        """Build the node of the roster's ``dfl_node`` entry from its parameters."""
        super().__init__(ENTRY, **kwargs)


def main(args: list[str] | None = None) -> None:
    """Console script ``dfl_node``."""
    run_node(DflNode, args)


if __name__ == '__main__':
    main()

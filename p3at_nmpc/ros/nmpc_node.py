"""
``nmpc_node`` (node ``nmpc_controller``): the NMPC of (23) behind the controller topics.

See :mod:`p3at_nmpc.ros.controller_node` for the topics, the trajectory clock and the
odometry timeout, and :mod:`p3at_nmpc.control.nmpc` for the controller and its parameters.
"""

from __future__ import annotations

from typing import Any

from .controller_node import ControllerNode
from .node_base import run_node
from ..app import roster

__all__ = ['NmpcNode', 'main']

ENTRY = roster.entry('nmpc_node')


class NmpcNode(ControllerNode):
    """The NMPC controller node; it also publishes ``controller/predicted_path``."""

    def __init__(self, **kwargs: Any) -> None:
        """Build the node of the roster's ``nmpc_node`` entry from its parameters."""
        super().__init__(ENTRY, predicted_path=True, **kwargs)


def main(args: list[str] | None = None) -> None:
    """Console script ``nmpc_node``."""
    run_node(NmpcNode, args)


if __name__ == '__main__':
    main()

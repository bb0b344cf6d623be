"""
``nmpc_node`` (node ``nmpc_controller``): the NMPC of (23) behind the controller topics.

See :mod:`p3at_nmpc.ros.controller_node` for the topics, the trajectory clock and the
odometry timeout, and :mod:`p3at_nmpc.control.nmpc` for the controller and its parameters.
"""

from __future__ import annotations

from typing import Any

from .controller_node import ControllerNode
from .node_base import run_node
from ..control.nmpc import NmpcConfig, NmpcController

__all__ = ['NmpcNode', 'main']


class NmpcNode(ControllerNode):
    """The NMPC controller node; it also publishes ``controller/predicted_path``."""

    def __init__(self, **kwargs: Any) -> None:
        """Build the NMPC from the parameters (compiled once, cached)."""
        super().__init__('nmpc_controller', NmpcConfig, NmpcController.from_shared,
                         predicted_path=True, **kwargs)


def main(args: list[str] | None = None) -> None:
    """Console script ``nmpc_node``."""
    run_node(NmpcNode, args)


if __name__ == '__main__':
    main()

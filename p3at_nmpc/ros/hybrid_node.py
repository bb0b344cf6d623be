"""
``hybrid_node`` (node ``hybrid_controller``): DFL (24) in free space, NMPC (23) near obstacles.

See :mod:`p3at_nmpc.ros.controller_node` for the topics, the trajectory clock and the
odometry timeout, and :mod:`p3at_nmpc.control.hybrid` for the switching rule, the bumpless
transfer and their parameters (beside the NMPC's and the DFL's own).  It publishes
``controller/predicted_path`` while the NMPC runs; its diagnostics add ``mode``, the switch
counts and the time in each mode (:mod:`p3at_nmpc.loop.modes`).
"""

from __future__ import annotations

from typing import Any

from .controller_node import ControllerNode
from .node_base import run_node
from ..app import roster

__all__ = ['HybridNode', 'main']

ENTRY = roster.entry('hybrid_node')


class HybridNode(ControllerNode):
    """The hybrid controller node."""

    def __init__(self, **kwargs: Any) -> None:
        """Build the node of the roster's ``hybrid_node`` entry from its parameters."""
        super().__init__(ENTRY, predicted_path=True, **kwargs)


def main(args: list[str] | None = None) -> None:
    """Console script ``hybrid_node``."""
    run_node(HybridNode, args)


if __name__ == '__main__':
    main()

"""
``mhe_node`` (node ``mhe_estimator``): MHE localisation over ROS (docs/design.md, sections 3-4).

Topics, pairing and timing are those of :mod:`p3at_nmpc.ros.estimator_node`; the estimator
is :class:`p3at_nmpc.estimation.mhe.Mhe` (real-time iteration, or `solver: ipopt | fatrop`).
"""

from __future__ import annotations

from typing import Any

from .estimator_node import EstimatorNode
from .node_base import run_node
from ..app import roster

__all__ = ['MheNode', 'main']

ENTRY = roster.entry('mhe_node')


class MheNode(EstimatorNode):
    """The MHE behind ``cmd_vel``, ``sensors/*`` and ``odometry/filtered``."""

    def __init__(self, **kwargs: Any) -> None:
        """Build the node of the roster's ``mhe_node`` entry from its parameters."""
        super().__init__(ENTRY, **kwargs)


def main(args: list[str] | None = None) -> None:
    """Console script ``mhe_node``."""
    run_node(MheNode, args)


if __name__ == '__main__':
    main()

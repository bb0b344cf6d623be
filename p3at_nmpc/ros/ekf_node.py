"""
``ekf_node`` (node ``ekf_estimator``): EKF localisation over ROS (docs/design.md, sections 3-4).

The topics, pairing and timing are those of :mod:`p3at_nmpc.ros.estimator_node`; the filter
is :class:`p3at_nmpc.estimation.ekf.Ekf`.
"""

from __future__ import annotations

from typing import Any

from .estimator_node import EstimatorNode
from .node_base import run_node
from ..app import roster

__all__ = ['EkfNode', 'main']

ENTRY = roster.entry('ekf_node')


class EkfNode(EstimatorNode):
    """The EKF behind ``cmd_vel``, ``sensors/*`` and ``odometry/filtered``."""

    def __init__(self, **kwargs: Any) -> None:
        """Build the node of the roster's ``ekf_node`` entry from its parameters."""
        super().__init__(ENTRY, **kwargs)


def main(args: list[str] | None = None) -> None:
    """Console script ``ekf_node``."""
    run_node(EkfNode, args)


if __name__ == '__main__':
    main()

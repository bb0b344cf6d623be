"""
``ekf_node`` (node ``ekf_estimator``): EKF localisation over ROS (DESIGN sections 3-4).

The topics, pairing and timing are those of :mod:`p3at_nmpc.ros.estimator_node`; the filter
is :class:`p3at_nmpc.estimation.ekf.Ekf`.
"""

from __future__ import annotations

from .estimator_node import EstimatorNode
from .node_base import run_node
from ..estimation.ekf import Ekf, EkfConfig

__all__ = ['EkfNode', 'main']


class EkfNode(EstimatorNode):
    """The EKF behind ``cmd_vel``, ``sensors/*`` and ``odometry/filtered``."""

    def __init__(self) -> None:
        """Build the EKF from the parameters."""
        super().__init__('ekf_estimator', EkfConfig, Ekf)


def main(args: list[str] | None = None) -> None:
    """Console script ``ekf_node``."""
    run_node(EkfNode, args)


if __name__ == '__main__':
    main()

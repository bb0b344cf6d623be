"""What both controllers' nodes read besides the controller itself (DESIGN section 4)."""

from __future__ import annotations

from dataclasses import dataclass

from ..config import param

__all__ = ['LoopConfig']


@dataclass(frozen=True)
class LoopConfig:
    """
    The control loop around a controller: the base of NmpcConfig and DflConfig.

    The simulation ignores these fields; the controller nodes
    (:mod:`p3at_nmpc.ros.controller_node`) use them.
    """

    odom_timeout: float = param(
        0.5, 'odometry/filtered older than this (node clock) or none yet: command zero '
        'velocity [s]', lo=0.0, lo_open=True, hi=60.0)

"""What both controllers' nodes read besides the controller itself (DESIGN section 4)."""

from __future__ import annotations

from dataclasses import dataclass

from ..config import ConfigError, param

__all__ = ['LoopConfig']


@dataclass(frozen=True)
class LoopConfig:
    """
    The control loop around a controller: the base of NmpcConfig and DflConfig.

    The controller nodes (:mod:`p3at_nmpc.ros.controller_node`) use these fields;
    :class:`~.supervision.SupervisedController` uses the tracking-error bounds wherever it
    runs (the simulation runs a bare controller unless it is given one).
    """

    odom_timeout: float = param(
        0.5, 'odometry/filtered older than this (node clock) or none yet: command zero '
        'velocity [s]', lo=0.0, lo_open=True, hi=60.0)
    tracking_error_warn: float = param(
        0.5, 'warn when the estimate stays farther than this from the nominal reference for '
        'tracking_error_time [m]; 0: off', lo=0.0, hi=1000.0)
    tracking_error_stop: float = param(
        1.0, 'stop (zero velocity, ERROR) when the estimate stays farther than this from the '
        'nominal reference for tracking_error_time, until it is back below '
        'tracking_error_warn [m]; 0: off', lo=0.0, hi=1000.0)
    tracking_error_time: float = param(
        3.0, 'how long the tracking error must stay above a bound to warn or stop [s]',
        lo=0.0, hi=3600.0)
    latency_compensation: bool = param(
        True, 'predict the estimate from its stamp (the sensor sample) to the control tick '
        'with (1) under the commands sent since; false: take it as the pose at the tick')

    def __post_init__(self) -> None:
        """Check that the stop bound is not below the warning bound."""
        if self.tracking_error_warn and self.tracking_error_stop and \
                self.tracking_error_stop < self.tracking_error_warn:
            raise ConfigError(
                f"parameter 'tracking_error_stop' = {self.tracking_error_stop:g} is below "
                f"'tracking_error_warn' = {self.tracking_error_warn:g}: allowed 0 (off) or "
                'at least tracking_error_warn')

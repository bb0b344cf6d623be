"""
What the controllers' perception reads: how obstacles are found in a scan and tracked.

One dataclass, :class:`PerceptionConfig`, serves both halves:
:mod:`p3at_nmpc.perception.extraction` (clusters and circles in one scan) and
:mod:`p3at_nmpc.perception.tracking` (tracks over scans).  The defaults suit the simulated
SICK LMS200 (:mod:`p3at_nmpc.perception.laser`: 361 rays over 180 deg, 0.01 m range noise,
8 m range, 10 Hz), P3-AT speeds (at most 0.7 m/s), walking people (about 1.2 m/s) and
obstacles of radius 0.1 to 1.0 m; ``test/unit/perception`` measures what they achieve.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from ..config import ConfigError, param

__all__ = ['PerceptionConfig']


@dataclass(frozen=True)
class PerceptionConfig:
    """Obstacle extraction from the laser scan and tracking of what it finds."""

    from_scan: bool = param(True, 'find obstacles in the laser scan (sensors.scan.enabled on '
                            'the plant) and avoid them beside the configured ones',
                            name='obstacles.from_scan')
    max_range: float = param(
        8.0, 'returns farther than this are not used to find obstacles [m] (the LMS200 reaches '
        '8 m; far clusters have few points)', name='obstacles.scan.max_range', lo=0.1, hi=100.0)
    range_sigma: float = param(
        0.01, "the laser's range noise, standard deviation [m]: the 3 sigma term of the "
        'breakpoint detector and the unit of the wall test', name='obstacles.scan.range_sigma',
        lo=1e-4, hi=1.0)
    breakpoint_lambda: float = param(
        math.radians(10.0), "the adaptive breakpoint detector's lambda [rad] (Borges & Aldon "
        '2004): the shallowest incidence at which consecutive returns still belong to one '
        'surface; smaller splits more', name='obstacles.scan.breakpoint_lambda', lo=0.01,
        hi=1.5)
    min_points: int = param(
        4, 'clusters with fewer returns are ignored (a 0.15 m radius at 6 m spans 5 rays of '
        '0.5 deg)', name='obstacles.scan.min_points', lo=3, hi=1000)
    radius_min: float = param(0.05, 'fitted circles smaller than this are refused [m]',
                              name='obstacles.scan.radius_min', lo=0.0, lo_open=True, hi=10.0)
    radius_max: float = param(1.2, 'fitted circles larger than this are refused [m] (walls '
                              'fit large circles)', name='obstacles.scan.radius_max', lo=0.0,
                              lo_open=True, hi=100.0)
    fit_tolerance: float = param(
        0.03, 'a circle whose RMS distance to its cluster exceeds this is refused [m] (a '
        'corner, two objects in one cluster)', name='obstacles.scan.fit_tolerance', lo=0.0,
        lo_open=True, hi=1.0)
    wall_sigmas: float = param(
        4.5, 'wall test: a cluster is a circle only if the circle leaves a residual sum of '
        "squares smaller than the best straight line's by at least (this range_sigma)^2; "
        'else it is a wall and gives none (walls measured: at most 3.0; larger misses more '
        'small far discs)', name='obstacles.scan.wall_sigmas', lo=0.0, hi=100.0)
    gate: float = param(
        0.5, 'a detection joins the nearest track whose predicted centre is within this '
        'distance [m] (metric gate); else it starts a track', name='obstacles.scan.gate',
        lo=0.0, lo_open=True, hi=10.0)
    min_hits: int = param(3, 'a track is reported once it has this many detections (3: 0.3 s '
                          'at 10 Hz)', name='obstacles.scan.min_hits', lo=1, hi=1000)
    timeout: float = param(1.0, 'a track the laser looks at without finding it for this long '
                           'is dropped [s]', name='obstacles.scan.timeout', lo=0.0,
                           lo_open=True, hi=60.0)
    memory: float = param(
        5.0, "a standing obstacle out of the laser's view (beside or behind the robot that "
        'passed it, beyond the range used, hidden behind another) is remembered this long '
        'after it was last seen [s]; a moving one, timeout', name='obstacles.scan.memory',
        lo=0.0, hi=600.0)
    accel_sigma: float = param(
        1.0, 'process noise of the constant-velocity filter: white acceleration, standard '
        'deviation [m/s^2] (a walking person)', name='obstacles.scan.accel_sigma', lo=0.0,
        lo_open=True, hi=100.0)
    centre_sigma: float = param(
        0.03, "a detected centre's error, standard deviation [m] (measured on discs that "
        "hold still: 0.5 to 1.3 cm mean error from 1 to 6 m; a walking person's outline "
        'changes)', name='obstacles.scan.centre_sigma', lo=1e-4, hi=10.0)
    initial_speed_sigma: float = param(
        1.0, "a new track's velocity is zero with this standard deviation [m/s]",
        name='obstacles.scan.initial_speed_sigma', lo=0.0, lo_open=True, hi=100.0)
    min_speed: float = param(
        0.1, 'estimated speeds below this are reported as zero (a standing obstacle must not '
        'drift) [m/s]', name='obstacles.scan.min_speed', lo=0.0, hi=10.0)
    radius_window: int = param(
        20, "a track's radius is the mean of its last this many detected radii",
        name='obstacles.scan.radius_window', lo=1, hi=10000)
    merge_margin: float = param(
        0.2, "a perceived obstacle whose centre lies within a configured one's radius plus this "
        'is that obstacle, and dropped [m]', name='obstacles.scan.merge_margin', lo=0.0,
        hi=10.0)

    def __post_init__(self) -> None:
        """Refuse an empty radius interval (one-line :class:`ConfigError`)."""
        if self.radius_min >= self.radius_max:
            raise ConfigError(f"parameter 'obstacles.scan.radius_min' = {self.radius_min} must "
                              f"be below 'obstacles.scan.radius_max' = {self.radius_max}")

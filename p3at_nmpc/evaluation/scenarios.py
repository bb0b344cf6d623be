"""
Named scenarios: parameter overrides over ``config/p3at.yaml``, for ``p3at compare`` and tests.

A scenario is data -- a name, a description, overrides keyed by node name (``'/**'`` for the
shared parameters every node reads, ``'p3at_sim'`` for the simulation's transport) and a
duration -- so that the in-process study and the system over DDS run the very same world.
The scenarios of :data:`HARD_ESTIMATION` make localisation hard (landmarks out of range or
view, clutter, a large initial error, a failing drive) and compare the estimators.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping

__all__ = ['Scenario', 'SCENARIOS', 'HARD_ESTIMATION', 'flat']


@dataclass(frozen=True)
class Scenario:
    """A named set of parameter overrides, ``{node name or '/**': {ROS name: value}}``."""

    name: str
    description: str
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    duration: float = 140.0  # [s], as the independent reproduction
    #: Which cases ``p3at compare`` runs: ``paper`` (the four) or ``estimation`` (EKF, RTI
    #: MHE and converged MHE behind one controller: :data:`~.compare.ESTIMATION_CASES`).
    kind: str = 'paper'


def flat(scenario: Scenario) -> dict[str, Any]:
    """Return the overrides as one ROS-named mapping (every node takes what it declares)."""
    out: dict[str, Any] = {}
    for section in scenario.overrides.values():
        out.update(section)
    return out


_NO_OBSTACLE = {'obstacles.x': [], 'obstacles.y': [], 'obstacles.radius': [],
                'obstacles.epsilon': []}


def _off_origin() -> dict[str, Any]:
    """Return a wider circle off the origin, faster than the paper's, two obstacles on it."""
    cx, cy, radius = 1.5, -1.0, 3.0
    on = [(math.radians(130.0), 0.25), (math.radians(250.0), 0.5)]
    return {'trajectory.center': [cx, cy], 'trajectory.radius': radius,
            'trajectory.speed': 0.8,
            'obstacles.x': [round(cx + radius * math.cos(a), 4) for a, _ in on],
            'obstacles.y': [round(cy + radius * math.sin(a), 4) for a, _ in on],
            'obstacles.radius': [r for _, r in on], 'obstacles.epsilon': [],
            'initial_pose': [cx + radius + 0.3, cy, math.pi / 2 + 0.2],
            'initial_estimate': [cx + radius, cy, math.pi / 2]}


#: The plant's node name: the sensors and the faults are its parameters.
_PLANT = 'p3at_plant'


def _hard(name: str, description: str, overrides: Mapping[str, Mapping[str, Any]]) -> Scenario:
    """
    Return a scenario where estimation is hard, run 60 s (the transient matters).

    Every one shows a landmark at the start: an estimator localises from a sample that fixes
    the pose (the heading and one landmark at least), and until then the controller holds
    the robot (with landmarks only within 4 m none is in view at the start, and the robot
    never moves).
    """
    return Scenario(name, description, overrides, 60.0, 'estimation')


#: Where the MHE might pay: the paper's scenario with estimation made hard.
HARD_ESTIMATION = (
    _hard('range_limited', 'landmarks seen within 5 m and 90 degrees of the heading only: '
          'one in view 68 % of the time, none 32 %',
          {_PLANT: {'sensors.max_range': 5.0, 'sensors.field_of_view': math.pi}}),
    _hard('narrow_view', 'a 90 degree field of view: exactly one landmark in view',
          {_PLANT: {'sensors.field_of_view': math.pi / 2}}),
    _hard('clutter', 'a fifth of the returns clutter: half a wrong range, half a wrong id',
          {_PLANT: {'sensors.clutter': 0.2}}),
    _hard('large_initial_error', 'started 0.8 m, 0.6 m and 0.5 rad off the prior (chi-square '
          '12.5 against Sigma_0: kept, not re-initialised)',
          {'/**': {'initial_pose': [2.8, 0.6, math.pi / 2 + 0.5],
                   'initial_estimate': [2.0, 0.0, math.pi / 2]}}),
    _hard('failing_drive', 'the drive delivers half the commanded speed and 0.8 of the turn '
          'rate throughout', {_PLANT: {'faults.actuator_scale': [0.5, 0.8]}}),
)

SCENARIOS = {s.name: s for s in (
    Scenario('paper', 'config/p3at.yaml as shipped'),
    Scenario('paper_short_horizon',
             "the paper's simulation settings: T_H = 1 s (N = 10 of 0.1 s) at dt = 0.1 s",
             {'/**': {'dt': 0.1}, 'nmpc_controller': {'horizon_steps': 10, 'horizon_dt': 0.1}}),
    Scenario('real_robot', "the paper's real-robot sample time: sensors and control at "
             'dt = 0.25 s (the NMPC grid is 0.25 s already)', {'/**': {'dt': 0.25}}),
    Scenario('free_space', 'config/p3at.yaml without the obstacle', {'/**': _NO_OBSTACLE}),
    Scenario('figure_eight', 'a figure-eight of half-size 2 m at 0.5 m/s through the origin, '
             'no obstacle, started 0.3 m / 0.2 rad off',
             {'/**': {**_NO_OBSTACLE, 'trajectory.kind': 'figure_eight',
                      'initial_pose': [0.3, 0.0, 0.985], 'initial_estimate': [0.0, 0.0, 0.785]}}),
    Scenario('off_origin', 'a 3 m circle about (1.5, -1) at 0.8 m/s with obstacles of 0.25 m '
             'and 0.5 m on it, started 0.3 m / 0.2 rad off', {'/**': _off_origin()}),
    *HARD_ESTIMATION,
)}

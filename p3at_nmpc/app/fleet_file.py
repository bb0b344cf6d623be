"""
A fleet file: the robots ``p3at launch --fleet FILE`` starts in one world.

YAML, one mapping with a list ``robots``; each robot has

- ``namespace`` (required): its ROS namespace, a name such as ``robot1`` (letters, digits and
  underscores, not starting with a digit), distinct from the others';
- ``estimator``, ``controller``: its choice among the roster's (default: the launch's
  ``--estimator`` / ``--controller``);
- ``set``: a mapping ``NAME: VALUE`` (or ``NODE:NAME: VALUE``) with the meaning of ``--set``,
  for this robot's nodes only: its start pose, seed, trajectory or path, what it knows.

For example::

    robots:
      - {namespace: robot1, controller: nmpc, set: {initial_pose: [2.3, 0.0, 1.77], seed: 1}}
      - {namespace: robot2, controller: dfl, set: {initial_pose: [-2.3, 0.0, -1.37]}}

Every robot's plant and controller list the others in ``world.peers`` (one world: the plants
see and count one another, the controllers avoid one another) unless its ``set`` says
otherwise.  Anything else in the file is refused with one line that names it.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import re
from typing import Any, Sequence

import yaml

from . import roster
from .params import route_overrides
from ..config import ConfigError

__all__ = ['FleetRobot', 'read_fleet_file', 'NAMESPACE', 'robot_nodes', 'fleet_overrides',
           'Overrides', 'RECORDER']

#: A robot's namespace: one ROS name token.
NAMESPACE = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')
_KEYS = {'namespace', 'estimator', 'controller', 'set'}
#: The most robots one file may start (every one is three processes).
MAX_ROBOTS = 32


@dataclass(frozen=True)
class FleetRobot:
    """One robot of a fleet: namespace, estimator and controller keys, ``--set`` texts."""

    namespace: str
    estimator: str
    controller: str
    overrides: tuple[str, ...] = ()


def _robot(index: int, entry: Any, estimator: str, controller: str) -> FleetRobot:
    where = f'robots[{index}]'
    if not isinstance(entry, dict):
        raise ConfigError(f'{where} must be a mapping with a namespace, got {entry!r}')
    unknown = sorted(set(map(str, entry)) - _KEYS)
    if unknown:
        raise ConfigError(f'{where}: unknown keys {unknown} (known: {sorted(_KEYS)})')
    namespace = entry.get('namespace')
    if not isinstance(namespace, str) or not NAMESPACE.fullmatch(namespace):
        raise ConfigError(f'{where}: namespace {namespace!r} must be a name such as robot1 '
                          '(letters, digits, _; not starting with a digit)')
    chosen = {}
    for role, default in (('estimator', estimator), ('controller', controller)):
        key = entry.get(role, default)
        if key not in roster.choices(role):
            raise ConfigError(f'{where} ({namespace}): {role} {key!r} is not one of '
                              f'{list(roster.choices(role))}')
        chosen[role] = key
    settings = entry.get('set') or {}
    if not isinstance(settings, dict):
        raise ConfigError(f'{where} ({namespace}): set must be a mapping NAME: VALUE, got '
                          f'{settings!r}')
    overrides = tuple(f'{name}={json.dumps(value)}' for name, value in settings.items())
    return FleetRobot(namespace, chosen['estimator'], chosen['controller'], overrides)


def read_fleet_file(path: str | Path, estimator: str = 'mhe',
                    controller: str = 'nmpc') -> tuple[FleetRobot, ...]:
    """Read the fleet of ``path`` (module text); ConfigError with one line if it is wrong."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as err:
        raise ConfigError(f'--fleet {path}: {err.strerror or err}') from None
    except yaml.YAMLError as err:
        raise ConfigError(f'--fleet {path}: not YAML ({str(err).splitlines()[0]})') from None
    robots = data.get('robots') if isinstance(data, dict) else None
    if not isinstance(robots, list) or not robots:
        raise ConfigError(f'--fleet {path}: needs a non-empty list robots: [...]')
    if len(robots) > MAX_ROBOTS:
        raise ConfigError(f'--fleet {path}: {len(robots)} robots; at most {MAX_ROBOTS}')
    fleet = tuple(_robot(i, r, estimator, controller) for i, r in enumerate(robots))
    names = [r.namespace for r in fleet]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f'--fleet {path}: namespaces {twice} are given more than once')
    return fleet


def robot_nodes(robot: FleetRobot) -> list[str]:
    """Return the node names of a robot: plant, estimator, controller."""
    return ['p3at_plant', roster.chosen('estimator', robot.estimator).node,
            roster.chosen('controller', robot.controller).node]


#: ``overrides[RECORDER]`` the recorder's; ``overrides[namespace, node]`` a robot's node's.
Overrides = dict[Any, dict[str, Any]]
RECORDER = 'p3at_recorder'


def fleet_overrides(robots: Sequence[FleetRobot], assignments: list[str]) -> Overrides:
    """
    Route ``--set`` (and ``--path``) to every robot's nodes, then each robot's own ``set``.

    A ``NODE:NAME=VALUE`` for a node that a robot does not run skips that robot (another may
    run it); one that no robot runs, or a NAME no node has, is refused.  In a fleet each
    plant and each controller list the others in ``world.peers`` (one world, every robot
    avoided) unless the robot's ``set`` says otherwise.
    """
    every = sorted({RECORDER, *(n for r in robots for n in robot_nodes(r))})
    routed = {RECORDER: route_overrides(assignments, every)[RECORDER]}
    for robot in robots:
        nodes = robot_nodes(robot)
        mine = [a for a in assignments
                if ':' not in a.split('=')[0] or a.split(':')[0] in nodes]
        general = route_overrides(mine, [RECORDER, *nodes])
        peers = [r.namespace for r in robots if r is not robot]
        own = [f'world.peers={json.dumps(peers)}'] if len(robots) > 1 else []
        own = route_overrides(own + list(robot.overrides), nodes)
        for node in nodes:
            routed[robot.namespace, node] = {**general[node], **own[node]}
    return routed

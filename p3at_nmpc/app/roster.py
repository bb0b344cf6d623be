"""
The roster: every node of the package, its executable, role, configuration and core object.

One entry per node, read everywhere that needs the list (``setup.py`` writes its console
scripts out, for tools that read it as text; test/lint/test_layout.py holds it to this): the
process launcher and ``p3at launch`` (what to start, in which order to stop), the CLI's
``--estimator`` / ``--controller`` choices, ``p3at sim`` and ``p3at compare`` (what to build
in-process), the parameter tools (which node declares which parameter), the README's
parameter tables and ``launch/p3at_nmpc.launch.py``.  A new estimator or controller is one
entry here (and its core class and its node module).

Only the standard library is imported at module level: the layout test's check of
``setup.py`` imports it before the package's dependencies exist.  Classes are named as
``'module:Class'`` and imported when used (:func:`load`).
"""

from __future__ import annotations

from dataclasses import dataclass
import importlib
from typing import Any, Mapping

__all__ = ['Entry', 'ROSTER', 'CLI', 'SIMULATION_SECTIONS', 'SIMULATION', 'STOP_ORDER', 'entry',
           'by_node', 'choices', 'chosen', 'node_names', 'load', 'sections', 'build']

SHARED = 'p3at_nmpc.config:SharedConfig'
#: Where the robot's commands come from: the plant and the estimators read it alike.
COMMANDS = 'p3at_nmpc.loop.command_mux:CommandConfig'
#: What the controllers find in the laser scan: obstacles.from_scan, obstacles.scan.*.
PERCEPTION = 'p3at_nmpc.perception.config:PerceptionConfig'
#: The sections of a controller that reads the other robots (world.peers).
FLEET = ('p3at_nmpc.peers:PeersConfig',
         'p3at_nmpc.perception.peer_predictions:PredictionConfig')


@dataclass(frozen=True)
class Entry:
    """One node: its console script, node name, module, role and what it is made of."""

    executable: str  # console script (ros2 run p3at_nmpc EXECUTABLE)
    node: str  # node name
    role: str  # 'plant' | 'estimator' | 'controller' | 'recorder'
    sections: tuple[str, ...]  # its configuration classes, 'module:Class'; the last is its own
    key: str = ''  # its name on the command line (--estimator ekf), estimators and controllers
    core: str = ''  # the estimator or controller class, 'module:Class'
    own: int = 1  # how many of the last sections configure the core (the hybrid: 3)

    @property
    def own_sections(self) -> tuple[str, ...]:
        """Return the sections that configure the core object, its own last."""
        return self.sections[len(self.sections) - self.own:]

    @property
    def module(self) -> str:
        """Return the module whose ``main()`` runs the node."""
        return f'p3at_nmpc.ros.{self.executable}'

    @property
    def node_class(self) -> str:
        """Return the node's class, ``'module:Class'`` (``ekf_node``: ``EkfNode``)."""
        return self.module + ':' + ''.join(w.capitalize() for w in self.executable.split('_'))


ROSTER = (
    Entry('plant_node', 'p3at_plant', 'plant',
          (SHARED, 'p3at_nmpc.plant:PlantConfig', 'p3at_nmpc.perception.laser:LaserConfig',
           COMMANDS, 'p3at_nmpc.peers:PeersConfig', 'p3at_nmpc.plant:ClockConfig')),
    Entry('ekf_node', 'ekf_estimator', 'estimator',
          (SHARED, 'p3at_nmpc.loop.estimator_loop:EstimatorLoopConfig', COMMANDS,
           'p3at_nmpc.estimation.ekf:EkfConfig'), 'ekf', 'p3at_nmpc.estimation.ekf:Ekf'),
    Entry('mhe_node', 'mhe_estimator', 'estimator',
          (SHARED, 'p3at_nmpc.loop.estimator_loop:EstimatorLoopConfig', COMMANDS,
           'p3at_nmpc.estimation.mhe:MheConfig'), 'mhe', 'p3at_nmpc.estimation.mhe:Mhe'),
    Entry('nmpc_node', 'nmpc_controller', 'controller',
          (SHARED, 'p3at_nmpc.loop.control_loop:ControlLoopConfig', PERCEPTION, *FLEET,
           'p3at_nmpc.control.nmpc:NmpcConfig'), 'nmpc', 'p3at_nmpc.control.nmpc:NmpcController'),
    Entry('dfl_node', 'dfl_controller', 'controller',
          (SHARED, 'p3at_nmpc.loop.control_loop:ControlLoopConfig', PERCEPTION, *FLEET,
           'p3at_nmpc.control.dfl:DflConfig'), 'dfl', 'p3at_nmpc.control.dfl:DflController'),
    Entry('hybrid_node', 'hybrid_controller', 'controller',
          (SHARED, 'p3at_nmpc.loop.control_loop:ControlLoopConfig', PERCEPTION, *FLEET,
           'p3at_nmpc.control.nmpc:NmpcConfig', 'p3at_nmpc.control.dfl:DflConfig',
           'p3at_nmpc.control.hybrid:HybridConfig'), 'hybrid',
          'p3at_nmpc.control.hybrid:HybridController', own=3),
    Entry('recorder_node', 'p3at_recorder', 'recorder',
          (SHARED, 'p3at_nmpc.bag.recording:RecorderConfig')),
)

#: The user command: console script -> its ``main``.
CLI = ('p3at', 'p3at_nmpc.app.cli:main')

#: What the in-process simulation reads beside the nodes' parameters, under this name in a
#: parameter file (``/**/p3at_sim:``; no node has it): the shared world and the transport.
SIMULATION = 'p3at_sim'
SIMULATION_SECTIONS = (SHARED, 'p3at_nmpc.loop.transport:TransportConfig')

#: Roles in the order ``p3at launch`` stops them: the controller first (the robot stops), the
#: recorder last (the bag holds the end).
STOP_ORDER = ('controller', 'estimator', 'plant', 'recorder')


def entry(executable: str) -> Entry:
    """Return the entry of a console script (KeyError with the known ones)."""
    for e in ROSTER:
        if e.executable == executable:
            return e
    raise KeyError(f'unknown executable {executable!r}; known: '
                   + ', '.join(e.executable for e in ROSTER))


def by_node(node: str) -> Entry:
    """Return the entry of a node name (KeyError with the known ones)."""
    for e in ROSTER:
        if e.node == node:
            return e
    raise KeyError(f'unknown node {node!r}; known: ' + ', '.join(e.node for e in ROSTER))


def choices(role: str) -> tuple[str, ...]:
    """Return the command-line keys of the estimators or the controllers."""
    return tuple(e.key for e in ROSTER if e.role == role)


def chosen(role: str, key: str) -> Entry:
    """Return the estimator or controller called ``key`` on the command line."""
    for e in ROSTER:
        if e.role == role and e.key == key:
            return e
    raise KeyError(f'unknown {role} {key!r}; known: {", ".join(choices(role))}')


def node_names() -> tuple[str, ...]:
    """Return every node name."""
    return tuple(e.node for e in ROSTER)


def load(path: str) -> Any:
    """Import ``'module:Name'`` and return the object."""
    module, name = path.split(':')
    return getattr(importlib.import_module(module), name)


def sections(node: str) -> tuple[type, ...]:
    """Return the configuration classes that ``node`` declares (or :data:`SIMULATION`'s)."""
    paths = SIMULATION_SECTIONS if node == SIMULATION else by_node(node).sections
    return tuple(load(p) for p in paths)


def build(role: str, key: str, shared: Any, values: Mapping[str, Any] | None = None) -> Any:
    """
    Build the estimator or controller ``key`` from ROS-named parameter ``values``.

    Exactly what its node builds from the same parameters: ``p3at sim`` and ``p3at compare``
    run the objects the nodes run.  A controller is built by
    ``from_shared(own config, shared, *the other sections that configure it)``.
    """
    from ..config import from_values  # the package's own code: not at setup.py time
    e = chosen(role, key)
    configs = [from_values(load(p), values or {}) for p in e.own_sections]
    cls = load(e.core)
    if role == 'estimator':
        return cls(shared, configs[-1])
    return cls.from_shared(configs[-1], shared, *configs[:-1])

"""
The system that ``p3at launch`` starts, built in-process from the same parameters.

:func:`node_values` reads what each node of the system would receive (files, then
overrides); :func:`simulation` builds from those values exactly the objects the nodes build
-- the plant, the estimator and the controller named on the command line, each with its own
node's parameters, and the loops round them -- into one
:class:`~p3at_nmpc.loop.simulation.Simulation`, with the transport model of the
``p3at_sim`` section.  ``p3at sim`` and ``p3at compare`` run it.  :func:`fleet_simulation`
does the same for the robots of a fleet file in one world
(:class:`~p3at_nmpc.loop.simulation.Fleet`), each robot's nodes with the parameters
``p3at launch --fleet`` gives them (:func:`~.fleet_file.fleet_overrides`).
"""

from __future__ import annotations

import os
from typing import Any, Mapping, Sequence

from . import roster
from .fleet_file import fleet_overrides, FleetRobot, robot_nodes
from .params import route_overrides
from .params_file import load_parameters
from .path_file import offer_path_file
from ..config import from_values, SharedConfig
from ..loop.control_loop import ControlLoopConfig, path_follower, perception_loop
from ..loop.estimator_loop import EstimatorLoopConfig
from ..loop.simulation import Fleet, Simulation
from ..loop.transport import TransportConfig
from ..peers import PeersConfig
from ..perception.config import PerceptionConfig
from ..perception.laser import LaserConfig
from ..perception.peer_predictions import PredictionConfig
from ..plant import PlantConfig

__all__ = ['system_nodes', 'node_values', 'check_values', 'simulation', 'fleet_simulation']

PLANT = roster.entry('plant_node').node


def system_nodes(estimator: str, controller: str) -> list[str]:
    """Return the node names of the system (plant, estimator, controller) and ``p3at_sim``."""
    return [PLANT, roster.chosen('estimator', estimator).node,
            roster.chosen('controller', controller).node, roster.SIMULATION]


def node_values(paths: Sequence[str | os.PathLike[str]], estimator: str, controller: str,
                overrides: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """
    Return what each node of the system reads: the files' sections, then ``--set`` texts.

    Raises :class:`~p3at_nmpc.config.ConfigError` for an override no node takes.
    """
    nodes = system_nodes(estimator, controller)
    routed = route_overrides(overrides, nodes)
    return {n: load_parameters(paths, n, overrides=routed[n]) for n in nodes}


def check_values(values: Mapping[str, Mapping[str, Any]]) -> None:
    """Validate each node's values against every section it declares (ConfigError): no build."""
    for node, node_values_ in values.items():
        for cls in roster.sections(node):
            from_values(cls, node_values_)


def simulation(estimator: str, controller: str, values: Mapping[str, Mapping[str, Any]],
               duration: float, namespace: str = '') -> Simulation:
    """
    Build the in-process system from each node's parameter ``values`` (node name -> values).

    ``namespace`` is the robot's (it ranks the robot among its ``world.peers``).  Raises
    :class:`~p3at_nmpc.config.ConfigError` for a bad value, as the node would.
    """
    est = roster.chosen('estimator', estimator).node
    ctl = roster.chosen('controller', controller).node
    shared = from_values(SharedConfig, values[PLANT])
    estimator_shared = from_values(SharedConfig, values[est])
    controller_shared = from_values(SharedConfig, values[ctl])
    loop_config = from_values(ControlLoopConfig, values[ctl])
    sim = Simulation(
        shared,
        roster.build('controller', controller, controller_shared, values[ctl]),
        roster.build('estimator', estimator, estimator_shared, values[est]),
        duration=duration,
        plant_config=from_values(PlantConfig, values[PLANT]),
        loop_config=loop_config,
        estimator_config=from_values(EstimatorLoopConfig, values[est]),
        transport=from_values(TransportConfig, values.get(roster.SIMULATION, {})),
        estimator_shared=estimator_shared,
        follower=path_follower(loop_config, controller_shared),
        laser=from_values(LaserConfig, values[PLANT]),
        perception=perception_loop(from_values(PerceptionConfig, values[ctl]),
                                   controller_shared, from_values(PeersConfig, values[ctl]),
                                   from_values(PredictionConfig, values[ctl]), namespace))
    sim.plant.peers.config = from_values(PeersConfig, values[PLANT])
    if sim.loop.follower is not None and loop_config.path_file:
        offer_path_file(sim.loop, loop_config.path_file)
    return sim


def fleet_simulation(robots: Sequence[FleetRobot], paths: Sequence[str | os.PathLike[str]],
                     assignments: Sequence[str], duration: float) -> Fleet:
    """
    Build the robots of a fleet in one world, in-process, as ``p3at launch --fleet`` would.

    ``assignments`` are the ``--set`` texts for every robot (``p3at_sim:NAME=VALUE`` for
    the transport model, which all robots share); ConfigError for a bad one.
    """
    transport = [a for a in assignments if a.startswith(roster.SIMULATION + ':')]
    routed = fleet_overrides(robots, [a for a in assignments if a not in transport])
    simulated = route_overrides(transport, [roster.SIMULATION])[roster.SIMULATION]
    sims = {}
    for robot in robots:
        namespace = '/' + robot.namespace
        values = {node: load_parameters(paths, node, namespace, routed[robot.namespace, node])
                  for node in robot_nodes(robot)}
        values[roster.SIMULATION] = load_parameters(paths, roster.SIMULATION, namespace,
                                                    simulated)
        sims[robot.namespace] = simulation(robot.estimator, robot.controller, values,
                                           duration, robot.namespace)
    return Fleet(sims)

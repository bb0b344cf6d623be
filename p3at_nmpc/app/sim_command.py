"""``p3at sim``: one closed loop in-process (no ROS), from the same YAML the nodes read."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from .factory import make_controller, make_estimator
from .nodes import add_system_arguments, default_params_file, route_overrides
from .params_file import load_parameters
from ..config import ConfigError, from_values, SharedConfig
from ..loop.simulation import Simulation
from ..plant import PlantConfig

__all__ = ['add_arguments', 'run', 'simulate']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``p3at sim`` (DESIGN section 3)."""
    add_system_arguments(parser)
    parser.add_argument('--seed', type=int, default=None, help='plant noise seed')
    parser.add_argument('--duration', type=float, default=60.0, help='simulated seconds')
    parser.add_argument('--out', type=Path, default=Path('out/sim'))


def simulate(estimator: str, controller: str, params: Path, overrides: list[str],
             duration: float) -> Simulation:
    """Build the closed loop that ``p3at launch`` would run, in-process."""
    nodes = ['p3at_plant', f'{estimator}_estimator', f'{controller}_controller']
    routed = route_overrides(overrides, nodes)
    values = {n: load_parameters([params], n, overrides=routed[n]) for n in nodes}
    shared = from_values(SharedConfig, values['p3at_plant'])
    plant_config = from_values(PlantConfig, values['p3at_plant'])
    return Simulation(shared, make_controller(controller, shared, values[nodes[2]]),
                      make_estimator(estimator, shared, values[nodes[1]]),
                      duration=duration, plant_config=plant_config)


def run(args: argparse.Namespace) -> int:
    """Run, then write the figures and metrics into ``--out``."""
    overrides = list(args.overrides) + ([f'seed={args.seed}'] if args.seed is not None else [])
    try:
        sim = simulate(args.estimator, args.controller, args.params or default_params_file(),
                       overrides, args.duration)
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    result = sim.run()
    from ..report.figures import write_report  # matplotlib only when needed
    title = f'{args.estimator.upper()}-{args.controller.upper()} (in-process)'
    metrics = write_report(result, args.out, title, sim.shared)
    print(f'p3at sim: {title}, {args.duration:g} s, figures and metrics in {args.out}')
    print(json.dumps(metrics, indent=2))
    return 0

"""``p3at sim``: the system ``p3at launch`` runs, in-process (no ROS), from the same YAML."""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from .fleet_file import read_fleet_file
from .output import output_dir
from .params import add_system_arguments, default_params_file, system_overrides
from .system import fleet_simulation, node_values, simulation
from ..config import ConfigError
from ..evaluation.metrics import format_value, World
from ..report.bag_run import BagRun

__all__ = ['add_arguments', 'run']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``p3at sim`` (docs/design.md, section 3)."""
    add_system_arguments(parser)
    parser.add_argument('--seed', type=int, default=None, help='plant noise seed')
    parser.add_argument('--duration', type=float, default=60.0, help='simulated seconds')
    parser.add_argument('--out', type=Path, default=Path('out/sim'))
    parser.add_argument('--fleet', type=Path, default=None, metavar='FILE',
                        help='the robots of a fleet file (as p3at launch --fleet) in one world, '
                        'in-process; figures and metrics per robot in OUT/NAMESPACE, the '
                        'fleet report in OUT')


def run(args: argparse.Namespace) -> int:
    """Run, then write the figures and metrics into ``--out``."""
    if args.fleet is not None:
        return _run_fleet(args)
    try:
        overrides = system_overrides(args) + (
            [f'seed={args.seed}'] if args.seed is not None else [])
        values = node_values([args.params or default_params_file()], args.estimator,
                             args.controller, overrides)
        sim = simulation(args.estimator, args.controller, values, args.duration)
        out = output_dir(args.out)
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    result = sim.run()
    from ..report.figures import write_report  # matplotlib only when needed
    title = f'{args.estimator.upper()}-{args.controller.upper()} (in-process)'
    metrics = write_report(result, out, title, sim.shared)
    print(f'p3at sim: {title}, {args.duration:g} s, figures and metrics in {args.out}')
    for key, value in metrics.items():
        print(f'    {key:26s} {format_value(key, value)}')
    return 0


def _run_fleet(args: argparse.Namespace) -> int:
    """Run the fleet of ``--fleet`` in one world; write each robot's report and the fleet's."""
    try:
        robots = read_fleet_file(args.fleet, args.estimator, args.controller)
        overrides = system_overrides(args) + (
            [f'seed={args.seed}'] if args.seed is not None else [])
        fleet = fleet_simulation(robots, [args.params or default_params_file()], overrides,
                                 args.duration)
        out = output_dir(args.out)
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    results = fleet.run()
    from ..report.figures import write_report  # matplotlib only when needed
    from ..report.fleet import write_fleet_report
    runs = {}
    for robot in robots:
        sim, result = fleet.robots[robot.namespace], results[robot.namespace]
        title = f'{robot.namespace}: {robot.estimator.upper()}-{robot.controller.upper()}'
        write_report(result, output_dir(out / robot.namespace), title, sim.shared)
        runs[robot.namespace] = BagRun(result, World.from_config(sim.shared),
                                       {'plant': {'collisions': str(result.collisions),
                                                  **sim.plant.peers.values()}}, {})
    write_fleet_report(runs, out, f'fleet of {len(robots)} (in-process)')
    print(f'p3at sim: {len(robots)} robots in one world, {args.duration:g} s, reports in '
          f'{args.out}')
    print(open(out / 'fleet.md').read(), end='')
    return 0

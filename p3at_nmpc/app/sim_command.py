"""``p3at sim``: the system ``p3at launch`` runs, in-process (no ROS), from the same YAML."""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from .output import output_dir
from .params import add_system_arguments, default_params_file, system_overrides
from .system import node_values, simulation
from ..config import ConfigError
from ..evaluation.metrics import format_value

__all__ = ['add_arguments', 'run']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``p3at sim`` (docs/design.md, section 3)."""
    add_system_arguments(parser)
    parser.add_argument('--seed', type=int, default=None, help='plant noise seed')
    parser.add_argument('--duration', type=float, default=60.0, help='simulated seconds')
    parser.add_argument('--out', type=Path, default=Path('out/sim'))


def run(args: argparse.Namespace) -> int:
    """Run, then write the figures and metrics into ``--out``."""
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

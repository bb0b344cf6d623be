"""``p3at report BAG_DIR``: the figures and metrics of a recorded run (no rclpy)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from ..bag.reader import BagReadError
from ..config import ConfigError
from ..report import report_bag

__all__ = ['add_arguments', 'run']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``p3at report`` (docs/design.md, section 3)."""
    parser.add_argument('bag', type=Path, metavar='BAG_DIR', help='a rosbag2 (MCAP) directory')
    parser.add_argument('--out', type=Path, default=Path('out/report'))
    parser.add_argument('--namespace', default='', help="the robot's namespace, e.g. robot1")
    parser.add_argument('--title', default=None, help='default: the bag directory name')


def run(args: argparse.Namespace) -> int:
    """Rebuild the run, write its report into ``--out`` and print its metrics."""
    try:
        values = report_bag(args.bag, args.out, args.namespace, args.title)
    except (BagReadError, ConfigError) as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    print(f'p3at report: {args.bag}, figures and metrics in {args.out}')
    print(json.dumps(values, indent=2))
    return 0

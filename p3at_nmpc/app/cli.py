"""
The ``p3at`` command: launch, sim, path, compare, report, bench, bag-repair.

Each subcommand (docs/design.md, section 3) lives in its own module and is imported only
when it runs, so that ``p3at report`` and ``p3at sim`` do not load rclpy.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ['main']

#: Subcommand -> (module, help).  Each module has ``add_arguments(parser)`` and ``run(args)``.
SUBCOMMANDS = {
    'launch': ('p3at_nmpc.ros.launch', 'run the system over real DDS: plant, estimator, '
                                       'controller and recorder as separate processes'),
    'sim': ('p3at_nmpc.app.sim_command', 'run one closed loop in-process (no ROS), seeded'),
    'path': ('p3at_nmpc.ros.path_command', 'send a running controller a route (nav_msgs/Path '
                                           'on its plan topic)'),
    'compare': ('p3at_nmpc.evaluation.compare',
                "the paper's four cases and the hybrid over N seeds, in-process"),
    'report': ('p3at_nmpc.app.report_command', 'figures and metrics of a recorded bag'),
    'bench': ('p3at_nmpc.app.bench_command', 'per-step solve times beside their baselines'),
    'bag-repair': ('p3at_nmpc.bag.repair', 'recover a bag whose recorder was killed'),
}


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and run the subcommand; return its exit status."""
    parser = argparse.ArgumentParser(prog='p3at', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((a for a in argv if not a.startswith('-')), None)
    for name, (module, text) in SUBCOMMANDS.items():
        sub_parser = sub.add_parser(name, help=text, description=text)
        if name == chosen:
            importlib.import_module(module).add_arguments(sub_parser)
    args = parser.parse_args(argv)
    status = importlib.import_module(SUBCOMMANDS[args.command][0]).run(args)
    return int(status or 0)


if __name__ == '__main__':
    sys.exit(main())

"""
``p3at launch``: the whole system over real DDS, recorded, then reported.

Starts ``recorder_node``, ``plant_node``, the chosen estimator and the chosen controller as
separate processes (or, ``--process-per robot``, a robot's nodes in one process:
:mod:`p3at_nmpc.ros.node_host`) with one parameter file (plus ``--set`` overrides), waits
until every node reports on ``/diagnostics``, runs for ``--duration`` seconds, stops the
nodes in a safe order (controller first, so the robot stops; recorder last, so the bag holds
the end), and writes the report beside the bag: ``OUT/bag/``, ``OUT/*.png``, ``OUT/metrics.json``,
``OUT/logs/``.  This is a stand-in for ``ros2 launch`` where ROS 2 is installed from PyPI;
``launch/p3at_nmpc.launch.py`` is the same system for a full ROS 2 install.

The parameter file, the overrides and the output directory are checked before anything
starts.  SIGINT (Ctrl-C), SIGTERM and SIGHUP stop the nodes in the same safe order, and a
second signal does not interrupt that; the nodes also stop themselves should the launcher be
killed with -9 (:data:`~p3at_nmpc.app.launcher.PARENT_PID_ENV`).  Exit status: 0 the run
went through and gave metrics; 1 a node failed to start or stopped during the run, or the
run gave no usable metrics; 2 refused before starting (one line says why); 128 + N stopped
by signal N (130 SIGINT, 143 SIGTERM, 129 SIGHUP) with every node stopped and the bag
closed, and no report.
"""

from __future__ import annotations

import argparse
from datetime import datetime, timezone
from pathlib import Path
import sys
import time
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
import yaml

from ..app import roster
from ..app.fleet_file import (fleet_overrides, FleetRobot, Overrides, read_fleet_file, RECORDER,
                              robot_nodes)
from ..app.launcher import (Interrupted, NodeGroup, NodeSpec, PROCESS_PER, ros_environment,
                            share_processes, StopSignals)
from ..app.output import output_dir
from ..app.params import add_system_arguments, default_params_file, node_specs, system_overrides
from ..app.params_file import load_parameters
from ..config import ConfigError, validate_value

__all__ = ['add_arguments', 'run']

#: The order in which the nodes are stopped: the controller first, the recorder last.
STOP_ORDER = tuple(e.executable for role in roster.STOP_ORDER for e in roster.ROSTER
                   if e.role == role)


#: What ``--only`` may name: the roles of the roster.
PARTS = ('recorder', 'plant', 'estimator', 'controller')


def _parts(text: str) -> tuple[str, ...]:
    """Parse ``--only``: a comma-separated, non-empty subset of :data:`PARTS`."""
    parts = tuple(p.strip() for p in text.split(',') if p.strip())
    unknown = [p for p in parts if p not in PARTS]
    if not parts or unknown:
        raise argparse.ArgumentTypeError(f'{text!r}: name some of {", ".join(PARTS)}')
    return parts


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``p3at launch`` (docs/design.md, section 3)."""
    add_system_arguments(parser)
    parser.add_argument('--duration', type=float, default=60.0,
                        help='seconds to run once every node is up (default 60)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output directory (default out/run-UTCTIME)')
    parser.add_argument('--namespace', default='', help='run the whole system under /NAME')
    parser.add_argument('--only', type=_parts, default=PARTS, metavar='PARTS',
                        help='start only these parts, comma-separated, of ' + ', '.join(PARTS)
                        + ' (default all): one robot across two hosts, e.g. --only plant on '
                        'the robot and --only estimator,controller,recorder on the base '
                        'station; the report needs the recorder')
    parser.add_argument('--fleet', type=Path, default=None, metavar='FILE',
                        help='start the robots of a fleet file in one world, each in its '
                             'namespace (see p3at_nmpc/app/fleet_file.py); one recorder, one '
                             'bag, one report per robot and one of the fleet')
    parser.add_argument('--process-per', choices=PROCESS_PER, default='node',
                        help='node: every node a process of its own (default); robot: the '
                             'plant, estimator and controller of a robot share one process '
                             '(an executor per robot: a fleet on a small machine, see '
                             'docs/performance.md); fleet: every robot in one process. The '
                             'recorder keeps its own')
    parser.add_argument('--startup-timeout', type=float, default=180.0,
                        help='seconds to wait for every node (the first NMPC build compiles C)')
    parser.add_argument('--no-report', action='store_true', help='record only')


class _Monitor:
    """Watches ``/diagnostics`` in the launcher process to know which nodes are up."""

    def __init__(self, signals: StopSignals) -> None:
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node('p3at_launch_monitor')
        self.signals = signals
        #: By fully qualified node name (the statuses' hardware_id): key/values, and
        #: (level, message).
        self.latest: dict[str, dict[str, str]] = {}
        self.status: dict[str, tuple[bytes, str]] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id.endswith('/' + status.name):
                self.latest[status.hardware_id] = {kv.key: kv.value for kv in status.values}
                self.status[status.hardware_id] = (status.level, status.message)

    def spin(self, seconds: float) -> None:
        """Spin for ``seconds``, or until a stop signal arrives."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not self.signals.requested:
            rclpy.spin_once(self.node, timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown()


def _progress(monitor: _Monitor, elapsed: float, duration: float,
              robots: Sequence[FleetRobot]) -> str:
    head = f'  t = {elapsed:5.1f} / {duration:.0f} s   '
    if len(robots) > 1:
        plants = [monitor.latest.get(_fqn(r.namespace, 'p3at_plant'), {}) for r in robots]
        return (head + f'{len(robots)} robots   collisions '
                f'{sum(int(p.get("collisions", 0)) for p in plants)}   robot collisions '
                f'{sum(int(p.get("robot_collisions", 0)) for p in plants) // 2}  ')
    robot = robots[0]
    controller = roster.chosen('controller', robot.controller).node
    plant = monitor.latest.get(_fqn(robot.namespace, 'p3at_plant'), {})
    ctrl = monitor.latest.get(_fqn(robot.namespace, controller), {})
    return (head + f'robot at ({plant.get("x", "?")}, {plant.get("y", "?")})   {controller} '
            f'{ctrl.get("status", "?")}, {ctrl.get("solve_time_ms", "?")} ms   collisions '
            f'{plant.get("collisions", "?")}  ')


def _fqn(namespace: str, node: str) -> str:
    """Return the fully qualified name of ``node`` in ``namespace`` ('' for none)."""
    return f'/{namespace}/{node}' if namespace else f'/{node}'


def _robots(args: argparse.Namespace) -> tuple[FleetRobot, ...]:
    """Return the robots to start: the fleet file's, or one (``--namespace``)."""
    if args.fleet is None:
        return (FleetRobot(args.namespace.strip('/'), args.estimator, args.controller),)
    if args.namespace:
        raise ConfigError('--fleet and --namespace exclude each other: the fleet file names '
                          "each robot's namespace")
    return read_fleet_file(args.fleet, args.estimator, args.controller)


def _specs(robots: Sequence[FleetRobot], params: Path, overrides: Overrides,
           bag_dir: Path) -> list[NodeSpec]:
    """Return the recorder (in the one robot's namespace, or at the root) and every node."""
    recorder = dict(overrides[RECORDER], output=str(bag_dir))
    single = robots[0].namespace if len(robots) == 1 else ''
    specs = [NodeSpec('recorder_node', [params], recorder, namespace=single)]
    for robot in robots:
        for node in robot_nodes(robot):
            specs.append(NodeSpec(roster.by_node(node).executable, [params],
                                  overrides[robot.namespace, node],
                                  namespace=robot.namespace))
    return specs


def _check_parameters(params: Path, overrides: Overrides, robots: Sequence[FleetRobot]
                      ) -> None:
    """Read the parameter file as each node will and check every value (ConfigError)."""
    single = robots[0].namespace if len(robots) == 1 else ''
    checks = [(RECORDER, single, overrides[RECORDER])]
    checks += [(node, r.namespace, overrides[r.namespace, node]) for r in robots
               for node in robot_nodes(r)]
    for node, namespace, node_overrides in checks:
        values = load_parameters([params], node, namespace or '/', node_overrides)
        for name, spec in node_specs(node).items():
            if name in values:
                validate_value(spec, values[name])


def _prepare(args: argparse.Namespace
             ) -> tuple[Path, Path, tuple[FleetRobot, ...], Overrides]:
    """
    Check everything that can be checked before a node starts; create the output directory.

    Return the parameter file, the output directory, the robots and the overrides per node;
    raise :class:`ConfigError` with one line otherwise.
    """
    params = args.params or default_params_file()
    robots = _robots(args)
    stamp = datetime.now(timezone.utc).strftime('%Y%m%d-%H%M%S')
    out = (args.out or Path('out') / f'run-{stamp}').resolve()
    bag_dir = out / 'bag'
    if bag_dir.exists() and not (bag_dir.is_dir() and not any(bag_dir.iterdir())):
        raise ConfigError(f'{bag_dir} exists and is not an empty directory; choose another '
                          '--out')
    overrides = fleet_overrides(robots, system_overrides(args))
    _check_parameters(params, overrides, robots)

    def plain(values: dict[str, Any]) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
    (output_dir(out) / 'launch.yaml').write_text(yaml.safe_dump({
        'robots': [{'namespace': r.namespace, 'estimator': r.estimator,
                    'controller': r.controller,
                    'overrides': {n: plain(overrides[r.namespace, n]) for n in robot_nodes(r)}}
                   for r in robots],
        'recorder': plain(overrides[RECORDER]), 'params': str(params),
        'duration': args.duration, 'process_per': args.process_per}))
    return params, out, robots, overrides


def run(args: argparse.Namespace) -> int:
    """Run the system; return the exit status of the module docstring."""
    with StopSignals() as signals:
        try:
            params, out, robots, overrides = _prepare(args)
        except ConfigError as err:
            print(f'error: {err}', file=sys.stderr)
            return 2
        if signals.requested:
            return signals.exit_status
        return _launch(args, params, out, robots, overrides, signals)


def _launch(args: argparse.Namespace, params: Path, out: Path,
            robots: tuple[FleetRobot, ...], overrides: Overrides, signals: StopSignals) -> int:
    """Start the nodes, run, stop them in order, then report."""
    bag_dir = out / 'bag'
    env = ros_environment()
    what = (f'{robots[0].estimator.upper()} + {robots[0].controller.upper()}'
            if len(robots) == 1 else f'a fleet of {len(robots)} robots')
    print(f'p3at launch: {what} over DDS '
          f'(ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}), '
          f'params {params}, output {out}')
    monitor = _Monitor(signals)
    status = 0
    with NodeGroup(out / 'logs', env) as group:
        specs = [s for s in _specs(robots, params, overrides, bag_dir)
                 if roster.entry(s.executable).role in args.only]
        for process in share_processes(specs, args.process_per):
            group.start(process)
        wanted = {_fqn(s.namespace, s.node_name) for s in specs}
        start = time.monotonic()
        while not wanted <= set(monitor.latest) and not group.failed() \
                and not signals.requested:
            if time.monotonic() - start > args.startup_timeout:
                break
            monitor.spin(0.2)
        missing = wanted - set(monitor.latest)
        if (missing or group.failed()) and not signals.requested:
            for node in group.failed():
                print(f'\nerror: {node.name} exited with status {node.process.returncode}:\n'
                      + node.output()[-2000:], file=sys.stderr)
            if missing:
                print(f'error: no diagnostics from {", ".join(sorted(missing))} after '
                      f'{time.monotonic() - start:.0f} s (logs in {out / "logs"})',
                      file=sys.stderr)
            status = 1
        elif not signals.requested:
            print(f'  every node is up after {time.monotonic() - start:.1f} s; '
                  f'running {args.duration:g} s (Ctrl-C stops early)')
            status = _run_for(args.duration, monitor, group, robots)
        codes = group.stop(first=STOP_ORDER)  # a second signal is ignored: it cannot cut this
    monitor.close()
    bad = {name: code for name, code in codes.items() if code not in (0, None)}
    if bad:
        print(f'warning: nodes exited with {bad}; logs in {out / "logs"}', file=sys.stderr)
    recorder = _fqn(robots[0].namespace if len(robots) == 1 else '', RECORDER)
    level, message = monitor.status.get(recorder, (DiagnosticStatus.OK, ''))
    if level == DiagnosticStatus.ERROR:
        print(f'warning: the recorder reported: {message}', file=sys.stderr)
    if 'recorder' in args.only:
        print(f'  bag: {bag_dir}')
    if signals.requested:
        print(f'  stopped by {signals.name}: every node stopped, the bag is closed; '
              f'p3at report {bag_dir} writes its report')
        return signals.exit_status
    if 'recorder' not in args.only:
        return status  # nothing recorded here: the recording host reports
    if status == 0 and not args.no_report:
        try:
            with signals.interruptible():
                status = _report(bag_dir, out, robots)
        except Interrupted:
            print(f'  stopped by {signals.name} during the report; the bag is complete')
            return signals.exit_status
    return status


def _run_for(duration: float, monitor: _Monitor, group: NodeGroup,
             robots: Sequence[FleetRobot]) -> int:
    """Run until ``duration`` passes, a node dies or a stop signal; show progress as it goes."""
    start = time.monotonic()
    tty = sys.stdout.isatty()
    shown = -10.0
    while (elapsed := time.monotonic() - start) < duration and not monitor.signals.requested:
        monitor.spin(0.5)
        if tty or elapsed - shown >= 10.0:
            shown = elapsed
            line = _progress(monitor, elapsed, duration, robots)
            sys.stdout.write('\r' + line if tty else line + '\n')
            sys.stdout.flush()
        if group.failed():
            names = ', '.join(n.name for n in group.failed())
            print(f'\nerror: {names} stopped during the run', file=sys.stderr)
            return 1
    if monitor.signals.requested:
        print(f'\n  {monitor.signals.name}: stopping every node, the controller first')
    elif tty:
        print()
    return 0


#: Metrics without which a run says nothing: no reference or no estimate was recorded.
USABLE_METRICS = ('tracking_rms_m', 'localisation_position_mm')


def _report(bag_dir: Path, out: Path, robots: Sequence[FleetRobot]) -> int:
    """
    Write the report; return 1 (with one line saying why) if it has no usable metrics.

    One robot: its report in ``out``.  A fleet: each robot's in ``out/NAMESPACE`` and the
    fleet's (:func:`~p3at_nmpc.report.fleet.fleet_report`) in ``out``.
    """
    from ..bag.reader import BagReadError
    from ..report import report_bag  # matplotlib only when a report is asked for
    from ..report.fleet import fleet_report
    status = 0
    try:
        for robot in robots:
            where = out / robot.namespace if len(robots) > 1 else out
            metrics = report_bag(bag_dir, where, namespace=robot.namespace,
                                 title=f'{robot.estimator.upper()}-{robot.controller.upper()} '
                                       f'over DDS' + (f' ({robot.namespace})'
                                                      if robot.namespace else ''))
            status = max(status, _print_metrics(metrics, where, robot.namespace))
        if len(robots) > 1:
            summary = fleet_report(bag_dir, out, [r.namespace for r in robots])
            print(f'  the fleet: {out / "fleet.md"}, robot collisions '
                  f'{summary["robot_collisions"]}')
            for pair in summary['pairs']:
                print(f'    {pair["pair"][0]} - {pair["pair"][1]}: least distance '
                      f'{pair["min_distance_m"]:.3f} m')
    except BagReadError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    return status


def _print_metrics(metrics: dict[str, Any], out: Path, namespace: str) -> int:
    """Print a robot's headline figures; 1 (with one line saying why) if none are usable."""
    from ..evaluation.metrics import format_value
    print(f'  figures and metrics{" of " + namespace if namespace else ""}: {out}')
    headline = ('tracking_rms_m', 'path_rms_m', 'free_space_rms_m', 'localisation_position_mm',
                'localisation_theta_mrad', 'nees_mean', 'min_clearance_m', 'collisions',
                'compute_mean_ms', 'compute_p99_ms', 'compute_max_ms', 'deadline_misses',
                'stalled')
    for key in headline:
        if key in metrics:
            print(f'    {key:26s} {format_value(key, metrics[key])}')
    missing = [key for key in USABLE_METRICS if metrics.get(key) is None]
    if missing:
        print(f'error: the run gave no usable metrics ({", ".join(missing)} None): the bag '
              'holds no tracked reference or no estimate; did the estimator localise? '
              f'(logs in {out / "logs"})', file=sys.stderr)
        return 1
    return 0

"""
``p3at launch``: the whole system over real DDS, recorded, then reported.

Starts ``recorder_node``, ``plant_node``, the chosen estimator and the chosen controller as
separate processes with one parameter file (plus ``--set`` overrides), waits until every
node reports on ``/diagnostics``, runs for ``--duration`` seconds, stops the nodes in a safe
order (controller first, so the robot stops; recorder last, so the bag holds the end), and
writes the report beside the bag: ``OUT/bag/``, ``OUT/*.png``, ``OUT/metrics.json``,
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
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
import yaml

from ..app import roster
from ..app.launcher import Interrupted, NodeGroup, NodeSpec, ros_environment, StopSignals
from ..app.output import output_dir
from ..app.params import (add_system_arguments, default_params_file, node_specs,
                          route_overrides, system_overrides)
from ..app.params_file import load_parameters
from ..config import ConfigError, validate_value

__all__ = ['add_arguments', 'run']

#: The order in which the nodes are stopped: the controller first, the recorder last.
STOP_ORDER = tuple(e.executable for role in roster.STOP_ORDER for e in roster.ROSTER
                   if e.role == role)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``p3at launch`` (docs/design.md, section 3)."""
    add_system_arguments(parser)
    parser.add_argument('--duration', type=float, default=60.0,
                        help='seconds to run once every node is up (default 60)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output directory (default out/run-UTCTIME)')
    parser.add_argument('--namespace', default='', help='run the whole system under /NAME')
    parser.add_argument('--startup-timeout', type=float, default=180.0,
                        help='seconds to wait for every node (the first NMPC build compiles C)')
    parser.add_argument('--no-report', action='store_true', help='record only')


class _Monitor:
    """Watches ``/diagnostics`` in the launcher process to know which nodes are up."""

    def __init__(self, namespace: str, signals: StopSignals) -> None:
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node('p3at_launch_monitor')
        self.signals = signals
        self.prefix = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
        self.latest: dict[str, dict[str, str]] = {}
        self.status: dict[str, tuple[bytes, str]] = {}  # node name -> (level, message)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == self.prefix + status.name:
                self.latest[status.name] = {kv.key: kv.value for kv in status.values}
                self.status[status.name] = (status.level, status.message)

    def spin(self, seconds: float) -> None:
        """Spin for ``seconds``, or until a stop signal arrives."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not self.signals.requested:
            rclpy.spin_once(self.node, timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown()


def _progress(monitor: _Monitor, elapsed: float, duration: float, controller: str) -> str:
    plant = monitor.latest.get('p3at_plant', {})
    ctrl = monitor.latest.get(controller, {})
    return (f'  t = {elapsed:5.1f} / {duration:.0f} s   robot at ({plant.get("x", "?")}, '
            f'{plant.get("y", "?")})   {controller} {ctrl.get("status", "?")}, '
            f'{ctrl.get("solve_time_ms", "?")} ms   collisions {plant.get("collisions", "?")}  ')


def _specs(args: argparse.Namespace, params: Path, overrides: dict[str, dict[str, Any]],
           bag_dir: Path) -> list[NodeSpec]:
    executables = ['recorder_node', 'plant_node',
                   roster.chosen('estimator', args.estimator).executable,
                   roster.chosen('controller', args.controller).executable]
    specs = []
    for exe in executables:
        values = dict(overrides.get(roster.entry(exe).node, {}))
        if exe == 'recorder_node':
            values['output'] = str(bag_dir)
        specs.append(NodeSpec(exe, [params], values, namespace=args.namespace))
    return specs


def _check_parameters(params: Path, overrides: dict[str, dict[str, Any]],
                      namespace: str) -> None:
    """Read the parameter file as each node will and check every value (ConfigError)."""
    for node, node_overrides in overrides.items():
        values = load_parameters([params], node, namespace or '/', node_overrides)
        for name, spec in node_specs(node).items():
            if name in values:
                validate_value(spec, values[name])


def _prepare(args: argparse.Namespace) -> tuple[Path, Path, dict[str, dict[str, Any]]]:
    """
    Check everything that can be checked before a node starts; create the output directory.

    Return the parameter file, the output directory and the overrides per node; raise
    :class:`ConfigError` with one line otherwise.
    """
    params = args.params or default_params_file()
    stamp = datetime.now(timezone.utc).strftime('%Y%m%d-%H%M%S')
    out = (args.out or Path('out') / f'run-{stamp}').resolve()
    bag_dir = out / 'bag'
    if bag_dir.exists() and not (bag_dir.is_dir() and not any(bag_dir.iterdir())):
        raise ConfigError(f'{bag_dir} exists and is not an empty directory; choose another '
                          '--out')
    estimator = roster.chosen('estimator', args.estimator).node
    controller = roster.chosen('controller', args.controller).node
    overrides = route_overrides(system_overrides(args),
                                ['p3at_recorder', 'p3at_plant', estimator, controller])
    _check_parameters(params, overrides, args.namespace)
    (output_dir(out) / 'launch.yaml').write_text(yaml.safe_dump({
        'estimator': args.estimator, 'controller': args.controller, 'params': str(params),
        'overrides': {n: {k: list(v) if isinstance(v, tuple) else v for k, v in o.items()}
                      for n, o in overrides.items()},
        'duration': args.duration, 'namespace': args.namespace}))
    return params, out, overrides


def run(args: argparse.Namespace) -> int:
    """Run the system; return the exit status of the module docstring."""
    with StopSignals() as signals:
        try:
            params, out, overrides = _prepare(args)
        except ConfigError as err:
            print(f'error: {err}', file=sys.stderr)
            return 2
        if signals.requested:
            return signals.exit_status
        return _launch(args, params, out, overrides, signals)


def _launch(args: argparse.Namespace, params: Path, out: Path,
            overrides: dict[str, dict[str, Any]], signals: StopSignals) -> int:
    """Start the nodes, run, stop them in order, then report."""
    bag_dir = out / 'bag'
    estimator = roster.chosen('estimator', args.estimator).node
    controller = roster.chosen('controller', args.controller).node
    env = ros_environment()
    print(f'p3at launch: {args.estimator.upper()} + {args.controller.upper()} over DDS '
          f'(ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}), '
          f'params {params}, output {out}')
    monitor = _Monitor(args.namespace, signals)
    status = 0
    with NodeGroup(out / 'logs', env) as group:
        for spec in _specs(args, params, overrides, bag_dir):
            group.start(spec)
        wanted = {'p3at_recorder', 'p3at_plant', estimator, controller}
        start = time.monotonic()
        while set(monitor.latest) < wanted and not group.failed() and not signals.requested:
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
            status = _run_for(args.duration, monitor, group, controller)
        codes = group.stop(first=STOP_ORDER)  # a second signal is ignored: it cannot cut this
    monitor.close()
    bad = {name: code for name, code in codes.items() if code not in (0, None)}
    if bad:
        print(f'warning: nodes exited with {bad}; logs in {out / "logs"}', file=sys.stderr)
    level, message = monitor.status.get('p3at_recorder', (DiagnosticStatus.OK, ''))
    if level == DiagnosticStatus.ERROR:
        print(f'warning: the recorder reported: {message}', file=sys.stderr)
    print(f'  bag: {bag_dir}')
    if signals.requested:
        print(f'  stopped by {signals.name}: every node stopped, the bag is closed; '
              f'p3at report {bag_dir} writes its report')
        return signals.exit_status
    if status == 0 and not args.no_report:
        try:
            with signals.interruptible():
                status = _report(bag_dir, out, args)
        except Interrupted:
            print(f'  stopped by {signals.name} during the report; the bag is complete')
            return signals.exit_status
    return status


def _run_for(duration: float, monitor: _Monitor, group: NodeGroup, controller: str) -> int:
    """Run until ``duration`` passes, a node dies or a stop signal; show progress as it goes."""
    start = time.monotonic()
    tty = sys.stdout.isatty()
    shown = -10.0
    while (elapsed := time.monotonic() - start) < duration and not monitor.signals.requested:
        monitor.spin(0.5)
        if tty or elapsed - shown >= 10.0:
            shown = elapsed
            line = _progress(monitor, elapsed, duration, controller)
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


def _report(bag_dir: Path, out: Path, args: argparse.Namespace) -> int:
    """Write the report; return 1 (with one line saying why) if it has no usable metrics."""
    from ..bag.reader import BagReadError
    from ..evaluation.metrics import format_value
    from ..report import report_bag  # matplotlib only when a report is asked for
    try:
        metrics = report_bag(bag_dir, out, namespace=args.namespace,
                             title=f'{args.estimator.upper()}-{args.controller.upper()} over DDS')
    except BagReadError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    print(f'  figures and metrics: {out}')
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

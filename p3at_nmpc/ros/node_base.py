"""
What every p3at_nmpc node shares: parameters from config dataclasses, diagnostics, main().

A node lists its configuration sections (config dataclasses from the core); this base
declares one ROS parameter per field with a :class:`ParameterDescriptor`, validates the
start-up values (a bad one raises :class:`ConfigError`, which :func:`run_node` prints as one
line before exiting with status 2), warns by name about parameters in the YAML that nobody
declared (typos), validates runtime changes through the set-parameters callback (a refused
change keeps the running value), and publishes one ``DiagnosticStatus`` named after the node
on ``/diagnostics`` every second.
"""

from __future__ import annotations

import difflib
import gc
import os
import signal
import sys
import threading
import traceback
from typing import Any, Callable, Iterable, Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import (Executor, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor, TimeoutException)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions

from .graph import namesakes
from ..app.launcher import PARENT_PID_ENV, STOP_SIGNALS
from ..app.params_file import check_ros_arguments
from ..config import ConfigError, from_values, param_specs, ParamSpec, validate_value
from ..loop.status import Status

__all__ = ['ConfiguredNode', 'RosLog', 'level_byte', 'run_node', 'run_nodes', 'OK', 'WARN',
           'ERROR', 'STALE']

#: The longest a stop signal, or the death of the launcher, waits for the spin to see it [s].
SPIN_PERIOD = 0.1
#: How long a stopping node waits for rclpy to destroy it before it exits anyway [s].
DESTROY_TIMEOUT = 3.0

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE

#: Parameters that rclpy or ROS tooling declare themselves.
_FOREIGN_PARAMETERS = {'use_sim_time', 'start_type_description_service', 'qos_overrides'}


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """
    Return the ROS descriptor of a config field: description, allowed range, read-only flag.

    Types are dynamic so that ``dt: 1`` in YAML is accepted for a float; the values are
    checked by :func:`p3at_nmpc.config.validate_value`, whose message names the range.
    """
    return ParameterDescriptor(
        name=spec.ros_name, description=spec.description, dynamic_typing=True,
        additional_constraints=('allowed ' + spec.range_text() +
                                ('' if spec.runtime else '; fixed while the node runs')))


def _plain(value: Any) -> Any:
    """Return a parameter value as plain Python (array.array and lists become tuples)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return tuple(value)


def level_byte(level: int | bytes) -> bytes:
    """Return a status level as ``DiagnosticStatus`` holds it (a byte), from a loop's int."""
    return level if isinstance(level, bytes) else bytes([level])


class RosLog:
    """
    The :class:`~p3at_nmpc.loop.status.Log` of a core loop inside a node: the node's logger.

    A throttled warning (``every`` seconds) is throttled per call site in the loop, as rclpy
    throttles per call site in a node.
    """

    def __init__(self, node: Node) -> None:
        """Log through ``node``'s logger, throttled on ``node``'s clock."""
        self._node = node
        self._last: dict[tuple[str, int], int] = {}

    def info(self, text: str) -> None:
        """Log an informational line."""
        self._node.get_logger().info(text)

    def warning(self, text: str, every: float = 0.0) -> None:
        """Log a warning, at most once per ``every`` seconds for its call site."""
        if every > 0.0:
            caller = sys._getframe(1)
            site = (caller.f_code.co_filename, caller.f_lineno)
            now = self._node.get_clock().now().nanoseconds
            last = self._last.get(site)
            if last is not None and 0 <= now - last < every * 1e9:
                return
            self._last[site] = now
        self._node.get_logger().warning(text)


class ConfiguredNode(Node):
    """
    A node whose parameters are the fields of core config dataclasses.

    ``sections`` maps a key to ``(config class, ROS name prefix)``.  The current config of a
    section is :meth:`config`; subclasses override :meth:`on_config_changed` to apply an
    accepted runtime change and :meth:`diagnostic_values` to fill the diagnostics.
    """

    def __init__(self, node_name: str, sections: Mapping[str, tuple[type, str]],
                 **kwargs: Any) -> None:
        """Declare and validate every parameter of every section (ConfigError if bad)."""
        super().__init__(node_name, **kwargs)
        self._sections = dict(sections)
        self._specs: dict[str, tuple[str, ParamSpec]] = {}
        self._configs: dict[str, Any] = {}
        for key, (cls, prefix) in self._sections.items():
            values = {}
            for spec in param_specs(cls, prefix):
                default = spec.default if spec.default != () else None
                value = self.declare_parameter(spec.ros_name, default, _descriptor(spec)).value
                values[spec.ros_name] = validate_value(spec, _plain(value))
                self._specs[spec.ros_name] = (key, spec)
            self._configs[key] = from_values(cls, values, prefix)
        self._warn_unknown_parameters()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._namesakes = 1
        self._published_level = OK
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diagnostics_timer = self.create_timer(1.0, self.publish_diagnostics)

    def create_publisher(self, *args: Any, **kwargs: Any) -> Publisher:
        """
        Create a publisher without rclpy's default QoS event handlers, unless given others.

        rclpy gives every publisher and subscription two event handlers (incompatible QoS and
        type, each logging a warning) that the executor walks in Python at every wake-up: at
        the plant's 100 Hz they were 40 % of its executor's time (``docs/performance.md``).
        A mismatch is still reported, by the subscription's side: this package's
        subscriptions keep theirs, and so do other tools' (rclcpp's and rclpy's defaults).
        """
        kwargs.setdefault('event_callbacks', PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)

    def config(self, key: str) -> Any:
        """Return the current (validated) configuration of section ``key``."""
        return self._configs[key]

    def on_config_changed(self, key: str, config: Any) -> None:
        """Apply an accepted runtime change of section ``key`` (default: nothing to do)."""

    def check_config(self, key: str, config: Any) -> str | None:
        """Return why a proposed runtime config cannot be applied, or None (default: fine)."""
        return None

    def diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """Return ``(level, message, values)`` for this node's diagnostic status."""
        return OK, 'running', {}

    def publish_diagnostics(self) -> None:
        """Publish this node's status on ``/diagnostics`` (called every second)."""
        self.publish_status(Status(*self.diagnostic_values()))

    def publish_if_raised(self) -> None:
        """Publish the status at once if it has risen to ERROR since the last publication."""
        if self._published_level != ERROR and level_byte(self.diagnostic_values()[0]) == ERROR:
            self.publish_diagnostics()

    def publish_status(self, status: Status) -> None:
        """
        Publish ``status`` as this node's ``DiagnosticStatus`` on ``/diagnostics``.

        A node that shares its fully qualified name with another (two launches of one
        robot, a node started twice) says so first, as an ERROR: its parameters, services
        and this status are then ambiguous.
        """
        status = self._namesakes_checked(status)
        self._published_level = level_byte(status.level)
        msg = DiagnosticStatus(level=level_byte(status.level), name=self.get_name(),
                               message=status.message,
                               hardware_id=self.get_fully_qualified_name())
        msg.values = [KeyValue(key=k, value=_plain_text(v)) for k, v in status.values.items()]
        array = DiagnosticArray(status=[msg])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)

    def _namesakes_checked(self, status: Status) -> Status:
        count = namesakes(self)
        if count <= 1:
            self._namesakes = 1
            return status
        text = (f'{count} nodes are named {self.get_fully_qualified_name()}: names must be '
                'unique (parameters, services and diagnostics are ambiguous)')
        if count != self._namesakes:
            self.get_logger().error(text)
        self._namesakes = count
        return Status(ERROR, f'{text}; {status.message}',
                      {**status.values, 'nodes_with_this_name': count})

    def _warn_unknown_parameters(self) -> None:
        known = set(self._specs) | _FOREIGN_PARAMETERS
        for name in sorted(self._parameter_overrides):
            if name in known or name.startswith('qos_overrides.'):
                continue
            close = difflib.get_close_matches(name, sorted(self._specs), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ''
            self.get_logger().warning(f"unknown parameter '{name}' is ignored{hint}")

    def _proposed(self, parameters: list[Parameter]) -> dict[str, Any]:
        """Validate a batch of changes and return the new config per touched section."""
        changed: dict[str, dict[str, Any]] = {}
        for p in parameters:
            if p.name not in self._specs:
                continue
            key, spec = self._specs[p.name]
            if p.type_ == Parameter.Type.NOT_SET:  # rclpy would undeclare it
                raise ConfigError(f"parameter '{p.name}' cannot be unset: give it a value")
            if not spec.runtime:
                raise ConfigError(f"parameter '{p.name}' cannot change while the node runs "
                                  '(restart the node with the new value)')
            value = validate_value(spec, _plain(p.value))
            changed.setdefault(key, {})[p.name] = value
        proposed = {}
        for key, values in changed.items():
            cls, prefix = self._sections[key]
            current = {s.ros_name: getattr(self._configs[key], s.field_name)
                       for s in param_specs(cls, prefix)}
            current.update(values)
            proposed[key] = from_values(cls, current, prefix)
        return proposed

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            proposed = self._proposed(parameters)
            for key, config in proposed.items():
                reason = self.check_config(key, config)
                if reason:
                    raise ConfigError(reason)
        except ConfigError as err:
            self.get_logger().warning(f'refused parameter change: {err}')
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        for key, config in self._proposed(parameters).items():
            self._configs[key] = config
            self.on_config_changed(key, config)

    def on_shutdown(self) -> None:
        """Return last words before the node is destroyed (a controller commands zero here)."""


def _plain_text(value: Any) -> str:
    """Return a diagnostic value as a plain decimal string (docs/design.md, section 4)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return np.format_float_positional(value, trim='-')
    return str(value)


def _ignore_signals() -> None:
    """
    Ignore later stop signals (``SIG_IGN``: also while the interpreter shuts down).

    The launcher signals twice (SIGINT from the stop, SIGINT again from the process's own
    stop).  Setting ``SIG_IGN`` while a signal is pending makes CPython raise "OSError:
    Signal 2 ignored due to race condition" out of :func:`signal.signal` before it sets the
    handler: uncaught, it printed a traceback in an EKF node and left two plants spinning with
    their stop unset until they were killed (-9) in CI.  It is caught here and the handler
    set again (the pending signal is ignored, as asked).  A Python handler that does nothing
    instead is no cure: the interpreter restores the default handlers as it shuts down, and
    the second SIGINT then ended the process by signal (status -2 instead of 0).
    """
    for signum in STOP_SIGNALS:
        for _ in range(IGNORE_ATTEMPTS):
            try:
                signal.signal(signum, signal.SIG_IGN)
                break
            except OSError:
                continue


#: How often :func:`_ignore_signals` tries to set one handler (each try meets at most the
#: signals pending from before it).
IGNORE_ATTEMPTS = 5


#: Set by the first stop signal once the node spins: :func:`_spin` ends at its next wait.
_STOP = threading.Event()
#: Set while :func:`_spin` runs.
_SPINNING = threading.Event()


def _interrupt(signum: int, frame: Any) -> None:
    """
    End the spin on the first SIGINT, SIGTERM or SIGHUP; ignore later ones.

    While the node is being built the signal interrupts that (KeyboardInterrupt).  Once it
    spins, it only sets :data:`_STOP`: raised inside a callback, the exception could land
    inside rclpy's C++ deserialisation (which calls back into Python to fill a message), come
    out as a ``TypeError`` and end the node with a traceback and status 1 -- as an EKF node
    did once in 200 stops.
    """
    spinning = _SPINNING.is_set()
    if spinning:
        _STOP.set()  # first: nothing below may keep the spin from ending
    _ignore_signals()
    if not spinning:
        raise KeyboardInterrupt


def _launcher_pid() -> int | None:
    """Return the process id of the launcher that started this node, if one did."""
    try:
        return int(os.environ[PARENT_PID_ENV])
    except (KeyError, ValueError):
        return None


class _Spinner:
    """
    Spin the executors of one process until a stop signal, the launcher's end or no node left.

    The first executor spins in the main thread, each other one in a thread of its own.  Each
    wait lasts at most :data:`SPIN_PERIOD`: a Python signal handler runs only between waits,
    so that a node whose executor never wakes (``use_sim_time`` and no ``/clock``) would
    otherwise never see SIGINT or SIGTERM.  A node started by a launcher
    (:data:`~p3at_nmpc.app.launcher.PARENT_PID_ENV`) whose parent is now another process
    (the launcher was killed and the node re-parented) stops as if signalled.

    A node whose callback raises is a node that died: it says so (the traceback, or one line
    for an I/O error), gives its last words (:meth:`ConfiguredNode.on_shutdown`) and is
    destroyed, as its own process would exit; the other nodes of the process run on.
    """

    def __init__(self, executors: Sequence[Executor]) -> None:
        """Spin ``executors``, each holding its nodes already."""
        self.executors = list(executors)
        #: The nodes that died.
        self.dead: list[Node] = []
        self._launcher = _launcher_pid()

    def run(self) -> None:
        """Spin until stopped (the module's first stop signal) or no node is left."""
        threads = [threading.Thread(target=self._spin, args=(e,), daemon=True)
                   for e in self.executors[1:]]
        _SPINNING.set()
        try:
            for thread in threads:
                thread.start()
            main = self.executors[0]
            while not _STOP.is_set() and rclpy.ok() and any(e.get_nodes()
                                                            for e in self.executors):
                if main.get_nodes():
                    self._spin_once(main)
                else:
                    _STOP.wait(SPIN_PERIOD)
                if self._launcher is not None and os.getppid() != self._launcher:
                    print(f'warning: the launcher (process {self._launcher}) is gone: '
                          'stopping', file=sys.stderr, flush=True)
                    break
        finally:
            _STOP.set()
            for thread in threads:
                thread.join()
            _SPINNING.clear()

    def _spin(self, executor: Executor) -> None:
        while not _STOP.is_set() and executor.get_nodes() and executor.context.ok():
            self._spin_once(executor)

    def _spin_once(self, executor: Executor) -> None:
        """Run one ready callback (waiting at most SPIN_PERIOD); a raising node dies."""
        try:
            handler, _, node = executor.wait_for_ready_callbacks(timeout_sec=SPIN_PERIOD)
        except TimeoutException:
            return
        except (ShutdownException, ExternalShutdownException):
            _STOP.set()
            return
        handler()
        error = handler.exception()
        if error is not None:
            self._died(executor, node, error)

    def _died(self, executor: Executor, node: Node, error: BaseException) -> None:
        if isinstance(error, OSError):
            print(f'error: {error}', file=sys.stderr, flush=True)
        else:
            print(f'{node.get_fully_qualified_name()} died:', file=sys.stderr)
            traceback.print_exception(error, file=sys.stderr)
        executor.remove_node(node)
        self.dead.append(node)
        _last_words([node])
        node.destroy_node()


def settle_heap() -> None:
    """
    Collect what building the node left behind, then freeze the rest out of the collector.

    Building the NMPC's and the MHE's CasADi problems leaves reference cycles of expression
    graphs: the first full collection that meets them took 0.98 s (measured beside a built
    NMPC), and it would have come at some control step.  Collected here, before the first
    step, and the survivors frozen (:func:`gc.freeze`: the long-lived objects of the start
    leave the generations), the collections of the running node scan only what it allocated
    since: a full one then took under 1 us.
    """
    gc.collect()
    gc.freeze()


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """
    Run a node until SIGINT (Ctrl-C), SIGTERM or SIGHUP, then exit: every console script.

    The ``--params-file`` files and ``-p`` values are checked before rcl parses them
    (:func:`~p3at_nmpc.app.params_file.check_ros_arguments`: a hostile file is refused at
    once instead of keeping rcl busy for minutes).  Our own signal handlers (not rclpy's)
    end the spin while the context is still valid, so that
    :meth:`ConfiguredNode.on_shutdown` can still publish (a controller's zero command) and
    close files (the recorder's bag); a second signal cannot interrupt that.  Exit status: 0
    after a clean stop (a signal, or the launcher gone); 2 for unreadable arguments or a bad
    parameter (one line on stderr, no traceback); 1 for an I/O error, or a callback that
    raised (with its traceback).
    """
    args = sys.argv if args is None else args
    run_nodes([[factory]], args, [args])


def run_nodes(groups: Sequence[Sequence[Callable[[], Node]]], args: list[str],
              node_args: Sequence[list[str]] = ()) -> None:
    """
    Run the nodes of ``groups`` in one process, an executor per group, then exit.

    As :func:`run_node` does for one node, with ``args`` given to ``rclpy.init`` and each
    of ``node_args`` (every node's own ``--ros-args``) checked first.  The nodes are built
    in order; at the stop they give their last words in the reverse order (a controller
    started after its plant commands zero before the plant stops).  Exit status: that of
    :func:`run_node`, 1 if any node died during the run.
    """
    for signum in STOP_SIGNALS:
        signal.signal(signum, _interrupt)
    try:
        for checked in node_args:
            check_ros_arguments(checked)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        sys.exit(2)
    except RuntimeError as err:  # rclpy's RCLError: the --ros-args do not parse
        print(f'error: {str(err).split(", at ")[0]}', file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:  # stopped before it started
        rclpy.try_shutdown()
        sys.exit(0)
    nodes: list[Node] = []
    status = 0
    try:
        executors = []
        for group in groups:
            executors.append(SingleThreadedExecutor())
            for factory in group:
                nodes.append(factory())
                executors[-1].add_node(nodes[-1])
        settle_heap()
        spinner = _Spinner(executors)
        spinner.run()
        nodes = [n for n in nodes if n not in spinner.dead]
        status = 1 if spinner.dead else 0
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        status = 2
    except OSError as err:
        print(f'error: {err}', file=sys.stderr)
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        _ignore_signals()
        status = max(status, _last_words(reversed(nodes)))
        _destroy_within(nodes, DESTROY_TIMEOUT, status)
    sys.exit(status)


def _last_words(nodes: Iterable[Node]) -> int:
    """Call every node's :meth:`ConfiguredNode.on_shutdown`; return 1 after an I/O error."""
    status = 0
    for node in nodes:
        try:
            if isinstance(node, ConfiguredNode):
                node.on_shutdown()
        except OSError as err:
            print(f'error: {err}', file=sys.stderr)
            status = 1
    return status


def _destroy_within(nodes: Sequence[Node], timeout: float, status: int) -> None:
    """
    Destroy the nodes and shut rclpy down, or exit with ``status`` after ``timeout`` seconds.

    Deleting a DDS writer blocked for good inside Fast DDS at the end of a run of 31
    processes on two cores (a plant killed 13 s after SIGINT); everything the nodes owe
    their peers and their files is done by then (``on_shutdown``), so a process whose
    destruction hangs ends anyway, with the status it would have had, and says so.
    """
    def destroy() -> None:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()

    worker = threading.Thread(target=destroy, daemon=True)
    worker.start()
    worker.join(timeout)
    if worker.is_alive():
        print(f'warning: destroying the node took longer than {timeout:g} s (inside the DDS '
              'implementation): exiting without waiting', file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(status)

"""
Start and stop the package's nodes as separate processes (no rclpy, no ros2 launch).

``p3at launch`` and the system tests both use this: every node runs as
``python -m p3at_nmpc.ros.<module> --ros-args ...`` in its own process group, with DDS
discovery kept on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless already
set); or several nodes share one process (:class:`HostSpec`, ``python -m
p3at_nmpc.ros.node_host``; :func:`share_processes`: a process per robot).  Stopping sends
SIGINT (the nodes close cleanly: the recorder finishes its bag, a controller commands zero),
then SIGTERM, then SIGKILL, so that nothing is left behind.

The launcher owns its nodes also when it cannot stop them: each node gets the launcher's
process id in :data:`PARENT_PID_ENV`, and ``run_node`` stops the node cleanly once its parent
is another process (the launcher was killed with ``kill -9`` and the node re-parented).
:class:`StopSignals` turns SIGINT, SIGTERM and SIGHUP into one orderly stop of the launcher.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import Any, IO, Iterator, Mapping, Sequence

import yaml

from . import roster
from .params import fastdds_profile
from .params_file import RclDumper

__all__ = ['FASTDDS_PROFILE_ENV', 'PARENT_PID_ENV', 'STOP_SIGNALS', 'Interrupted', 'StopSignals',
           'ros_environment', 'NodeSpec', 'HostSpec', 'HOST_MODULE', 'PROCESS_PER',
           'share_processes', 'NodeProcess', 'NodeGroup', 'overrides_yaml']

#: The environment variable holding the process id of the launcher that started a node.
PARENT_PID_ENV = 'P3AT_PARENT_PID'

#: The signals that stop a node, or a launcher in order (it then exits with 128 + the number).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: The variable through which Fast DDS (Jazzy's 2.14) finds an XML profile.
FASTDDS_PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def ros_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return the environment for a node: discovery on localhost, faster, the ament index set.

    Unless the environment says otherwise, the nodes use the package's Fast DDS profile
    (``config/fastdds.xml``: more initial announcements, so that a node started while the
    machine is busy is not found seconds late).
    """
    env = dict(os.environ if base is None else base)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault(FASTDDS_PROFILE_ENV, str(fastdds_profile()))
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


def overrides_yaml(node_name: str, parameters: Mapping[str, object]) -> str:
    """
    Return a parameter file that sets ``parameters`` for ``node_name`` in any namespace.

    Overrides go into a node-specific section of a later ``--params-file`` rather than
    ``-p name:=value``: rcl lets a node's own YAML section win over ``-p``, so ``-p`` could not
    override a value that the main file sets in ``/**/NODE_NAME``.
    """
    values = {k: list(v) if isinstance(v, tuple) else v for k, v in parameters.items()}
    return yaml.dump({f'/**/{node_name}': {'ros__parameters': values}}, Dumper=RclDumper,
                     default_flow_style=None)


@dataclass
class NodeSpec:
    """One node to start: its executable, parameter files, overrides and remappings."""

    executable: str
    params_files: Sequence[str | os.PathLike] = ()
    parameters: Mapping[str, object] = field(default_factory=dict)
    remaps: Mapping[str, str] = field(default_factory=dict)
    namespace: str = ''
    log_level: str = ''

    @property
    def node_name(self) -> str:
        """Return the node's name (the roster's)."""
        return roster.entry(self.executable).node

    @property
    def nodes(self) -> tuple['NodeSpec', ...]:
        """Return the nodes of its process: itself."""
        return (self,)

    def command(self, overrides_file: str | os.PathLike | None = None) -> list[str]:
        """
        Return the command line: ``python -m MODULE --ros-args ...``.

        ``overrides_file`` holds :attr:`parameters` (see :func:`overrides_yaml`); it is
        passed after the other parameter files, so that it wins.
        """
        try:
            module = roster.entry(self.executable).module
        except KeyError as err:
            raise ValueError(err.args[0]) from None
        return [sys.executable, '-m', module] + self.ros_arguments(overrides_file)

    def ros_arguments(self, overrides_file: str | os.PathLike | None = None) -> list[str]:
        """Return its ``--ros-args ...`` (see :meth:`command`)."""
        cmd = ['--ros-args']
        for f in list(self.params_files) + ([overrides_file] if overrides_file else []):
            cmd += ['--params-file', str(f)]
        for old, new in self.remaps.items():
            cmd += ['-r', f'{old}:={new}']
        if self.namespace:
            cmd += ['-r', f'__ns:=/{self.namespace.strip("/")}']
        if self.log_level:
            cmd += ['--log-level', self.log_level]
        return cmd


#: The module that runs several nodes in one process.
HOST_MODULE = 'p3at_nmpc.ros.node_host'
#: How the nodes of ``p3at launch`` share processes (:func:`share_processes`).
PROCESS_PER = ('node', 'robot', 'fleet')


@dataclass
class HostSpec:
    """Several nodes in one process (:data:`HOST_MODULE`), an executor per namespace."""

    nodes: tuple[NodeSpec, ...]
    executable = 'node_host'

    def command(self, *overrides_files: str | os.PathLike | None) -> list[str]:
        """
        Return ``python -m HOST_MODULE EXE --ros-args ... -- EXE ...``.

        Each node has the arguments it would have alone (:meth:`NodeSpec.ros_arguments`),
        with its overrides file of ``overrides_files`` (one per node, None for none).
        """
        cmd = [sys.executable, '-m', HOST_MODULE]
        for node, overrides in zip(self.nodes, overrides_files or [None] * len(self.nodes)):
            roster.entry(node.executable)  # KeyError names the known ones
            cmd += [node.executable, *node.ros_arguments(overrides), '--']
        return cmd


def share_processes(specs: Sequence[NodeSpec], per: str) -> list[NodeSpec | HostSpec]:
    """
    Return the processes that run ``specs``: a process per node, per robot, or one for all.

    ``per`` is one of :data:`PROCESS_PER`.  ``robot`` puts the nodes of each namespace in a
    process of their own (in the order given), ``fleet`` every robot's nodes in one; the
    recorder, which must outlive them all to close its bag, always keeps its own process.
    """
    if per not in PROCESS_PER:
        raise ValueError(f'process per {per!r}: choose one of {", ".join(PROCESS_PER)}')
    if per == 'node':
        return list(specs)
    alone: list[NodeSpec | HostSpec] = []
    shared: dict[str, list[NodeSpec]] = {}
    for spec in specs:
        if roster.entry(spec.executable).role == 'recorder':
            alone.append(spec)
        else:
            shared.setdefault(spec.namespace if per == 'robot' else '', []).append(spec)
    return alone + [HostSpec(tuple(nodes)) for nodes in shared.values()]


class NodeProcess:
    """A running node process with its output captured to a log file."""

    def __init__(self, spec: NodeSpec | HostSpec, log_path: str | os.PathLike,
                 env: Mapping[str, str] | None = None) -> None:
        """
        Start the node(s) described by ``spec``; their stdout and stderr go to ``log_path``.

        Each node's overrides go beside the log: ``NAME.params.yaml`` for a node alone,
        ``NAME.NODE.params.yaml`` for each node of a shared process.
        """
        self.spec = spec
        self.log_path = Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        files: list[Path | None] = []
        for node in spec.nodes:
            files.append(None)
            if node.parameters:
                suffix = '' if isinstance(spec, NodeSpec) else f'.{node.node_name}'
                files[-1] = self.log_path.with_suffix(f'{suffix}.params.yaml')
                files[-1].write_text(overrides_yaml(node.node_name, node.parameters))
        self._log: IO[bytes] = open(self.log_path, 'wb')
        self.process = subprocess.Popen(
            spec.command(*files), stdout=self._log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True,
            env={**ros_environment(env), PARENT_PID_ENV: str(os.getpid())})

    @property
    def name(self) -> str:
        """Return the executable's name."""
        return self.spec.executable

    def alive(self) -> bool:
        """Return whether the process is still running."""
        return self.process.poll() is None

    def signal(self, signum: int) -> None:
        """Send ``signum`` to the node's whole process group."""
        if self.alive():
            try:
                os.killpg(self.process.pid, signum)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL; return the exit status."""
        for signum, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0),
                             (signal.SIGKILL, 3.0)):
            self.signal(signum)
            try:
                self.process.wait(wait)
                break
            except subprocess.TimeoutExpired:
                continue
        self._log.close()
        return self.process.returncode

    def output(self) -> str:
        """Return everything the node printed so far (also after it stopped)."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')


class NodeGroup:
    """Several node processes started together and stopped in reverse order."""

    def __init__(self, log_dir: str | os.PathLike,
                 env: Mapping[str, str] | None = None) -> None:
        """Write each node's log into ``log_dir``."""
        self.log_dir = Path(log_dir)
        self.env = env
        self.nodes: list[NodeProcess] = []

    def start(self, spec: NodeSpec | HostSpec) -> NodeProcess:
        """Start one more node (or process of nodes)."""
        tag = f'{len(self.nodes):02d}_{spec.executable}'
        node = NodeProcess(spec, self.log_dir / f'{tag}.log', self.env)
        self.nodes.append(node)
        return node

    def failed(self) -> list[NodeProcess]:
        """Return the nodes that have exited on their own."""
        return [n for n in self.nodes if not n.alive()]

    def stop(self, timeout: float = 10.0, first: Sequence[str] = ()) -> dict[str, int]:
        """Stop every node: those named in ``first`` in that order, then the rest in reverse."""
        rank = {name: i for i, name in enumerate(first)}
        order = sorted((n for n in self.nodes if n.name in rank), key=lambda n: rank[n.name])
        order += [n for n in reversed(self.nodes) if n not in order]
        return {n.name: n.stop(timeout) for n in order}

    def __enter__(self) -> 'NodeGroup':
        """Use as a context manager: every node is stopped on exit."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Stop every node."""
        self.stop()


class Interrupted(BaseException):
    """A stop signal arrived while :meth:`StopSignals.interruptible` work was running."""

    def __init__(self, signum: int) -> None:
        """Remember which signal it was."""
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopSignals:
    """
    Turn SIGINT, SIGTERM and SIGHUP into one orderly stop (a context manager).

    The first signal is remembered in :attr:`signum`; the caller's loops look at
    :attr:`requested` and stop what they do.  Inside :meth:`interruptible` it raises
    :class:`Interrupted` as well, for long work with no loop to look (a report).  Later
    signals are ignored, so that a second Ctrl-C cannot interrupt the stopping of the nodes.
    The previous handlers are back on exit.
    """

    def __init__(self, signals: Sequence[int] = STOP_SIGNALS) -> None:
        """Handle ``signals`` once entered."""
        self.signals = tuple(signals)
        self.signum: int | None = None
        self._raise = False
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        """Return whether a stop signal arrived."""
        return self.signum is not None

    @property
    def name(self) -> str:
        """Return the name of the signal that arrived (``SIGTERM``)."""
        return signal.Signals(self.signum).name if self.signum is not None else ''

    @property
    def exit_status(self) -> int:
        """Return the exit status that says which signal stopped us: 128 + its number."""
        return 128 + (self.signum or 0)

    @contextlib.contextmanager
    def interruptible(self) -> Iterator[None]:
        """Raise :class:`Interrupted` in this block when a stop signal arrives (or arrived)."""
        if self.signum is not None:
            raise Interrupted(self.signum)
        self._raise = True
        try:
            yield
        finally:
            self._raise = False

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            return
        self.signum = signum
        if self._raise:
            self._raise = False
            raise Interrupted(signum)

    def __enter__(self) -> 'StopSignals':
        """Install the handlers."""
        for signum in self.signals:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        """Put the previous handlers back."""
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

"""
A whole system under test: robots in namespaces, one recorder, an independent witness.

Each robot is a plant, an estimator and a controller, every node a separate process
(:class:`~p3at_nmpc.app.launcher.NodeGroup`), or a robot's nodes in one
(``process_per='robot'``, as ``p3at launch --process-per robot``), in a DDS domain of its
own; one recorder records every topic, and a *witness* in the test process hears every
topic too (sequence numbers, and which nodes report).  The load tests, the in-process / DDS
agreement and the collision counts run on it.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import signal
import threading
import time
from typing import Any, Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry, Path as PathMsg
import numpy as np
from p3at_nmpc.app import roster
from p3at_nmpc.app.launcher import HostSpec, NodeGroup, NodeProcess, NodeSpec, share_processes
from p3at_nmpc.app.params import node_specs
from p3at_nmpc.app.params_file import load_parameters
from p3at_nmpc.config import from_values, SharedConfig
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.evaluation.run_log import SimResult
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParametersAtomically
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, PointCloud2
from support.paths import CONFIG
from support.rosprobe import parameter_msgs
from visualization_msgs.msg import MarkerArray

TOPICS = {
    'cmd_vel': (Twist, 'controller'),
    'reference/current': (Odometry, 'controller'),
    'reference/path': (PathMsg, 'controller'),
    'controller/predicted_path': (PathMsg, 'controller'),
    'odometry/filtered': (Odometry, 'estimator'),
    'ground_truth/odom': (Odometry, 'plant'),
    'sensors/heading': (Imu, 'plant'),
    'sensors/landmarks': (PointCloud2, 'plant'),
    'world/markers': (MarkerArray, 'plant'),
}
LATCHED_TOPICS = {'reference/path', 'world/markers'}
RECORDER = '/p3at_recorder'
STARTUP_TIMEOUT = 90.0
WITNESS_DEPTH = 1000
#: How long closing the witness may take before the run goes on without it [s].
CLOSE_TIMEOUT = 10.0

#: The paper's real-robot NMPC horizon, kept at every control rate (see the rate test).
HORIZON = {'horizon_steps': 20, 'horizon_dt': 0.25}


@dataclass(frozen=True)
class Robot:
    """One robot: a plant, an estimator and a controller in ``namespace`` ('' for none)."""

    namespace: str
    estimator: str = 'mhe'
    controller: str = 'nmpc'
    seed: int = 1
    initial_pose: tuple[float, float, float] = (2.3, 0.0, 1.7707963267948966)
    #: More parameters (ROS names), each given to the robot's nodes that declare it.
    parameters: Mapping[str, Any] = field(default_factory=dict)
    #: Parameters of its controller alone, after those (what it knows of the world, ...).
    controller_parameters: Mapping[str, Any] = field(default_factory=dict)

    @property
    def prefix(self) -> str:
        """Return the absolute prefix of the robot's names ('/' or '/robotN/')."""
        return f'/{self.namespace}/' if self.namespace else '/'

    @property
    def case(self) -> str:
        """Return the paper's name of the estimator-controller pair (e.g. MHE-NMPC)."""
        return f'{self.estimator.upper()}-{self.controller.upper()}'

    def executables(self) -> dict[str, str]:
        """Return role -> executable: plant, estimator, controller."""
        return {'plant': 'plant_node',
                'estimator': roster.chosen('estimator', self.estimator).executable,
                'controller': roster.chosen('controller', self.controller).executable}

    def values(self, role: str, dt: float) -> dict[str, Any]:
        """Return the parameters of the node of ``role``: the robot's, where it declares them."""
        declared = node_specs(roster.entry(self.executables()[role]).node)
        values = {'dt': dt, 'seed': self.seed, 'initial_pose': list(self.initial_pose)}
        chosen = dict(self.parameters)
        if role == 'controller':
            chosen.update(self.controller_parameters)
        values.update({k: list(v) if isinstance(v, tuple) else v
                       for k, v in chosen.items() if k in declared})
        return values

    def node(self, role: str) -> str:
        """Return the fully qualified node name of ``role``."""
        return self.prefix + roster.entry(self.executables()[role]).node

    def topics(self) -> dict[str, tuple[type, str]]:
        """Return absolute topic -> (type, role of its publisher)."""
        out = {}
        for topic, (kind, role) in TOPICS.items():
            if topic == 'controller/predicted_path' and self.controller != 'nmpc':
                continue
            out[self.prefix + topic] = (kind, role)
        return out


# --- the witness: an independent subscriber in the test process ---------------------------

class Witness:
    """
    Hear every topic in the test process, in a thread: sequence numbers, and who is up.

    Topics are subscribed raw (no deserialisation), reliable and keep-last
    ``WITNESS_DEPTH``, with the message info, whose ``publication_sequence_number`` is the
    publisher's DDS sequence number; ``/diagnostics`` is deserialised to tell its publishers
    apart and to know which nodes report.
    """

    def __init__(self, topics: Iterable[str], domain: int) -> None:
        """Subscribe ``topics`` (absolute names) and ``/diagnostics`` in DDS ``domain``."""
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = node = Node('load_witness', context=self.context)
        self.sequences: dict[tuple[str, str], list[int]] = defaultdict(list)
        #: topic -> when it was first heard (``time.monotonic()``)
        self.first_heard: dict[str, float] = {}
        self.status: dict[str, dict[str, str]] = {}
        for topic in topics:
            relative = _relative(topic)
            node.create_subscription(TOPICS[relative][0], topic, self._counter(topic),
                                     _qos(relative in LATCHED_TOPICS), raw=True)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                 _qos(False))
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _counter(self, topic: str):
        def record(data: bytes, info: dict[str, Any]) -> None:
            self.first_heard.setdefault(topic, time.monotonic())
            self.sequences[(topic, '')].append(info['publication_sequence_number'])
        return record

    def _on_diagnostics(self, msg: DiagnosticArray, info: dict[str, Any]) -> None:
        publisher = ','.join(s.hardware_id for s in msg.status)
        self.sequences[('/diagnostics', publisher)].append(info['publication_sequence_number'])
        for status in msg.status:
            self.status[status.hardware_id] = {kv.key: kv.value for kv in status.values}

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def set_parameters_atomically(self, node: str, values: Mapping[str, Any],
                                  timeout: float = 10.0) -> SetParametersResult:
        """Set parameters of ``node`` (absolute name) all at once, as ``ros2 param`` would."""
        client = self.node.create_client(SetParametersAtomically,
                                         f'{node}/set_parameters_atomically')
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f'{node} offers no set_parameters_atomically')
            future = client.call_async(SetParametersAtomically.Request(
                parameters=parameter_msgs(values)))
            deadline = time.monotonic() + timeout
            while not future.done():  # the witness's thread spins the node
                if time.monotonic() > deadline:
                    raise TimeoutError(f'{node} did not answer within {timeout:g} s')
                time.sleep(0.02)
            return future.result().result
        finally:
            self.node.destroy_client(client)

    def foreign(self, ours: set[str], topics: Iterable[str]) -> list[str]:
        """Return what on the graph is not ours: other nodes, more publishers on a topic."""
        names = {(ns.rstrip('/') + '/' + name) for name, ns in
                 self.node.get_node_names_and_namespaces()}
        out = sorted(names - ours - {'/load_witness'})
        for topic in topics:
            count = len(self.node.get_publishers_info_by_topic(topic))
            if count != 1:
                out.append(f'{topic} has {count} publishers')
        return out

    def close(self) -> None:
        """Stop the thread, destroy the node and shut its context down (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(5.0)
        self._executor.shutdown()
        # Destroying the node's built-in publishers once blocked for good inside Fast DDS
        # (Publisher.destroy, seen at the end of a ten-robot run): give it a bounded time,
        # in a thread of its own, so that a stuck destruction cannot hang the test run.
        closer = threading.Thread(target=self._destroy, daemon=True)
        closer.start()
        closer.join(CLOSE_TIMEOUT)

    def _destroy(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _relative(topic: str) -> str:
    """Return the relative name of an absolute robot topic (``/robot1/cmd_vel`` -> cmd_vel)."""
    for name in TOPICS:
        if topic.endswith('/' + name):
            return name
    return topic.lstrip('/')


def _qos(latched: bool) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=WITNESS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


# --- CPU and load -------------------------------------------------------------------------

def _process_cpu(pid: int) -> float:
    """Return the CPU seconds (user + system, with waited-for children) of process ``pid``."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return math.nan
    return sum(int(f) for f in fields[11:15]) / os.sysconf('SC_CLK_TCK')


def _process_memory(pid: int) -> float:
    """Return the proportional set size [MB] of process ``pid``: shared pages split."""
    try:
        text = Path(f'/proc/{pid}/smaps_rollup').read_text()
    except OSError:
        return math.nan
    return next(int(line.split()[1]) for line in text.splitlines()
                if line.startswith('Pss:')) / 1024.0


def _machine_cpu() -> tuple[float, float]:
    """Return (busy, total) CPU seconds of the whole machine since boot."""
    values = [int(v) for v in Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:]]
    idle = values[3] + values[4]  # idle + iowait
    total = sum(values[:8])
    return (total - idle) / os.sysconf('SC_CLK_TCK'), total / os.sysconf('SC_CLK_TCK')


@dataclass
class LoadSample:
    """What our processes and the machine used over the measured window."""

    seconds: float
    load_1min: list[float]
    process_cpu: dict[str, float]  # process (a node, or /NAMESPACE/node_host) -> one core's
    machine_busy: float  # fraction of all cores
    processes: int
    memory_mb: float  # our processes' proportional set size at the end, together


def quiet_domain() -> int:
    """
    Return a DDS domain (101-200) in which no other process on this machine runs.

    Other test runs take 1 + pid % 100 (conftest.py); on a machine shared by several runs
    two can meet, and a foreign nmpc_controller in the domain spoils both the load and the
    message accounting.  The test's nodes and its witness use the domain returned here.
    """
    used = set()
    for entry in Path('/proc').iterdir():
        try:
            environ = (entry / 'environ').read_bytes() if entry.name.isdigit() else b''
        except OSError:
            continue
        for item in environ.split(b'\0'):
            if item.startswith(b'ROS_DOMAIN_ID='):
                used.add(item[len(b'ROS_DOMAIN_ID='):].decode(errors='replace'))
    for k in range(100):
        domain = 101 + (os.getpid() + k) % 100
        if str(domain) not in used:
            return domain
    raise RuntimeError('every DDS domain from 101 to 200 is in use')


def log_text(node: NodeProcess) -> str:
    """Return a node's log (NodeProcess.output() raises once the node is stopped)."""
    return node.log_path.read_text(errors='replace')


# --- one system under test ----------------------------------------------------------------

class System:
    """The recorder and the robots' nodes as processes, with the witness listening."""

    def __init__(self, tmp_path: Path, robots: list[Robot], dt: float,
                 nmpc_parameters: dict[str, Any] | None = None,
                 process_per: str = 'node') -> None:
        """
        Start the witness, then the recorder, then every robot's nodes.

        ``process_per`` (:func:`~p3at_nmpc.app.launcher.share_processes`): ``node``, every
        node a process; ``robot``, a robot's three nodes in one.
        """
        self.robots = robots
        self.dt = dt
        self.bag_dir = tmp_path / 'bag'
        self.domain = quiet_domain()
        self.witness = Witness([t for r in robots for t in r.topics()], self.domain)
        self.group = NodeGroup(tmp_path / 'logs',
                               dict(os.environ, ROS_DOMAIN_ID=str(self.domain)))
        specs = {RECORDER: NodeSpec('recorder_node', [CONFIG],
                                    {'dt': dt, 'output': str(self.bag_dir)})}
        for robot in robots:
            for role, exe in robot.executables().items():
                values = robot.values(role, dt)
                if exe == 'nmpc_node':
                    values.update(nmpc_parameters or {})
                specs[robot.node(role)] = NodeSpec(exe, [CONFIG], values,
                                                   namespace=robot.namespace)
        names = {id(spec): name for name, spec in specs.items()}
        self.nodes: dict[str, NodeProcess] = {}  # fully qualified node name -> process
        #: process name (the node's, or /NAMESPACE/node_host) -> process
        self.processes: dict[str, NodeProcess] = {}
        for spec in share_processes(list(specs.values()), process_per):
            process = self.group.start(spec)
            for node in spec.nodes:
                self.nodes[names[id(node)]] = process
            label = (f'/{spec.nodes[0].namespace}/{spec.executable}'.replace('//', '/')
                     if isinstance(spec, HostSpec) else names[id(spec)])
            self.processes[label] = process

    def logs(self, last: int = 1500) -> str:
        """Return the tail of every node's log."""
        return '\n'.join(f'--- {name}:\n{log_text(node)[-last:]}'
                         for name, node in self.nodes.items())

    def failed(self) -> list[str]:
        """Return the nodes whose processes have exited."""
        return [name for name, node in self.nodes.items() if not node.alive()]

    def wait_until_up(self) -> float:
        """Wait until every node reports on ``/diagnostics``; return the seconds it took."""
        start = time.monotonic()
        while set(self.nodes) - set(self.witness.status):
            assert not self.failed(), f'exited at start: {self.failed()}\n{self.logs()}'
            assert time.monotonic() - start < STARTUP_TIMEOUT, (
                f'no diagnostics from {set(self.nodes) - set(self.witness.status)}\n'
                + self.logs())
            time.sleep(0.2)
        return time.monotonic() - start

    def run(self, seconds: float) -> LoadSample:
        """Run for ``seconds`` (failing at once if a node exits); measure the load."""
        cpu0 = {name: _process_cpu(p.process.pid) for name, p in self.processes.items()}
        busy0, total0 = _machine_cpu()
        start = time.monotonic()
        load = []
        while (elapsed := time.monotonic() - start) < seconds:
            time.sleep(min(1.0, seconds - elapsed))
            load.append(os.getloadavg()[0])
            assert not self.failed(), f'exited while running: {self.failed()}\n{self.logs()}'
        wall = time.monotonic() - start
        cpu = {name: (_process_cpu(p.process.pid) - cpu0[name]) / wall
               for name, p in self.processes.items()}
        busy1, total1 = _machine_cpu()
        memory = sum(_process_memory(p.process.pid) for p in self.processes.values())
        single = [t for r in self.robots for t in r.topics()]
        foreign = self.witness.foreign(set(self.nodes), single)
        assert not foreign, f'DDS domain {self.domain} is not ours alone: {foreign}'
        return LoadSample(wall, load, cpu, (busy1 - busy0) / max(total1 - total0, 1e-9),
                          len(self.processes), memory)

    def drive(self, seconds: float) -> None:
        """
        Run until every robot has driven ``seconds``, counted from its first reference.

        A controller starts its trajectory clock (and its references) once it has an estimate
        and its ``cmd_vel`` a subscriber, which in CI came 3 s after every node reported, with
        thirty processes on two cores; a run that
        is to cover ``seconds`` of every robot's trajectory waits for the latest of them
        (up to ``STARTUP_TIMEOUT`` more).
        """
        topics = [r.prefix + 'reference/current' for r in self.robots]
        self.run(seconds)
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while True:
            heard = [self.witness.first_heard.get(t) for t in topics]
            if None in heard:
                assert time.monotonic() < deadline, (
                    f'no reference from {[t for t, h in zip(topics, heard) if h is None]}\n'
                    + self.logs())
                remaining = 1.0
            else:
                remaining = max(heard) + seconds - time.monotonic()
                if remaining <= 0.0:
                    return
            self.run(min(1.0, remaining))

    def stop(self) -> dict[str, int]:
        """Stop the controllers, then the estimators, the plants and the recorder."""
        codes = {}
        tiers = [[r.node(role) for r in self.robots] for role in
                 ('controller', 'estimator', 'plant')] + [[RECORDER]]
        for tier in tiers:
            for name in tier:  # the whole tier at once; stop() then waits for each
                self.nodes[name].signal(signal.SIGINT)
            for name in tier:
                codes[name] = self.nodes[name].stop()
        time.sleep(0.5)  # let the witness take what is still queued
        self.witness.close()
        self.group.stop()
        return codes

    def close(self) -> None:
        """Stop everything that still runs (after a failed assertion)."""
        self.group.stop()
        self.witness.close()


def check_ran_and_stopped(system: System, codes: dict[str, int]) -> None:
    """Assert that every node ran to the end and exited with status 0."""
    assert set(codes) == set(system.nodes)
    assert all(code == 0 for code in codes.values()), (codes, system.logs())
    for name, node in system.nodes.items():
        text = log_text(node)
        assert 'Traceback' not in text, (name, text[-3000:])


def run_system(tmp_path: Path, robots: list[Robot], seconds: float,
               dt: float = 0.1, process_per: str = 'node') -> tuple[System, float]:
    """
    Run ``robots`` until each has driven ``seconds``, stop them in order, check each one.

    The ``seconds`` count once every node reports; ``process_per`` as :class:`System`'s.
    Return the stopped system (its bag, its witness) and the seconds it took to come up.
    """
    system = System(tmp_path, robots, dt, process_per=process_per)
    try:
        up = system.wait_until_up()
        system.drive(seconds)
        codes = system.stop()
    finally:
        system.close()
    check_ran_and_stopped(system, codes)
    return system, up


def warm_codegen_cache(parameters: dict[str, Any]) -> None:
    """Build the NMPC the nodes will build, so that its C code is compiled and cached."""
    values = load_parameters([CONFIG], 'nmpc_controller')
    values.update(parameters)
    NmpcController.from_shared(from_values(NmpcConfig, values),
                               from_values(SharedConfig, values))


def truncated(run: SimResult, seconds: float) -> SimResult:
    """Return the samples of ``run`` within ``seconds`` of its start."""
    keep = run.t <= seconds + 1e-9
    values = {}
    for name, value in vars(run).items():
        if isinstance(value, (np.ndarray, list)) and len(value) == len(run.t):
            value = np.asarray(value)[keep] if isinstance(value, np.ndarray) else \
                [v for v, k in zip(value, keep) if k]
        values[name] = value
    return SimResult(**values)

"""
The closed loop as separate processes, heard by a probe in the test process.

:class:`Loop` starts ``plant_node``, an estimator and a controller with ``config/p3at.yaml``
(the shipped obstacle moved out of the way: each test places its own) and records what a
test-side node receives: ``ground_truth/odom``, ``odometry/filtered``, ``cmd_vel``,
``reference/current``, ``controller/predicted_path`` and ``/diagnostics``.  The fault tests
and the one-commander tests run on it (the ``loop`` fixture starts one and stops it after).

Times are wall-clock seconds: in real-time mode the nodes' ROS time is the system time, so
message stamps compare with ``time.time()`` taken here and with the arrival times (the
middleware's reception stamps).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry, Path as PathMsg
import numpy as np
from p3at_nmpc.app import roster
from p3at_nmpc.app.launcher import NodeGroup, NodeProcess, NodeSpec
from p3at_nmpc.app.params_file import load_parameters
from p3at_nmpc.config import from_values, SharedConfig
from p3at_nmpc.control.nmpc import NmpcConfig, NmpcController
from p3at_nmpc.loop.control_loop import ControlLoopConfig
from p3at_nmpc.plant import PlantConfig
from p3at_nmpc.ros.conversions import pose_from_odometry, stamp_to_seconds
import pytest
from support.paths import CONFIG
from support.rosprobe import nonfinite, Probe

#: The shipped obstacle lies on the circle; these tests place their own.
AWAY = {'obstacles.x': [10.0], 'obstacles.y': [10.0], 'obstacles.radius': [0.3]}
NO_NOISE = {'noise.alpha': [0.0, 0.0, 0.0, 0.0]}

_PLANT = from_values(PlantConfig, load_parameters([CONFIG], 'p3at_plant'))
_NMPC = from_values(ControlLoopConfig, load_parameters([CONFIG], 'nmpc_controller'))
_SHARED = from_values(SharedConfig, load_parameters([CONFIG], 'p3at_plant'))
DT = _SHARED.dt
CMD_VEL_TIMEOUT = _PLANT.cmd_vel_timeout  # the plant's watchdog [s]
ODOM_TIMEOUT = _NMPC.odom_timeout  # the controller refuses older odometry [s]
TRACKING_ERROR_TIME = _NMPC.tracking_error_time  # the tracking monitor's hold [s]
EPSILON = _SHARED.obstacle_epsilon  # back-off of (19)
#: Localisation error of a healthy estimate is a few mm; this is ten times that [m].
LOCALISATION_BOUND = 0.05
#: Tracking error counted as "on the reference again" [m].
TRACKING_BOUND = 0.1


@pytest.fixture(scope='session')
def compiled_nmpc() -> None:
    """Build the NMPC the nodes build, so that its C code is compiled and cached once."""
    values = load_parameters([CONFIG], 'nmpc_controller')
    NmpcController.from_shared(from_values(NmpcConfig, values),
                               from_values(SharedConfig, values))


class Loop:
    """The closed loop as separate processes, and a probe that records what it says."""

    TOPICS = (('ground_truth/odom', Odometry), ('odometry/filtered', Odometry),
              ('reference/current', Odometry), ('cmd_vel', Twist),
              ('controller/predicted_path', PathMsg), ('/diagnostics', DiagnosticArray))

    def __init__(self, log_dir: Path, estimator: str, controller: str,
                 plant: dict[str, Any]) -> None:
        """Start the plant, the estimator and the controller; wait for the first reference."""
        self.group = NodeGroup(log_dir)
        self.specs = {'plant': NodeSpec('plant_node', [CONFIG], {**AWAY, **plant}),
                      'estimator': NodeSpec(estimator, [CONFIG], AWAY),
                      'controller': NodeSpec(controller, [CONFIG], AWAY)}
        self.nodes: dict[str, NodeProcess] = {}
        self.probe = Probe('fault_probe')
        for topic, kind in self.TOPICS:
            self.probe.subscribe(topic, kind)
        for role, spec in self.specs.items():
            self.start(role)
        assert self.probe.spin_until(lambda: self.probe.messages['reference/current'], 60.0), \
            self.logs()

    def start(self, role: str) -> NodeProcess:
        """Start (or start again) the node of ``role``: plant, estimator or controller."""
        self.nodes[role] = self.group.start(self.specs[role])
        return self.nodes[role]

    def name(self, role: str) -> str:
        """Return the ROS node name of ``role``."""
        return roster.entry(self.specs[role].executable).node

    def logs(self) -> str:
        """Return every node's output so far."""
        return '\n'.join(f'--- {n.log_path.name}\n{n.output()}' for n in self.group.nodes)

    def spin(self, seconds: float) -> None:
        """Record for ``seconds``."""
        self.probe.spin_for(seconds)

    def arrivals(self, topic: str) -> np.ndarray:
        """Return the wall-clock arrival times of ``topic``'s messages."""
        return np.array(self.probe.times[topic])

    def poses(self, topic: str, start: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return stamps, pose rows [x, y, theta] and (3, 3) covariances of an Odometry topic."""
        msgs = self.probe.messages[topic][start:]
        stamps = np.array([stamp_to_seconds(m.header.stamp) for m in msgs])
        parsed = [pose_from_odometry(m) for m in msgs]
        return (stamps, np.array([p for p, _ in parsed]).reshape(-1, 3),
                np.array([c for _, c in parsed]).reshape(-1, 3, 3))

    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ground-truth stamps, poses (n, 3) and true velocities [v, w] (n, 2)."""
        stamps, poses, _ = self.poses('ground_truth/odom')
        twist = np.array([[m.twist.twist.linear.x, m.twist.twist.angular.z]
                          for m in self.probe.messages['ground_truth/odom']])
        return stamps, poses, twist.reshape(-1, 2)

    def commands(self) -> tuple[np.ndarray, np.ndarray]:
        """Return arrival times and the commands [v, w] (n, 2) of ``cmd_vel``."""
        cmds = np.array([[m.linear.x, m.angular.z] for m in self.probe.messages['cmd_vel']])
        return self.arrivals('cmd_vel'), cmds.reshape(-1, 2)

    def tracking_errors(self, since: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Return stamps and distances of the true robot from ``reference/current``."""
        t_true, p_true, _ = self.truth()
        t_ref, p_ref, _ = self.poses('reference/current')
        keep = (t_ref >= max(since, t_true[0])) & (t_ref <= t_true[-1])
        robot = np.column_stack([np.interp(t_ref[keep], t_true, p_true[:, 0]),
                                 np.interp(t_ref[keep], t_true, p_true[:, 1])])
        return t_ref[keep], np.hypot(*(robot - p_ref[keep, :2]).T)

    def back_on_track(self, since: float, timeout: float) -> float | None:
        """
        Record until the robot is within ``TRACKING_BOUND`` of the reference again.

        Return the stamp of the reference since which the last half second has been within
        the bound, or None if that did not happen within ``timeout`` seconds.
        """
        def on_track() -> bool:
            times, errors = self.tracking_errors(since)
            return len(times) > 10 and errors[times > times[-1] - 0.5].max() < TRACKING_BOUND
        if not self.probe.spin_until(on_track, timeout):
            return None
        return float(self.tracking_errors(since)[0][-1])

    def localisation_errors(self, start: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return stamps, position errors and position sigmas of the estimates from ``start``.

        Each estimate is compared with the ground truth of its stamp (the plant stamps a
        sample's ground truth and sensors alike, the estimator stamps its estimate with the
        newest sample it used).
        """
        t_true, p_true, _ = self.truth()
        index = {round(t, 6): i for i, t in enumerate(t_true)}
        stamps, poses, covs = self.poses('odometry/filtered', start)
        rows = [(t, np.hypot(*(p[:2] - p_true[index[round(t, 6)], :2])),
                 math.sqrt(c[0, 0] + c[1, 1]))
                for t, p, c in zip(stamps, poses, covs) if round(t, 6) in index]
        out = np.array(rows).reshape(-1, 3)
        return out[:, 0], out[:, 1], out[:, 2]

    def statuses(self, role: str, since: float = 0.0) -> list[DiagnosticStatus]:
        """Return the diagnostic statuses of ``role``'s node that arrived after ``since``."""
        name = self.name(role)
        return [s for t, msg in zip(self.arrivals('/diagnostics'),
                                    self.probe.messages['/diagnostics'])
                if t > since for s in msg.status if s.name == name]

    def set_everywhere(self, values: dict[str, Any]) -> None:
        """Set shared parameters on the plant and the controller, each all at once."""
        for role in ('controller', 'plant'):
            result = self.probe.set_parameters_atomically('/' + self.name(role), values)
            assert result.successful, (role, result.reason)

    def assert_healthy(self, killed: tuple[str, ...] = ()) -> None:
        """No NaN or Inf in any message received; no node died but those ``killed``."""
        for topic, msgs in self.probe.messages.items():
            for msg in msgs:
                bad = nonfinite(msg)
                assert not bad, f'{topic}: non-finite {bad}'
        dead = [n.name for n in self.group.failed() if n.name not in killed]
        assert not dead, f'{dead} exited\n{self.logs()}'

    def close(self) -> None:
        """Stop every node, then the probe."""
        self.group.stop()
        self.probe.close()


@pytest.fixture
def loop(tmp_path, compiled_nmpc) -> Callable[..., Loop]:
    """Return a function that starts the closed loop; everything is stopped afterwards."""
    loops: list[Loop] = []

    def start(estimator: str = 'mhe_node', controller: str = 'nmpc_node',
              plant: dict[str, Any] | None = None, settle: float = 3.0) -> Loop:
        loops.append(Loop(tmp_path, estimator, controller, plant or {}))
        loops[-1].spin(settle)
        return loops[-1]

    yield start
    for started in loops:
        started.close()


def stop_time(t: np.ndarray, poses: np.ndarray, twist: np.ndarray, after: float) -> float:
    """
    Return when the robot stopped, from the ground truth: (1) under the held command.

    The first sample after ``after`` with zero velocity follows the stop (the noise (14)
    vanishes with the command); the robot moved at the previous sample's velocity until
    then, so the distance between the two samples tells when it stopped: to the plant's
    integration step without actuator noise, to a few ms with it.  A robot that only
    turned at the previous sample (``v`` zero there: a controller settling its heading at a
    goal, or slowed to zero by the safety check) had stopped moving forward by then.
    """
    stopped = np.flatnonzero((t > after) & np.all(twist == 0.0, axis=1))
    assert len(stopped), 'the robot did not stop'
    i = stopped[0]
    assert i > 0 and np.any(twist[i - 1] != 0.0), 'the robot was not moving before'
    if twist[i - 1, 0] == 0.0:
        return float(t[i - 1])
    return t[i - 1] + np.hypot(*(poses[i, :2] - poses[i - 1, :2])) / abs(twist[i - 1, 0])


def first_error(sim: Loop, role: str, since: float) -> float:
    """Return how long after ``since`` the first ERROR status of ``role`` arrived (inf: none)."""
    name = sim.name(role)
    for t, msg in zip(sim.arrivals('/diagnostics'), sim.probe.messages['/diagnostics']):
        if t > since and any(s.name == name and s.level == DiagnosticStatus.ERROR
                             for s in msg.status):
            return float(t - since)
    return math.inf

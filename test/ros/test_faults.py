"""
Fault injection over real DDS: what the robot does when a part of the system fails (issue 6).

Every test starts ``plant_node``, an estimator and a controller as separate processes with
``config/p3at.yaml`` (the shipped obstacle moved out of the way: each test places its own),
lets the closed loop settle, injects one fault and asserts what the robot does, from what a
test-side node receives: ``ground_truth/odom``, ``odometry/filtered``, ``cmd_vel``,
``reference/current``, ``controller/predicted_path`` and ``/diagnostics``.  The faults: a
controller killed with SIGKILL; an estimator killed and started again; the sensors falling
silent (the plant's ``sensors.enabled``); an actuator fault (``faults.actuator_scale`` and
``faults.actuator_bias``); an obstacle appearing on the robot; the robot boxed in by
obstacles.  Parameters change at run time through the nodes' parameter services, obstacles
(a shared parameter) on the plant and on the controller alike.

Times are wall-clock seconds: in real-time mode the nodes' ROS time is the system time, so
message stamps compare with ``time.time()`` taken here, and arrival times are converted to
it.  ``docs/reliability.md`` lists each fault, what the system does and the test that proves
it, with the figures measured here (``pytest -s`` prints them).
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
from p3at_nmpc.ros.conversions import stamp_to_seconds
import pytest
from support.fault_loop import (CMD_VEL_TIMEOUT, DT, EPSILON, first_error, LOCALISATION_BOUND,
                                Loop, NO_NOISE, ODOM_TIMEOUT, stop_time, TRACKING_BOUND,
                                TRACKING_ERROR_TIME)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_controller_killed_the_plant_stops_within_cmd_vel_timeout(loop):
    sim = loop(plant=NO_NOISE)
    t, _, twist = sim.truth()
    assert twist[-1, 0] > 0.2, 'the robot is not under way'
    stops = int(sim.probe.diagnostic_values(sim.name('plant'))['watchdog_stops'])
    killed = time.time()
    sim.nodes['controller'].process.kill()  # SIGKILL: no last zero command
    sim.spin(CMD_VEL_TIMEOUT + 1.0)
    t, poses, twist = sim.truth()
    latency = stop_time(t, poses, twist, killed) - killed
    last_command = sim.arrivals('cmd_vel')[-1]
    print(f'\nstop {latency:.3f} s after SIGKILL, {latency + killed - last_command:.3f} s '
          'after the last cmd_vel')
    assert latency <= CMD_VEL_TIMEOUT + 0.1
    after = t > killed + CMD_VEL_TIMEOUT + 0.1
    assert after.sum() >= 5 and np.all(twist[after] == 0.0)
    assert np.ptp(poses[after], axis=0).max() < 1e-9  # and it stays where it stopped
    sim.spin(1.2)
    status = sim.statuses('plant', killed)[-1]
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.WARN and 'stopped' in status.message
    assert int(values['watchdog_stops']) == stops + 1 and values['collisions'] == '0'
    sim.assert_healthy(killed=('nmpc_node',))


@pytest.mark.parametrize('estimator', ['mhe_node', 'ekf_node'])
def test_estimator_killed_and_restarted_zero_while_stale_then_tracking(loop, estimator):
    sim = loop(estimator=estimator, settle=4.0)  # far from the prior when it restarts
    killed = time.time()
    sim.nodes['estimator'].process.kill()
    sim.spin(2.0)
    last_odometry = sim.arrivals('odometry/filtered')[-1]
    assert last_odometry < killed + 0.05
    stale = last_odometry + ODOM_TIMEOUT + DT + 0.05  # one control tick after the timeout
    restarted = time.time()
    t_cmd, cmds = sim.commands()
    zero = (t_cmd > stale) & (t_cmd < restarted)
    assert zero.sum() >= 10 and np.all(cmds[zero] == 0.0), cmds[zero]
    t, _, twist = sim.truth()
    halted = (t > stale + 0.05) & (t < restarted)
    assert halted.sum() >= 8 and np.all(twist[halted] == 0.0)
    status = sim.statuses('controller', killed)[-1]
    assert status.level == DiagnosticStatus.WARN and 'old' in status.message

    # The sensors pause while the new process comes up, so that the probe is matched to it
    # before its first estimate and receives every estimate it publishes.
    plant = '/' + sim.name('plant')
    assert sim.probe.set_parameters(plant, {'sensors.enabled': False})[0].successful
    sim.start('estimator')
    assert sim.probe.spin_until(lambda: sim.statuses('estimator', restarted) and
                                sim.probe.node.count_publishers('odometry/filtered'), 30.0), \
        sim.logs()
    up = time.time()
    sim.spin(0.3)
    paths = len(sim.probe.messages['controller/predicted_path'])
    resumed = len(sim.probe.messages['odometry/filtered'])
    assert sim.probe.set_parameters(plant, {'sensors.enabled': True})[0].successful
    assert sim.probe.spin_until(
        lambda: len(sim.probe.messages['controller/predicted_path']) > paths, 5.0), sim.logs()
    back = stamp_to_seconds(sim.probe.messages['controller/predicted_path'][paths].header.stamp)
    t, _, twist = sim.truth()
    assert np.all(twist[(t > killed + 1.0) & (t < back)] == 0.0)  # it stood until then
    print(f'\n{estimator}: up {up - restarted:.2f} s after the restart')

    recovered = sim.back_on_track(since=back, timeout=12.0)
    assert recovered is not None, sim.tracking_errors(since=back)[1]
    print(f'{estimator}: back within {TRACKING_BOUND} m of the reference '
          f'{recovered - back:.2f} s after the first new plan')
    assert recovered - back < 8.0
    sim.spin(1.0)
    _, errors, sigmas = sim.localisation_errors(resumed)
    acted_on = max(planned_from_errors(sim, paths, resumed), default=0.0)
    print(f'{estimator}: restarted estimates received, first errors '
          f'{np.round(errors[:4], 4)} m, sigmas {np.round(sigmas[:4], 4)} m; the controller '
          f'planned from one {acted_on:.3f} m off')
    sim.assert_healthy(killed=(estimator,))
    # A restarted estimator starts from the configured prior (the start of the mission), far
    # from the robot: its estimates must still be right from the first one on.
    assert errors.max() < LOCALISATION_BOUND, (
        f'the restarted estimator published estimates {np.round(errors[:6], 4)} m off with '
        f'sigmas {np.round(sigmas[:6], 4)} m; the controller planned from one '
        f'{acted_on:.3f} m off')
    # It got there by testing the prior against its first sample and starting from the pose
    # that sample fixes, once (docs/reliability.md, O1).
    values = sim.probe.diagnostic_values(sim.name('estimator'))
    assert values['reinitialisations'] == '1', values


def planned_from_errors(sim: Loop, paths: int, odometry: int, plans: int = 10) -> list[float]:
    """
    Return the errors of the estimates that the controller's next ``plans`` plans began at.

    A plan's first pose is the estimate it was made from, so it is found among the estimates
    received (from index ``odometry``) and compared with the ground truth of that stamp.
    """
    t_true, p_true, _ = sim.truth()
    truth = {round(t, 6): p for t, p in zip(t_true, p_true)}
    received = sim.probe.messages['odometry/filtered'][odometry:]
    positions = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in received])
    errors = []
    for plan in sim.probe.messages['controller/predicted_path'][paths:paths + plans]:
        start = np.array([plan.poses[0].pose.position.x, plan.poses[0].pose.position.y])
        nearest = np.argmin(np.hypot(*(positions - start).T))
        stamp = round(stamp_to_seconds(received[nearest].header.stamp), 6)
        if np.hypot(*(positions[nearest] - start)) < 1e-6 and stamp in truth:
            errors.append(float(np.hypot(*(start - truth[stamp][:2]))))
    return errors


def test_sensors_silent_the_robot_stops_on_stale_odometry_and_recovers(loop):
    sim = loop()
    plant = '/' + sim.name('plant')
    # A short dropout (less than odom_timeout): the loop rides it out.
    blip = time.time()
    assert sim.probe.set_parameters(plant, {'sensors.enabled': False})[0].successful
    sim.spin(0.3)
    assert sim.probe.set_parameters(plant, {'sensors.enabled': True})[0].successful
    sim.spin(1.0)
    t, _, twist = sim.truth()
    assert np.all(twist[t > blip, 0] > 0.1), 'a 0.3 s dropout stopped the robot'
    t_cmd, cmds = sim.commands()
    assert np.all(cmds[t_cmd > blip, 0] > 0.0)

    # Two seconds: the estimator has nothing to fuse, the controller refuses stale odometry.
    before = len(sim.probe.messages['odometry/filtered'])
    silent = time.time()
    assert sim.probe.set_parameters(plant, {'sensors.enabled': False})[0].successful
    sim.spin(2.0)
    assert sim.probe.set_parameters(plant, {'sensors.enabled': True})[0].successful
    loud = time.time()
    t, poses, twist = sim.truth()
    stopped = stop_time(t, poses, twist, silent) if np.any(
        (t > silent) & (t < loud) & np.all(twist == 0.0, axis=1)) else math.inf
    print(f'\nsensors silent: the robot stopped {stopped - silent:.2f} s later')
    assert stopped - silent <= ODOM_TIMEOUT + 2 * DT + 0.1
    halted = (t > stopped + 0.05) & (t < loud)
    assert np.all(twist[halted] == 0.0)
    estimator = sim.statuses('estimator', silent)
    assert any(s.level == DiagnosticStatus.WARN and 'no sensor sample' in s.message
               for s in estimator), [s.message for s in estimator]
    controller = sim.statuses('controller', silent)
    assert any(s.level == DiagnosticStatus.WARN and 'old' in s.message for s in controller)

    recovered = sim.back_on_track(since=loud, timeout=10.0)
    assert recovered is not None, sim.tracking_errors(since=loud)[1]
    stamps, errors, sigmas = sim.localisation_errors(before)
    first = np.flatnonzero(stamps > silent)[0]
    print(f'sensors back: first estimate {errors[first] * 1e3:.1f} mm off '
          f'(sigma {sigmas[first] * 1e3:.1f} mm), within {TRACKING_BOUND} m of the reference '
          f'{recovered - loud:.2f} s later')
    assert errors.max() < LOCALISATION_BOUND
    assert recovered - loud < 6.0
    sim.spin(1.1)
    assert sim.statuses('estimator', recovered)[-1].level == DiagnosticStatus.OK
    sim.assert_healthy()


@pytest.mark.parametrize('fault, values', [
    ('slipping', {'faults.actuator_scale': [0.7, 0.7], 'faults.actuator_bias': [0.0, 0.1]}),
    ('failing', {'faults.actuator_scale': [0.2, 1.0]}),  # real top speed 0.4 m/s < vr
], ids=['slipping', 'failing'])
def test_actuator_fault_mhe_nmpc_keep_tracking_or_stop_and_say_which(loop, fault, values):
    sim = loop(estimator='mhe_node', controller='nmpc_node')
    faulty = time.time()
    results = sim.probe.set_parameters('/' + sim.name('plant'), values)
    assert all(r.successful for r in results)
    # Long enough for the tracking-error stop: the failing drive takes about 3 s to fall
    # tracking_error_stop (1 m) behind, which must then last tracking_error_time (3 s).
    sim.spin(TRACKING_ERROR_TIME + 8.0)
    times, errors = sim.tracking_errors(since=faulty)
    last = times[-1]
    late = times > last - 3.0
    # Keeps tracking: a bounded error over the last 3 s, not growing within them.
    tracking = errors[late].max() < 0.35 and errors[times > last - 1.0].mean() <= (
        errors[late & (times < last - 2.0)].mean() + 0.05)
    t, _, twist = sim.truth()
    still = (np.abs(twist[:, 0]) < 0.02) & (t > faulty)
    stopped = _longest_run(t, still) >= 2.0
    _, localisation, sigmas = sim.localisation_errors()
    status = sim.statuses('controller', faulty)[-1]
    estimator = sim.probe.diagnostic_values(sim.name('estimator'))
    plant = sim.probe.diagnostic_values(sim.name('plant'))
    actuator_warnings = [s for s in sim.statuses('estimator', faulty)
                         if s.level == DiagnosticStatus.WARN and 'actuator' in s.message]
    summary = (f'{fault}: tracking error over the last 3 s {errors[late].max():.3f} m, '
               f'robot speed at the end {twist[-1, 0]:.2f} m/s, localisation error at most '
               f'{localisation.max() * 1e3:.1f} mm (sigma then '
               f'{sigmas[np.argmax(localisation)] * 1e3:.1f} mm, MHE status '
               f'{estimator.get("status")}, actuator WARN in {len(actuator_warnings)} of '
               f'{len(sim.statuses("estimator", faulty))} statuses), the controller says '
               f'level {ord(status.level)} {status.message!r}')
    if stopped and not tracking:
        summary += (f'; stopped {stop_time(t, sim.truth()[1], twist, faulty) - faulty:.1f} s '
                    f'and ERROR {first_error(sim, "controller", faulty):.1f} s after the fault, '
                    f'stood {_longest_run(t, still):.1f} s, then resumed')
    print('\n' + summary)
    sim.assert_healthy()
    assert plant['collisions'] == '0', summary
    if tracking:  # keeps tracking, and says so
        assert status.level == DiagnosticStatus.OK, summary
    else:  # or stops safely, says so, and resumes by itself after the hold
        errors = [st for st in sim.statuses('controller', faulty)
                  if st.level == DiagnosticStatus.ERROR and 'stopped' in st.message]
        controller = sim.probe.diagnostic_values(sim.name('controller'))
        assert stopped and errors and int(controller['tracking_stops']) >= 1, \
            'neither tracking nor stopped and saying so: ' + summary
    assert localisation.max() < LOCALISATION_BOUND, summary  # the MHE knows where it is
    if fault == 'failing':  # and it tells that the drive does not do what it is told
        assert actuator_warnings, summary


def _longest_run(t: np.ndarray, mask: np.ndarray) -> float:
    """Return the longest time [s] over which ``mask`` holds sample after sample."""
    longest = current = 0.0
    for held, step in zip(mask[:-1], np.diff(t)):
        current = current + step if held else 0.0
        longest = max(longest, current)
    return longest


def test_obstacle_on_the_robot_no_nan_the_slack_absorbs_it_and_an_error_is_reported(loop):
    sim = loop()
    controller = '/' + sim.name('controller')
    x, y, _ = sim.poses('ground_truth/odom')[1][-1]
    radius = 0.8  # beyond the reach of the first shooting node (v_max h = 0.5 m)
    here = {'obstacles.x': [float(x)], 'obstacles.y': [float(y)], 'obstacles.radius': [radius]}
    # One at a time, lists of a new length are refused (their lengths disagree) and the
    # running obstacles are kept; all at once they are accepted.
    two = {'obstacles.x': [1.0, 2.0], 'obstacles.y': [1.0, 2.0], 'obstacles.radius': [0.1, 0.1]}
    assert not any(r.successful for r in sim.probe.set_parameters(controller, two))
    appeared = time.time()
    n_paths = len(sim.probe.messages['controller/predicted_path'])
    sim.set_everywhere(here)
    sim.spin(3.0)
    statuses = sim.statuses('controller', appeared)
    values = [{kv.key: kv.value for kv in s.values} for s in statuses]
    assert len(statuses) >= 2
    # The slack absorbs it: every solve succeeds, no fallback, and the plans that start
    # inside the obstacle keep their next node inside too (only a positive slack allows it).
    assert all(v['status'] == 'ok' and v['fallback_steps'] == '0' for v in values), values
    inflated = radius * (1.0 + EPSILON)
    depth = [inflated - math.hypot(p.poses[1].pose.position.x - x,
                                   p.poses[1].pose.position.y - y)
             for p in sim.probe.messages['controller/predicted_path'][n_paths:]]
    assert max(depth) > 0.05, depth
    t, poses, _ = sim.truth()
    escaped = t[(t > appeared) & (np.hypot(poses[:, 0] - x, poses[:, 1] - y) > inflated)]
    print(f'\nobstacle on the robot: next plan node {max(depth):.2f} m inside, the robot out '
          f'{escaped[0] - appeared:.2f} s later; the controller said ERROR '
          f'{first_error(sim, "controller", appeared):.2f} s after; controller levels '
          f'{[ord(s.level) for s in statuses]}, max_slack {[v["max_slack"] for v in values]}, '
          f'messages {[s.message for s in statuses]}')
    sim.assert_healthy()
    plant = sim.statuses('plant', appeared)[-1]
    assert plant.level == DiagnosticStatus.ERROR and 'collision' in plant.message
    assert any(s.level == DiagnosticStatus.ERROR for s in statuses), (
        'the controller never reported ERROR while its robot was inside an obstacle: '
        f'{[(ord(s.level), s.message) for s in statuses]}')
    assert any(float(v['max_slack']) > 0.0 for v in values), values


def test_boxed_in_by_obstacles_the_robot_stops_without_crashing(loop):
    sim = loop()
    x, y, theta = sim.poses('ground_truth/odom')[1][-1]
    # Four overlapping obstacles round the robot: no way out, and 0.12 m to their back-off.
    radius, distance = 0.8, 1.0
    angles = theta + np.arange(4) * np.pi / 2
    centres = np.column_stack([x + distance * np.cos(angles), y + distance * np.sin(angles)])
    boxed = time.time()
    sim.set_everywhere({'obstacles.x': centres[:, 0].tolist(),
                        'obstacles.y': centres[:, 1].tolist(),
                        'obstacles.radius': [radius] * 4})
    sim.spin(5.0)
    t, poses, twist = sim.truth()
    after = t > boxed
    clearance = np.min(np.hypot(poses[after, None, 0] - centres[:, 0],
                                poses[after, None, 1] - centres[:, 1]), axis=1) - radius
    last = t > t[-1] - 2.0
    statuses = sim.statuses('controller', boxed)
    plant = {kv.key: kv.value for kv in sim.statuses('plant', boxed)[-1].values}
    print(f'\nboxed in: least clearance {clearance.min():.3f} m, moved '
          f'{np.hypot(*(poses[-1, :2] - [x, y])):.2f} m, speed at the end {twist[-1, 0]:.3f} '
          f'm/s; ERROR {first_error(sim, "controller", boxed):.2f} s after; controller levels '
          f'{[ord(s.level) for s in statuses]}, messages '
          f'{sorted({s.message for s in statuses})}')
    sim.assert_healthy()
    assert clearance.min() >= 0.0 and plant['collisions'] == '0', (
        f'the robot entered an obstacle: clearance {clearance.min():.3f} m, plant {plant}')
    assert np.all(np.abs(twist[last, 0]) < 0.02), twist[last]
    assert np.ptp(poses[last, :2], axis=0).max() < 0.02
    assert any(s.level == DiagnosticStatus.ERROR for s in statuses)

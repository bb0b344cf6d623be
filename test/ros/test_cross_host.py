"""
One robot across two hosts and a lossy link: network namespaces, faults on a veth (issue 13).

The plant runs in the namespace ``robot``, estimator (EKF), controller (NMPC) and the
recording in ``base`` (:mod:`support.cross_host`); DDS discovers over the veth between them
(``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` and ``ROS_STATIC_PEERS``, in the namespaces only:
on the host discovery stays ``LOCALHOST``).  On the link (:mod:`support.netns`):

- random loss of 0, 5 and 20 % of the packets, either way: the robot tracks, never collides;
- an outage of :data:`OUTAGE` s: the plant's watchdog stops the robot within
  ``cmd_vel_timeout`` + 0.1 s; the commands queued meanwhile arrive when the link returns,
  up to the outage's length old, and none of them moves it -- it stands still until a fresh
  one comes -- and it resumes;
- a token-bucket cap on the robot's uplink (its sensors, scans and ground truth), below what
  it sends.

Each test prints its row; ``pytest -s test/ros/test_cross_host.py`` prints the table that
docs/performance.md ("Across hosts and a lossy link") holds, with what the bounds here rest on.
"""

from __future__ import annotations

from dataclasses import dataclass
import os

import numpy as np
from p3at_nmpc.plant import PlantConfig
import pytest
from support.cross_host import CrossHostRun, Fault, run_across
from support.netns import TwoHosts, unavailable

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Seconds each run lasts once the base is up (the circle passes its obstacle at about 13 s).
DURATION = 20.0
#: The plant's watchdog [s] (the shipped cmd_vel_timeout).
TIMEOUT = PlantConfig().cmd_vel_timeout
#: The outage: the link goes down this long after the base is up, for this long [s].
OUTAGE_AT, OUTAGE = 5.0, 2.0
#: The robot's true speed below which it stands [m/s]: at a zero command the actuator
#: noise (11)-(14) is zero, so a standing robot's speed is exactly 0.
STANDING = 1e-6
#: Half the reference speed [m/s]: above it after the outage, the robot has resumed.
RESUMED = 0.25
#: It resumes within this of the link's return [s] (measured 0.16-0.18 s), and over the next
#: 3 s its tracking error stays below this [m] (measured 0.04 and 0.19 m in two runs; had
#: the trajectory clock run on through the outage, the reference would be 1 m ahead).
RESUME_WITHIN, RESUME_ERROR = 1.0, 0.3
#: The uplink cap [kbit/s], below the ~590 kbit/s the robot sends (its sensors, scans and
#: ground truth, to the base's estimator, controller and recorder).  At 300 the estimate
#: was 0.37 m off, at 200 the robot touched the obstacle (docs/performance.md).
CAP = 500.0
#: The estimate's position RMS under the cap [mm] (measured 2.8-18, against 3 on a free link
#: and 371 at a 300 kbit/s cap).
LOCALISATION_MM = 40.0


@dataclass(frozen=True)
class Bounds:
    """What a run must keep (docs/performance.md gives the measured figures beside them)."""

    path_rms_m: float
    free_space_rms_m: float
    watchdog_stops: int


#: Per loss: measured 0.16-0.17 m path RMS over the 10 s after the transient (the detour
#: round the obstacle on the circle is most of it), 0.033-0.040 m free-space RMS, no watchdog
#: stop, at every loss (docs/performance.md).  The bounds leave room for a machine busy with
#: other tests (a starved process, one watchdog stop); with the former reliable command
#: reader 20 % loss gave 0.17 m free-space RMS and 10 watchdog stops, which they refuse.
LOSS_BOUNDS = {0.0: Bounds(0.25, 0.06, 1), 0.05: Bounds(0.25, 0.06, 1),
               0.2: Bounds(0.25, 0.08, 2)}

ROWS: list[str] = []


@pytest.fixture(scope='module')
def hosts():
    """Two namespaces joined by a veth, removed after the module (or a failure)."""
    reason = unavailable()
    if reason and os.environ.get('P3AT_REQUIRE_NETNS'):  # CI: a skip would pass unseen
        pytest.fail(f'no network namespaces, which P3AT_REQUIRE_NETNS asks for: {reason}')
    if reason:
        pytest.skip(f'no network namespaces: {reason}')
    with TwoHosts() as two:
        yield two
    print('\n| link | path RMS [m] | free-space RMS [m] | min clearance [m] | collisions '
          '| watchdog stops | loc. RMS [mm] | up / down [kbit/s] | what else |\n'
          '|---|---|---|---|---|---|---|---|---|')
    print('\n'.join(ROWS))


def _row(link: str, run: CrossHostRun, duration: float, other: str = '') -> dict[str, str]:
    """Print and keep the row of a run; return the plant's status at the end of the run."""
    bag, metrics = run.base
    status = run.plant_status(run.up + duration)
    row = (f'| {link} | {metrics.path_rms_m:.3f} | {metrics.free_space_rms_m:.3f} | '
           f'{metrics.min_clearance_m:.3f} | {metrics.collisions} | '
           f'{status["watchdog_stops"]} | {metrics.localisation_position_mm:.1f} | '
           f'{run.uplink_kbit:.0f} / {run.downlink_kbit:.0f} | {other} |')
    ROWS.append(row)
    print('\n' + row)
    assert metrics.collisions == 0 and status['collisions'] == '0', (metrics, status)
    assert metrics.min_clearance_m > 0.0, metrics
    return status


@pytest.mark.parametrize('loss', sorted(LOSS_BOUNDS))
def test_the_robot_tracks_across_a_lossy_link(hosts: TwoHosts, codegen, tmp_path, loss):
    run = run_across(hosts, tmp_path, DURATION, [Fault(0.0, 'loss', lambda h: h.lose(loss))])
    bounds = LOSS_BOUNDS[loss]
    _, metrics = run.base
    arrivals = run.arrivals()
    late = int(np.count_nonzero(arrivals.age > TIMEOUT))
    status = _row(f'{loss:.0%} loss', run, DURATION,
                  f'{late} of {len(arrivals.age)} commands at the robot older than '
                  f'{TIMEOUT:g} s (its recorder, reliable)')
    assert metrics.path_rms_m < bounds.path_rms_m, metrics
    assert metrics.free_space_rms_m < bounds.free_space_rms_m, metrics
    assert int(status['watchdog_stops']) <= bounds.watchdog_stops, status


def test_an_outage_stops_the_robot_which_resumes_on_fresh_commands(hosts, codegen, tmp_path):
    run = run_across(hosts, tmp_path, DURATION,
                     [Fault(OUTAGE_AT, 'down', lambda h: h.link(False)),
                      Fault(OUTAGE_AT + OUTAGE, 'up', lambda h: h.link(True))])
    down, up = run.applied['down'], run.applied['up']
    t, v, xy = run.truth()
    assert np.all(v[(t > down - 1.0) & (t < down)] > RESUMED), 'not driving when cut off'
    stopped = t[(t > down) & (np.abs(v) < STANDING)][0]
    # The kernel queued what the base sent while the link was down and delivered it when it
    # came back (the robot's recorder has it): commands up to the outage's length old.
    arrivals = run.arrivals()
    after = arrivals.received > up
    stale = after & (arrivals.age > TIMEOUT)
    fresh = after & (arrivals.age <= TIMEOUT) & (arrivals.v > 0.0)
    first_fresh = arrivals.received[fresh][0]
    # Until the first fresh command the robot stands where its watchdog stopped it.
    held = (t >= stopped) & (t < first_fresh)
    moved = float(np.max(np.hypot(*(xy[held] - xy[held][0]).T)))
    resumed = t[(t > up) & (v > RESUMED)][0]
    bag, _ = run.base
    back = (bag.run.t + bag.epoch > resumed) & (bag.run.t + bag.epoch < resumed + 3.0)
    error = bag.run.tracking_error()[back]
    status = _row(f'{OUTAGE:g} s outage', run, DURATION,
                  f'stopped {stopped - down:.2f} s after the cut; {np.count_nonzero(stale)} '
                  f'commands {arrivals.age[stale].min(initial=np.inf):.2f}-'
                  f'{arrivals.age[stale].max(initial=0.0):.2f} s old reached the robot when '
                  f'the link returned, {np.count_nonzero(arrivals.v[stale] > 0.0)} of them '
                  f'moving: it moved {1e3 * moved:.2f} mm until a fresh one came '
                  f'{first_fresh - up:.2f} s after the link, resumed at {resumed - up:.2f} s, '
                  f'tracking error {error.max():.3f} m over the next 3 s')
    assert stopped - down <= TIMEOUT + 0.1, stopped - down
    assert int(status['watchdog_stops']) >= 1, status
    assert moved < 1e-3, moved
    assert resumed - up < RESUME_WITHIN, resumed - up
    assert error.max() < RESUME_ERROR, error.max()


def test_a_capped_uplink_below_what_the_robot_sends(hosts, codegen, tmp_path):
    run = run_across(hosts, tmp_path, DURATION, [Fault(0.0, 'cap', lambda h: h.cap(CAP))])
    bag, metrics = run.base
    recorder = bag.reported['p3at_recorder']
    estimator = bag.reported['ekf_estimator']
    _row(f'uplink capped at {CAP:g} kbit/s', run, DURATION,
         f'the base recorder missed {recorder["messages_missed"]} messages, the estimator '
         f'used {estimator["measurements_used"]} samples')
    assert run.uplink_kbit <= 1.05 * CAP, run.uplink_kbit  # the cap held
    bounds = LOSS_BOUNDS[0.0]
    assert metrics.path_rms_m < bounds.path_rms_m, metrics
    assert metrics.free_space_rms_m < bounds.free_space_rms_m, metrics
    assert metrics.localisation_position_mm < LOCALISATION_MM, metrics

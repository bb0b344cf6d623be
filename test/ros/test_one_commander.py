"""
One commander over real DDS: an intruder, a namesake, the e-stop, a flood (issue 16).

Each test runs the closed loop (``plant_node``, ``ekf_node``, ``nmpc_node``, separate
processes) and disturbs it from another process (:mod:`support.publisher`): a second
publisher on ``cmd_vel``, a second ``nmpc_node`` of the same name, a latched ``e_stop`` whose
sender goes away, ``cmd_vel`` flooded flat out.  Asserted from what the test's probe hears
(the ground truth, ``cmd_vel``, ``/diagnostics``): the robot is held and the cause is named,
and once the disturbance has gone the mission resumes by itself.  ``pytest -s`` prints the
figures (docs/reliability.md keeps them).
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
from p3at_nmpc.ros.qos import LATEST
import pytest
from std_msgs.msg import Bool
from support import publisher
from support.fault_loop import first_error, LOCALISATION_BOUND, Loop, NO_NOISE

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The intruder's command: far from anything the NMPC sends on the 0.5 m/s circle.
INTRUDER = (1.5, -1.0)
#: How long after a disturbance has gone the robot must be on the reference again [s].
RESUME_TIMEOUT = 8.0


def _run(sim: Loop, process) -> str:
    """Record until ``process`` exits; return what it printed."""
    assert sim.probe.spin_until(lambda: process.poll() is not None, 60.0), 'it hangs'
    return process.communicate()[0]


def _moving(sim: Loop, since: float, until: float) -> np.ndarray:
    """Return the true speeds [m/s] of the samples stamped in [since, until]."""
    t, _, twist = sim.truth()
    return np.abs(twist[(t >= since) & (t <= until), 0])


def _statuses(sim: Loop, role: str, since: float, until: float) -> list[DiagnosticStatus]:
    """Return the statuses of ``role``'s node that arrived in (since, until]."""
    return [s for t, msg in zip(sim.arrivals('/diagnostics'), sim.probe.messages['/diagnostics'])
            if since < t <= until for s in msg.status if s.name == sim.name(role)]


def test_an_intruder_on_cmd_vel_holds_the_robot_names_it_and_the_mission_resumes(loop):
    sim = loop('ekf_node', plant=NO_NOISE)
    intruder = publisher.start('intruder', 'cmd_vel', 'twist', 3.0, value=INTRUDER, readers=3)
    _run(sim, intruder)
    arrivals, commands = sim.commands()
    theirs = arrivals[np.all(np.isclose(commands, INTRUDER), axis=1)]
    assert len(theirs) > 100, 'the intruder was not heard'
    came, went = theirs[0], theirs[-1]
    held = first_error(sim, 'plant', came)
    t, _, twist = sim.truth()
    during = (t >= came) & (t <= went)
    fastest = float(np.abs(twist[during, 0]).max())
    moved = twist[during & (t > came + held + 0.15)]
    resumed = sim.back_on_track(went, RESUME_TIMEOUT)
    print(f'\nintruder at {INTRUDER} m/s, rad/s for {went - came:.1f} s: plant ERROR '
          f'{held:.2f} s after its first message, the robot still from then on; fastest '
          f'{fastest:.2f} m/s while it was there; on the reference again '
          f'{(resumed or np.inf) - went:.1f} s after it went')
    assert fastest < 0.8, 'the robot obeyed the intruder'  # it never took 1.5 m/s
    assert held < 1.0 and len(moved) > 10 and np.all(moved == 0.0)
    errors = [s.message for s in sim.statuses('plant', came) if s.level == DiagnosticStatus.ERROR]
    assert any('/intruder' in m and '/nmpc_controller' in m for m in errors), errors
    controller = [s.message for s in sim.statuses('controller', came)
                  if s.level == DiagnosticStatus.ERROR]
    assert any('/intruder' in m for m in controller), controller
    assert resumed is not None, 'the mission did not resume'
    latest = sim.probe.latest_status(sim.name('plant'))
    assert latest.level == DiagnosticStatus.OK, latest.message
    sim.assert_healthy()


def test_a_second_node_of_the_same_name_is_reported_and_cannot_drive(loop):
    sim = loop('ekf_node', plant=NO_NOISE)
    started = time.time()
    twin = sim.group.start(sim.specs['controller'])
    ok = sim.probe.spin_until(lambda: any(
        'nodes are named /nmpc_controller' in s.message
        for s in sim.statuses('controller', started)), 60.0)
    assert ok, [s.message for s in sim.statuses('controller', started)][-5:]
    sim.spin(1.0)
    plant = [s.message for s in sim.statuses('plant', started)
             if s.level == DiagnosticStatus.ERROR]
    assert any('2 publishers' in m for m in plant), plant
    assert np.all(_moving(sim, time.time() - 0.8, time.time()) == 0.0)
    twin.stop()
    went = time.time()
    resumed = sim.back_on_track(went, RESUME_TIMEOUT)
    print(f'\na namesake nmpc_controller: reported {ok}; the robot held; on the reference '
          f'again {(resumed or np.inf) - went:.1f} s after it stopped')
    assert resumed is not None
    sim.assert_healthy(killed=('nmpc_node',))


def test_the_e_stop_holds_the_robot_after_its_sender_has_gone_until_released(loop):
    sim = loop('ekf_node', plant=NO_NOISE)
    sim.probe.subscribe('e_stop', Bool, LATEST)
    # Latched, it reaches two readers in the plant, the estimator and the controller each (see
    # ros/qos.py) and the probe's; the release, volatile, one of each.
    _run(sim, publisher.start('panel', 'e_stop', 'bool', 0.3, rate=10.0, value=(1,),
                              latched=True, readers=7))
    sim.spin(3.0)  # the panel has gone: the e-stop holds
    engaged = sim.arrivals('e_stop')[0]
    t, _, twist = sim.truth()
    still = t[(t > engaged) & np.all(twist == 0.0, axis=1)]
    assert len(still), 'the robot did not stop'
    stopped_after = float(still[0] - engaged)
    assert np.all(twist[t > still[0]] == 0.0), 'it moved while the e-stop was engaged'
    plant = sim.probe.latest_status(sim.name('plant'))
    controller = sim.probe.latest_status(sim.name('controller'))
    assert 'e_stop engaged' in plant.message and 'e_stop' in controller.message
    _run(sim, publisher.start('panel', 'e_stop', 'bool', 0.3, rate=10.0, value=(0,),
                              readers=4))
    released = sim.arrivals('e_stop')[-1]
    resumed = sim.back_on_track(released, RESUME_TIMEOUT)
    print(f'\ne_stop: the robot still {stopped_after:.2f} s after it was engaged (the panel '
          f'gone, held 3 s); on the reference again {(resumed or np.inf) - released:.1f} s '
          'after the release')
    assert stopped_after < 1.0
    assert resumed is not None
    # The trajectory clock stood: the reference waited for the robot, no jump ahead.
    times, errors = sim.tracking_errors(released)
    assert errors.max() < 0.3, errors.max()
    sim.assert_healthy()


def test_a_cmd_vel_flood_keeps_the_plant_sampling_and_is_named(loop):
    sim = loop('ekf_node', plant=NO_NOISE)
    reinit = int(sim.probe.diagnostic_values(sim.name('estimator'))['reinitialisations'])
    sim.probe.unsubscribe('cmd_vel')  # the probe would drown: it measures the plant
    came = time.time()
    out = _run(sim, publisher.start('flooder', 'cmd_vel', 'twist', 5.0, rate=0.0, readers=2))
    went = time.time()
    sent = int(out.split()[-1])
    t, _, _ = sim.truth()
    stamps = t[(t > came + 0.5) & (t < went)]
    gaps = np.diff(stamps)
    rates = [float({kv.key: kv.value for kv in s.values}['loop_rate_hz'])
             for s in _statuses(sim, 'plant', came + 1.0, went)]
    estimates = sim.arrivals('odometry/filtered')
    rate = np.sum((estimates > came + 0.5) & (estimates < went)) / (went - came - 0.5)
    resumed = sim.back_on_track(went, RESUME_TIMEOUT)
    print(f'\nflood of {sent / 5.0:,.0f} cmd_vel/s for 5 s: ground-truth stamps every '
          f'{gaps.min():.3f}-{gaps.max():.3f} s, plant loop {min(rates):.0f}-{max(rates):.0f} '
          f'Hz, estimates at {rate:.1f} Hz; on the reference again '
          f'{(resumed or np.inf) - went:.1f} s after it')
    assert sent / 5.0 > 2000.0, 'not a flood'
    assert len(stamps) and gaps.max() < 0.1 + 1e-6, 'samples were lost'
    assert np.median(rates) > 50.0
    assert rate > 5.0
    messages = [s.message for s in _statuses(sim, 'plant', came, went + 1.0)]
    assert any('flooded by' in m and '/flooder' in m for m in messages), messages
    # The estimator hears the intruder a few tenths of a second before or after the plant
    # (each reads its own graph): meanwhile it predicts with another command than the one the
    # robot obeys, refuses the samples and starts again from the pose they fix.  It does not
    # lose the robot: every estimate after the flood is within the localisation bound.
    new = int(sim.probe.diagnostic_values(sim.name('estimator'))['reinitialisations'])
    stamps, errors, _ = sim.localisation_errors()
    after = errors[stamps > went]
    print(f'estimator: {new - reinit} re-initialisations; after the flood within '
          f'{after.max():.4f} m of the truth')
    assert new - reinit <= 10 and len(after) > 10 and after.max() < LOCALISATION_BOUND
    assert resumed is not None
    sim.assert_healthy()

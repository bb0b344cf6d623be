"""The trajectory clock and the tracking-error monitor (loop/supervision.py)."""

from p3at_nmpc.config import ConfigError
from p3at_nmpc.loop.control_loop import ControlLoopConfig
from p3at_nmpc.loop.supervision import TrackingMonitor, TrajectoryClock
import pytest


def test_the_trajectory_clock_stands_still_while_held():
    clock = TrajectoryClock()
    assert not clock.started and clock.time(5.0) == 0.0
    clock.hold(1.0)  # nothing to hold before the start
    clock.start(2.0)
    assert clock.run(2.5) == pytest.approx(0.5)
    clock.hold(3.0)
    clock.hold(3.5)  # held already: from 3.0
    assert clock.holding and clock.time(10.0) == pytest.approx(1.0)
    assert clock.run(10.0) == pytest.approx(1.0)  # resumes where it stopped
    assert not clock.holding and clock.time(10.5) == pytest.approx(1.5)
    assert clock.held == pytest.approx(7.0)


def test_the_trajectory_clock_can_be_set_forwards_and_back():
    clock = TrajectoryClock()
    clock.start(100.0)
    clock.hold(101.0)
    clock.jump(105.0, 0.25)  # back, and running
    assert not clock.holding and clock.time(105.0) == pytest.approx(0.25)
    assert clock.time(106.0) == pytest.approx(1.25)
    clock.jump(106.0, 40.0)
    assert clock.run(107.0) == pytest.approx(41.0)


def test_the_tracking_monitor_warns_then_stops_then_resumes_after_the_hold():
    monitor = TrackingMonitor(ControlLoopConfig(tracking_error_warn=0.5,
                                                tracking_error_stop=1.0,
                                                tracking_error_time=3.0))
    for k in range(31):  # 0.8 m for 3 s: a warning, no stop
        monitor.update(0.8, 0.1 * k)
        assert monitor.warning == (k >= 30) and not monitor.stopped
    monitor.update(0.4, 3.2)  # below: the timer starts again
    assert not monitor.warning
    for k in range(31):
        monitor.update(1.2, 4.0 + 0.1 * k)
    assert monitor.stopped and monitor.stops == 1 and 'stopped' in monitor.describe()
    monitor.update(1.2, 9.0)  # held 2 s: not yet
    assert monitor.stopped and not monitor.resume_due()
    monitor.update(1.2, 10.1)  # held 3 s: time to resume from the nearest point
    assert monitor.resume_due()
    monitor.resume()
    assert not monitor.stopped and not monitor.warning and monitor.describe() == ''
    monitor.update(1.2, 10.2)
    assert not monitor.stopped  # the error must last the time again
    monitor.config = ControlLoopConfig(tracking_error_stop=0.0)  # off
    for k in range(40):
        monitor.update(5.0, 11.0 + 0.1 * k)
    assert not monitor.stopped and monitor.warning and monitor.stops == 1


def test_a_monitor_stopped_lets_go_when_the_error_falls_below_the_warning():
    monitor = TrackingMonitor(ControlLoopConfig(tracking_error_time=1.0))
    for k in range(11):
        monitor.update(1.5, 0.1 * k)
    assert monitor.stopped
    monitor.update(0.45, 1.2)
    assert not monitor.stopped


def test_the_stop_bound_below_the_warning_bound_is_refused():
    with pytest.raises(ConfigError, match='tracking_error_stop'):
        ControlLoopConfig(tracking_error_warn=1.0, tracking_error_stop=0.5)
    ControlLoopConfig(tracking_error_warn=1.0, tracking_error_stop=0.0)  # off: fine

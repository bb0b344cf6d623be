"""The modes of a switching controller in the diagnostics: counts, times, the last switch."""

from p3at_nmpc.loop.modes import ModeLog


def test_a_controller_without_modes_adds_nothing():
    log = ModeLog(0.1)
    assert not log.note('', 1.0)
    assert log.values() == {} and log.count == 0


def test_switches_and_times_are_counted_per_mode():
    log = ModeLog(0.1)
    sequence = ['dfl'] * 5 + ['nmpc'] * 3 + ['dfl'] * 2
    switched = [log.note(mode, 10.0 + 0.1 * k) for k, mode in enumerate(sequence)]
    assert switched == [False] * 5 + [True, False, False, True, False]
    values = log.values()
    assert values['mode'] == 'dfl' and values['mode_since_s'] == 10.8
    assert values['mode_switches'] == 2
    assert values['switches_to_nmpc'] == 1 and values['switches_to_dfl'] == 1
    assert values['time_dfl_s'] == 0.7 and values['time_nmpc_s'] == 0.3

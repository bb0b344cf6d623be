"""One commander (loop/command_mux.py): priorities, contested and flooded sources, the e-stop."""

import numpy as np
from p3at_nmpc.config import ConfigError
from p3at_nmpc.loop.command_mux import CommandConfig, CommandMux, FLOOD_HOLD
from p3at_nmpc.loop.status import MemoryLog
import pytest

TIMEOUT = 0.5
GO = np.array([0.4, 0.1])
TELEOP = np.array([-0.2, 0.0])


def mux(*sources: str, max_rate: float = 500.0) -> CommandMux:
    return CommandMux(CommandConfig(sources=sources or ('cmd_vel',), max_rate=max_rate),
                      TIMEOUT, MemoryLog())


def feed(m: CommandMux, index: int, u, since: float, until: float, rate: float = 10.0,
         sequence: int | None = None, sent_rate: float | None = None) -> None:
    """Commands at ``rate`` Hz; with ``sent_rate``, sequence numbers as if that many were sent."""
    n = int(round((until - since) * rate))
    for k in range(n):
        t = since + k / rate
        seq = None if sequence is None else sequence + int(round((t - since) * sent_rate))
        m.on_command(index, u, t, sequence=seq)
        m.select(t)


def test_one_source_drives_and_its_silence_stops_the_robot_once():
    m = mux()
    assert m.select(0.0).reason == 'silent' and m.watchdog_stops == 0  # nothing yet
    feed(m, 0, GO, 0.0, 1.0)
    np.testing.assert_array_equal(m.select(0.95).u, GO)
    assert m.select(0.95).source == 0
    assert m.select(0.9 + TIMEOUT + 0.01).reason == 'silent'
    m.select(3.0)
    assert m.watchdog_stops == 1 and m.stopped


def test_a_command_stamped_longer_ago_than_the_timeout_is_refused_as_if_it_never_came():
    m = mux('teleop/cmd_vel', 'cmd_vel')
    feed(m, 1, GO, 0.0, 1.0)
    # After an outage, the joystick's queued command arrives 0.6 s late: refused, and the
    # controller keeps the robot (a stale message gives its source no say).
    assert not m.on_command(0, TELEOP, 1.0, stamp=1.0 - TIMEOUT - 0.1)
    assert m.select(1.0).source == 1 and m.commands_stale == 1
    assert m.on_command(0, TELEOP, 1.05, stamp=1.05 - TIMEOUT + 0.01)  # late, not stale
    assert m.select(1.05).source == 0
    assert m.assess(1.05)[2]['cmd_vel_stale'] == 1
    assert m.on_command(1, GO, 1.1, stamp=None)  # unstamped: taken as it comes


def test_a_higher_priority_source_overrides_while_it_speaks():
    m = mux('teleop/cmd_vel', 'cmd_vel')
    feed(m, 1, GO, 0.0, 3.0)
    np.testing.assert_array_equal(m.select(0.5).u, GO)
    feed(m, 0, TELEOP, 1.0, 1.5)  # the joystick, for half a second
    np.testing.assert_array_equal(m.select(1.45).u, TELEOP)
    assert m.select(1.45).source == 0
    # Silent for cmd_vel_timeout, the joystick gives the robot back to the controller.
    assert m.select(1.4 + TIMEOUT + 0.01).source == 1
    assert m.watchdog_stops == 0
    _, _, values = m.assess(2.5)
    assert values['command_source'] == 'cmd_vel'


def test_a_contested_source_holds_the_robot_names_its_publishers_and_lets_go():
    m = mux()
    m.set_publishers(0, ['/nmpc_controller'])
    feed(m, 0, GO, 0.0, 1.0)
    m.set_publishers(0, ['/nmpc_controller', '/intruder'])
    m.on_command(0, np.array([2.0, 0.0]), 1.0)
    selection = m.select(1.0)
    assert selection.reason == 'contested' and not np.any(selection.u)
    errors, _, values = m.assess(1.0)
    assert len(errors) == 1 and '/intruder' in errors[0] and '/nmpc_controller' in errors[0]
    assert values['cmd_vel.publishers'] == 2 and m.commands_refused == 1
    m.set_publishers(0, ['/nmpc_controller'])  # the intruder left
    m.on_command(0, GO, 1.1)
    np.testing.assert_array_equal(m.select(1.1).u, GO)
    assert m.assess(1.1)[0] == []


def test_writers_dds_matched_count_before_the_graph_names_them():
    m = mux()
    m.set_publishers(0, ['/nmpc_controller'], writers=2)
    m.on_command(0, GO, 0.0)
    assert m.select(0.0).reason == 'contested'
    assert '1 not yet named' in m.assess(0.0)[0][0]


def test_a_contested_but_silent_source_gives_way_to_the_next():
    m = mux('teleop/cmd_vel', 'cmd_vel')
    m.set_publishers(0, ['/joy_a', '/joy_b'])  # two idle joysticks
    feed(m, 1, GO, 0.0, 1.0)
    np.testing.assert_array_equal(m.select(0.95).u, GO)
    errors, warnings, _ = m.assess(0.95)
    assert errors == [] and any('/joy_a' in w and 'none is publishing' in w for w in warnings)


def test_a_flood_is_refused_named_and_the_source_comes_back_after_it():
    m = mux(max_rate=500.0)
    # The node takes at most 500 per second; the sequence numbers say 40,000 were sent.
    feed(m, 0, GO, 0.0, 1.0, rate=400.0, sequence=1, sent_rate=40000.0)
    selection = m.select(1.0)
    assert selection.reason == 'flooded' and not np.any(selection.u)
    errors, _, values = m.assess(1.0)
    assert errors and 'flooded' in errors[0] and '40,000' in errors[0]
    assert values['cmd_vel.rate_hz'] == pytest.approx(40000.0, rel=0.01)
    assert m.flooded(0, 1.0)
    # The flood stops; the controller's 10 Hz goes on.  Refused for FLOOD_HOLD after the last
    # flooded window, then one sane window ends the probation.
    last = 40000 + 1
    feed(m, 0, GO, 1.0, 4.0, rate=10.0, sequence=last, sent_rate=10.0)
    assert m.select(1.0 + FLOOD_HOLD - 0.05).reason == 'flooded'
    np.testing.assert_array_equal(m.select(3.95).u, GO)
    assert not m.flooded(0, 4.0) and m.assess(3.95)[0] == []


def test_a_steady_controller_is_never_a_flood():
    m = mux(max_rate=50.0)
    feed(m, 0, GO, 0.0, 10.0, rate=40.0, sequence=1, sent_rate=40.0)
    assert m.select(9.99).source == 0
    assert m.assess(9.99)[2]['cmd_vel.rate_hz'] == pytest.approx(40.0, rel=0.05)


def test_without_sequence_numbers_the_taken_messages_are_counted():
    m = mux(max_rate=50.0)
    feed(m, 0, GO, 0.0, 1.0, rate=200.0)
    assert m.select(1.0).reason == 'flooded'


def test_the_e_stop_is_latched_until_released():
    m = mux()
    feed(m, 0, GO, 0.0, 1.0)
    m.e_stop(True, 1.0)
    feed(m, 0, GO, 1.0, 3.0)  # the controller keeps commanding
    assert m.select(2.95).reason == 'e_stop' and not np.any(m.select(2.95).u)
    _, warnings, values = m.assess(2.95)
    assert values['e_stop'] is True and values['e_stops'] == 1 and 'e_stop' in warnings[0]
    m.e_stop(True, 3.0)  # engaged again: still one engagement
    m.e_stop(False, 3.0)
    m.on_command(0, GO, 3.05)
    np.testing.assert_array_equal(m.select(3.05).u, GO)
    assert m.e_stops == 1 and m.commands_refused == 20


def test_an_unreadable_command_counts_and_stops():
    m = mux()
    m.on_command(0, GO, 0.0)
    m.on_command(0, None, 0.1, 'not finite')
    assert not np.any(m.select(0.1).u) and m.commands_rejected == 1


@pytest.mark.parametrize('sources', [(), ('cmd_vel', '/cmd_vel'), ('',)])
def test_sources_must_be_distinct_topics(sources):
    with pytest.raises(ConfigError, match='command.sources'):
        CommandConfig(sources=sources)


def test_a_flood_beside_the_controller_is_seen_through_both_writers_numbers():
    m = mux(max_rate=500.0)
    m.set_publishers(0, ['/nmpc_controller', '/flooder'])
    controller, flooder = 300, 7
    for k in range(40):  # 1 s; the node takes 40 messages, alternately from each writer
        t = k / 40
        if k % 2:
            controller += 1
            m.on_command(0, GO, t, sequence=controller)
        else:
            flooder = 7 + int(t * 30000)
            m.on_command(0, np.zeros(2), t, sequence=flooder)
    errors, _, values = m.assess(1.0)
    assert values['cmd_vel.rate_hz'] == pytest.approx(30000.0, rel=0.05)
    assert any('contested' not in e and 'flooded by /flooder, /nmpc_controller' in e
               for e in errors), errors


def test_what_was_sent_while_the_node_did_not_listen_is_not_a_flood():
    m = mux(max_rate=500.0)
    feed(m, 0, GO, 0.0, 1.0, rate=400.0, sequence=1, sent_rate=40000.0)
    assert m.flooded(0, 1.0)
    # The node sheds the source until the hold is over; the flood ends meanwhile, the
    # controller's numbers have moved on by what the flooder sent, then 10 Hz.
    m.listening_again(0)
    feed(m, 0, GO, 1.0 + FLOOD_HOLD, 4.0, rate=10.0, sequence=90000, sent_rate=10.0)
    np.testing.assert_array_equal(m.select(2.5).u, GO)

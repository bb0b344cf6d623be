"""What a loop reports (loop/status.py): levels and log lines."""

from p3at_nmpc.loop.status import ERROR, MemoryLog, OK, WARN, worst


def test_the_worst_level_and_its_messages_in_order():
    assert worst([], [], 'tracking') == (OK, 'tracking')
    assert worst([], ['slow'], 'tracking') == (WARN, 'slow')
    assert worst(['inside'], ['slow'], 'tracking') == (ERROR, 'inside; slow')


def test_the_memory_log_keeps_every_line():
    log = MemoryLog()
    log.info('a')
    log.warning('b', every=5.0)
    log.warning('b', every=5.0)
    assert log.lines == [('info', 'a'), ('warning', 'b'), ('warning', 'b')]

"""The plant's loop (loop/plant_loop.py): the held command, the watchdog, the samples."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.loop.plant_loop import PlantLoop
from p3at_nmpc.loop.status import ERROR, MemoryLog, OK, WARN
from p3at_nmpc.plant import Plant, PlantConfig
import pytest

NO_NOISE = SharedConfig(alpha=(0.0, 0.0, 0.0, 0.0), obstacles_x=(), obstacles_y=(),
                        obstacles_radius=())
START = 500.0


def ticks(loop: PlantLoop, since: float, until: float, rate: float = 100.0) -> list:
    """Tick at ``rate`` from ``since`` (exclusive) to ``until``; the samples taken."""
    out = []
    for k in range(1, int(round((until - since) * rate)) + 1):
        out.extend(loop.tick(since + k / rate))
    return out


def test_a_held_command_drives_the_unicycle_and_samples_come_every_dt():
    loop = PlantLoop(Plant(NO_NOISE, PlantConfig(cmd_vel_timeout=60.0)), START)
    first = loop.sample(START)
    assert first.t == START and first.measurement is not None
    loop.on_command(np.array([0.5, 0.0]), START)
    samples = ticks(loop, START, START + 1.0)
    assert [round(s.t - START, 6) for s in samples] == pytest.approx(
        [0.1 * k for k in range(1, 11)])
    x0 = np.array(NO_NOISE.initial_pose)
    expected = x0[:2] + 0.5 * 1.0 * np.array([np.cos(x0[2]), np.sin(x0[2])])
    np.testing.assert_allclose(samples[-1].pose[:2], expected, atol=1e-9)
    assert loop.status().level == OK and loop.status().values['loop_rate_hz'] > 0.0


def test_the_watchdog_stops_the_robot_and_counts():
    log = MemoryLog()
    loop = PlantLoop(Plant(NO_NOISE), START, log)
    loop.on_command(np.array([1.0, 0.0]), START)
    ticks(loop, START, START + 1.0)  # cmd_vel_timeout 0.5 s: it drove 0.5 s
    moved = np.hypot(*(loop.plant.state[:2] - np.array(NO_NOISE.initial_pose[:2])))
    assert moved == pytest.approx(0.5, abs=0.011)
    assert loop.watchdog_stops == 1 and any('no valid cmd_vel' in t for _, t in log.lines)
    status = loop.status()
    assert status.level == WARN and 'stopped' in status.message


def test_a_command_that_cannot_be_read_counts_and_stops():
    loop = PlantLoop(Plant(NO_NOISE), START)
    loop.on_command(np.array([1.0, 0.0]), START)
    loop.on_command(None, START + 0.1, 'cmd_vel is not finite')
    ticks(loop, START, START + 0.3)
    assert loop.cmd_vel_rejected == 1
    np.testing.assert_array_equal(loop.held_command(START + 0.3), [0.0, 0.0])


def test_a_stall_of_the_loop_integrates_at_most_one_second():
    loop = PlantLoop(Plant(NO_NOISE), START)
    loop.on_command(np.array([1.0, 0.0]), START)
    loop.plant.config = PlantConfig(cmd_vel_timeout=60.0)
    loop.tick(START + 5.0)  # a suspended process wakes up
    moved = np.hypot(*(loop.plant.state[:2] - np.array(NO_NOISE.initial_pose[:2])))
    assert moved == pytest.approx(1.0, abs=1e-9)


def test_a_late_tick_still_integrates_at_rate_and_samples_every_dt():
    regular = PlantLoop(Plant(SharedConfig(), PlantConfig(cmd_vel_timeout=60.0)), START)
    late = PlantLoop(Plant(SharedConfig(), PlantConfig(cmd_vel_timeout=60.0)), START)
    for loop in (regular, late):
        loop.sample(START)
        loop.on_command(np.array([0.5, 0.4]), START)
    expected = ticks(regular, START, START + 1.0)
    got = ticks(late, START, START + 0.3) + late.tick(START + 0.77) + ticks(
        late, START + 0.77, START + 1.0 - 0.0001, rate=1 / 0.0299) + late.tick(START + 1.0)
    assert [s.t for s in got] == pytest.approx([s.t for s in expected], abs=1e-9)
    for a, b in zip(got, expected):  # the same noise, the same steps: the same samples
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)
        np.testing.assert_allclose(a.measurement.ranges, b.measurement.ranges, atol=1e-9)


def test_ticks_slower_than_the_rate_are_a_warning():
    loop = PlantLoop(Plant(NO_NOISE, PlantConfig(cmd_vel_timeout=60.0)), START)
    loop.on_command(np.array([0.5, 0.0]), START)
    ticks(loop, START, START + 2.0, rate=100.0)
    assert loop.status().level == OK
    ticks(loop, START + 2.0, START + 4.0, rate=50.0)  # the process starved: 50 ticks/s
    status = loop.status()
    assert status.level == WARN and 'ticking at 50 Hz of rate 100 Hz' in status.message
    assert status.values['loop_rate_hz'] == pytest.approx(50.0, rel=0.05)


def test_a_collision_is_an_error_and_each_sample_carries_its_least_clearance():
    world = SharedConfig(alpha=(0.0, 0.0, 0.0, 0.0), obstacles_x=(2.3,), obstacles_y=(0.5,),
                         obstacles_radius=(0.2,), initial_pose=(2.3, 0.0, np.pi / 2))
    loop = PlantLoop(Plant(world), START)
    loop.sample(START)
    loop.on_command(np.array([1.0, 0.0]), START)
    samples = ticks(loop, START, START + 0.45)
    assert min(s.clearance for s in samples) < 0.0 and loop.plant.collisions == 1
    assert samples[0].clearance == pytest.approx(0.2, abs=0.011)  # at 0.1 s: 0.4 m - 0.2
    assert loop.status().level == ERROR


def test_silent_sensors_give_samples_without_measurements():
    loop = PlantLoop(Plant(NO_NOISE, PlantConfig(sensors_enabled=False)), START)
    assert loop.sample(START).measurement is None

"""The plant's loop (loop/plant_loop.py): the held command, the watchdog, samples, scans."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.loop.plant_loop import PlantLoop
from p3at_nmpc.loop.status import ERROR, MemoryLog, OK, WARN
from p3at_nmpc.perception.laser import LaserConfig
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


# --- the laser --------------------------------------------------------------------------------


AHEAD = SharedConfig(alpha=(0.0, 0.0, 0.0, 0.0), initial_pose=(0.0, 0.0, 0.0),
                     obstacles_x=(4.0,), obstacles_y=(0.0,), obstacles_radius=(0.5,),
                     obstacles_velocity_x=(-0.5,), obstacles_velocity_y=(0.0,),
                     laser_mount=(0.16, 0.0, 0.0))


def test_scans_come_at_the_scan_rate_with_their_own_stamps():
    laser = LaserConfig(enabled=True, rate=37.5, sigma=0.0)
    loop = PlantLoop(Plant(AHEAD, PlantConfig(cmd_vel_timeout=60.0)), START, laser=laser)
    first = loop.scan(START)
    scans = []
    for k in range(1, 201):  # 2 s at 100 Hz
        loop.tick(START + k / 100.0)
        scans.extend(loop.drain_scans())
    assert loop.drain_scans() == []
    assert first.t == START and len(scans) == 75
    np.testing.assert_allclose([s.t - START for s in scans],
                               [k / 37.5 for k in range(1, 76)], atol=1e-9)
    # Each scan is cast at its own time: the obstacle comes at 0.5 m/s, the robot stands.
    ahead = laser.count // 2
    for scan in [first] + scans:
        assert scan.ranges[ahead] == pytest.approx(4.0 - 0.5 * (scan.t - START) - 0.5 - 0.16,
                                                   abs=1e-9)
    assert len(first.ranges) == laser.count and first.angle_min == laser.angle_min


def test_landing_on_scan_times_keeps_the_samples():
    plain = PlantLoop(Plant(SharedConfig(), PlantConfig(cmd_vel_timeout=60.0)), START)
    scanning = PlantLoop(Plant(SharedConfig(), PlantConfig(cmd_vel_timeout=60.0)), START,
                         laser=LaserConfig(enabled=True, rate=37.5))  # between the steps
    for loop in (plain, scanning):
        loop.on_command(np.array([0.5, 0.4]), START)
    expected, got = ticks(plain, START, START + 1.0), ticks(scanning, START, START + 1.0)
    assert [s.t for s in got] == pytest.approx([s.t for s in expected], abs=1e-12)
    for a, b in zip(got, expected):  # the same noise draws; steps split at scan times
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)
        np.testing.assert_allclose(a.measurement.ranges, b.measurement.ranges, atol=1e-12)
    # The first at the first step (no scan was taken at the start), then at k / 37.5 s.
    assert len(scanning.drain_scans()) == 38 and plain.drain_scans() == []


@pytest.mark.parametrize('plant_config, laser', [
    (PlantConfig(), LaserConfig(enabled=False)),
    (PlantConfig(sensors_enabled=False), LaserConfig(enabled=True)),
    (PlantConfig(), None),
])
def test_no_scans_while_the_laser_or_the_sensors_are_off(plant_config, laser):
    loop = PlantLoop(Plant(AHEAD, plant_config), START, laser=laser)
    ticks(loop, START, START + 0.5)
    assert not loop.scanning and loop.drain_scans() == []


def test_a_laser_turned_on_scans_from_then_on():
    loop = PlantLoop(Plant(AHEAD), START, laser=LaserConfig(enabled=False))
    ticks(loop, START, START + 1.0)
    loop.laser = LaserConfig(enabled=True, rate=10.0)
    ticks(loop, START + 1.0, START + 1.5)
    # The first at the first step after the change, then every 0.1 s from the change.
    stamps = [round(s.t - START, 6) for s in loop.drain_scans()]
    assert stamps == [1.01, 1.1, 1.2, 1.3, 1.4, 1.5]

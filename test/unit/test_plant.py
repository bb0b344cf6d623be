"""
Tests of the simulated P3-AT: noise statistics, determinism, bounds, sensors, collisions.

Statistical tests use fixed seeds, so they are deterministic, and bounds at a stated
confidence level: a correct plant passes each of them with probability 99.9 % for a random
seed.  The noise mean is known (zero), so ``sum(n^2) / sigma^2`` is chi-square with as many
degrees of freedom as draws, and the sample mean is normal with standard deviation
``sigma / sqrt(n)``.
"""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.model import landmark_measurement_np, MotionNoise, rk4_np, wrap_angle
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.perception.laser import LaserConfig
from p3at_nmpc.plant import Plant, PlantConfig
import pytest
from scipy import stats

CONFIDENCE = 0.999
Z = stats.norm.ppf(0.5 + CONFIDENCE / 2)  # two-sided normal quantile, about 3.29
NO_NOISE = (0.0, 0.0, 0.0, 0.0)
ALPHA = (0.02, 0.005, 0.003, 0.04)
LANDMARKS = {'landmarks_x': (4.0, -4.0, -4.0, 4.0), 'landmarks_y': (4.0, 4.0, -4.0, -4.0)}
NO_OBSTACLES = {'obstacles_x': (), 'obstacles_y': (), 'obstacles_radius': ()}


def shared(**overrides) -> SharedConfig:
    """Build a world without obstacles, starting at the origin facing +x, with ``overrides``."""
    values = {'initial_pose': (0.0, 0.0, 0.0), **NO_OBSTACLES, **LANDMARKS}
    values.update(overrides)
    return SharedConfig(**values)


def check_zero_mean_variance(samples: np.ndarray, variance: float) -> None:
    """Assert that zero-mean samples have ``variance``, two-sided at CONFIDENCE."""
    n = samples.size
    statistic = float(np.sum(samples**2)) / variance
    lo, hi = stats.chi2.ppf([(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2], n)
    assert lo <= statistic <= hi, (
        f'sample variance {np.mean(samples**2):.6g} vs {variance:.6g} (n = {n}): '
        f'chi-square {statistic:.1f} outside [{lo:.1f}, {hi:.1f}]')
    assert abs(samples.mean()) <= Z * np.sqrt(variance / n), 'mean is not zero'


# --- actuator noise (11)-(14) -----------------------------------------------------------------


@pytest.mark.parametrize('command', [(1.5, 0.5), (0.3, -1.8)])
def test_actuator_noise_has_the_variances_of_equation_14(command):
    u = np.array(command)
    draws = []
    for seed in range(1, 5):
        # One integration step per sample: each step draws the noise of one sample.
        plant = Plant(shared(alpha=ALPHA, seed=seed), PlantConfig(rate=10.0))
        for _ in range(2500):
            plant.step(u, 0.1)
            draws.append(plant.velocity() - u)
    draws = np.array(draws)
    expected = MotionNoise(ALPHA).variances(u)
    check_zero_mean_variance(draws[:, 0], expected[0])
    check_zero_mean_variance(draws[:, 1], expected[1])
    assert abs(stats.pearsonr(draws[:, 0], draws[:, 1])[0]) <= Z / np.sqrt(len(draws))


def test_actuator_noise_is_held_for_one_sample():
    plant = Plant(shared(alpha=ALPHA, dt=0.1), PlantConfig(rate=100.0))
    u = np.array([1.0, 0.5])
    per_substep = []
    for _ in range(30):  # three samples of ten 10-ms sub-steps
        plant.step(u, 0.01)
        per_substep.append(plant.velocity())
    per_substep = np.array(per_substep).reshape(3, 10, 2)
    for sample in per_substep:
        np.testing.assert_array_equal(sample, np.broadcast_to(sample[0], sample.shape))
    assert not np.array_equal(per_substep[0, 0], per_substep[1, 0])
    assert not np.array_equal(per_substep[1, 0], per_substep[2, 0])


def test_the_true_state_follows_the_real_control():
    plant = Plant(shared(alpha=ALPHA, initial_pose=(1.0, -1.0, 0.5)), PlantConfig(rate=100.0))
    u = np.array([1.2, -0.7])
    x0 = plant.state.copy()
    plant.step(u, 0.1)
    real = plant.velocity()
    assert not np.allclose(real, u)
    expected = rk4_np(x0, real, 0.1, substeps=10)
    np.testing.assert_allclose(plant.state[:2], expected[:2], atol=1e-12)
    assert plant.state[2] == pytest.approx(wrap_angle(expected[2]), abs=1e-12)
    assert plant.t == pytest.approx(0.1)


def test_zero_command_does_not_move_a_noisy_plant():
    plant = Plant(shared(alpha=(0.5, 0.5, 0.5, 0.5), initial_pose=(1.0, 2.0, 0.3)))
    for _ in range(50):
        plant.step(np.zeros(2), 0.1)
    np.testing.assert_array_equal(plant.state, [1.0, 2.0, 0.3])
    np.testing.assert_array_equal(plant.velocity(), [0.0, 0.0])


# --- sensor noise (Table I) -------------------------------------------------------------------


def test_sensor_noise_has_the_table_1_variances():
    config = shared(alpha=NO_NOISE, seed=11, initial_pose=(0.5, -0.3, 2.0),
                    sigma_heading=0.001, sigma_range=0.01, sigma_bearing=0.001)
    plant = Plant(config)
    true = landmark_measurement_np(plant.state, plant.landmarks)
    heading, ranges, bearings = [], [], []
    for _ in range(3000):
        z = plant.measure()
        assert list(z.landmark_ids) == [0, 1, 2, 3]
        heading.append(wrap_angle(z.heading - plant.state[2]))
        ranges.append(z.ranges - true[:, 0])
        bearings.append(wrap_angle(z.bearings - true[:, 1]))
    check_zero_mean_variance(np.array(heading), 0.001**2)
    check_zero_mean_variance(np.ravel(ranges), 0.01**2)
    check_zero_mean_variance(np.ravel(bearings), 0.001**2)


def test_sensor_noise_scales_with_the_configured_sigmas():
    plant = Plant(shared(alpha=NO_NOISE, seed=5, sigma_heading=0.05, sigma_range=0.2,
                         sigma_bearing=0.03))
    true = landmark_measurement_np(plant.state, plant.landmarks)
    samples = [plant.measure() for _ in range(2000)]
    check_zero_mean_variance(np.array([z.heading for z in samples]), 0.05**2)
    check_zero_mean_variance(np.ravel([z.ranges - true[:, 0] for z in samples]), 0.2**2)
    check_zero_mean_variance(
        np.ravel([wrap_angle(z.bearings - true[:, 1]) for z in samples]), 0.03**2)


def test_measurement_is_stamped_with_the_plant_time_or_the_given_time():
    plant = Plant(shared())
    plant.step(np.array([0.5, 0.0]), 0.3)
    assert plant.measure().t == pytest.approx(0.3)
    assert plant.measure(7.5).t == 7.5


def test_field_of_view_hides_landmarks_behind_the_sensor():
    # Facing +x with a 90 degree field of view: bearings within +-45 degrees are seen.
    config = shared(alpha=NO_NOISE, landmarks_x=(2.0, 0.0, 2.0, -2.0, 2.0),
                    landmarks_y=(0.0, 2.0, 1.8, 0.0, -2.2))
    plant = Plant(config, PlantConfig(field_of_view=np.pi / 2))
    assert list(plant.measure().landmark_ids) == [0, 2]


def test_max_range_hides_far_landmarks():
    config = shared(alpha=NO_NOISE, landmarks_x=(1.0, 5.0, 0.0, -2.9),
                    landmarks_y=(0.0, 0.0, -3.5, 0.0))
    plant = Plant(config, PlantConfig(max_range=3.0))
    z = plant.measure()
    assert list(z.landmark_ids) == [0, 3]
    assert z.ranges == pytest.approx([1.0, 2.9], abs=0.1)
    assert list(Plant(config).measure().landmark_ids) == [0, 1, 2, 3]


def test_clutter_makes_its_fraction_of_returns_wrong_and_leaves_the_other_draws():
    config = shared()
    clean, cluttered = Plant(config), Plant(config, PlantConfig(clutter=0.3))
    wrong_ids = wrong_ranges = total = 0
    for _ in range(500):
        a, b = clean.measure(), cluttered.measure()
        assert a.heading == b.heading and np.array_equal(a.bearings, b.bearings)
        wrong_ids += int(np.sum(a.landmark_ids != b.landmark_ids))
        wrong_ranges += int(np.sum(a.ranges != b.ranges))
        total += len(a.ranges)
    # 0.3 of the returns: half with another landmark's id, half with a wrong range
    assert wrong_ids / total == pytest.approx(0.15, abs=0.03)
    assert wrong_ranges / total == pytest.approx(0.15, abs=0.03)


def test_no_landmarks_gives_a_heading_only_measurement():
    z = Plant(shared(landmarks_x=(), landmarks_y=())).measure()
    assert z.has_heading
    assert z.landmark_ids.size == 0


# --- determinism and independent streams ------------------------------------------------------


def run(plant: Plant, samples: int = 40, measure: bool = True) -> tuple[np.ndarray, list]:
    """Drive ``plant`` along a fixed command sequence; return its states and measurements."""
    states, measurements = [], []
    for k in range(samples):
        if measure:
            measurements.append(plant.measure())
        plant.step(np.array([0.8 + 0.01 * k, 0.6 * np.sin(0.2 * k)]), 0.1)
        states.append(plant.state.copy())
    return np.array(states), measurements


def test_same_seed_gives_the_same_run():
    states_a, z_a = run(Plant(shared(seed=3)))
    states_b, z_b = run(Plant(shared(seed=3)))
    np.testing.assert_array_equal(states_a, states_b)
    for a, b in zip(z_a, z_b):
        assert a.heading == b.heading
        np.testing.assert_array_equal(a.ranges, b.ranges)


def test_different_seed_gives_a_different_run():
    states_a, z_a = run(Plant(shared(seed=3)))
    states_b, z_b = run(Plant(shared(seed=4)))
    assert not np.allclose(states_a, states_b)
    assert not np.allclose([z.ranges for z in z_a], [z.ranges for z in z_b])


def test_sensor_settings_do_not_change_the_true_path():
    reference, _ = run(Plant(shared(seed=8)))
    fewer_sensors = Plant(shared(seed=8, sigma_range=0.5),
                          PlantConfig(max_range=2.0, field_of_view=1.0))
    np.testing.assert_array_equal(run(fewer_sensors)[0], reference)
    np.testing.assert_array_equal(run(Plant(shared(seed=8)), measure=False)[0], reference)


def test_commands_do_not_change_the_sensor_noise():
    a, b = Plant(shared(seed=2)), Plant(shared(seed=2))
    for k in range(20):
        za, zb = a.measure(), b.measure()
        ra = za.ranges - landmark_measurement_np(a.state, a.landmarks)[:, 0]
        rb = zb.ranges - landmark_measurement_np(b.state, b.landmarks)[:, 0]
        np.testing.assert_allclose(ra, rb, atol=1e-12)
        assert wrap_angle(za.heading - a.state[2]) == pytest.approx(
            wrap_angle(zb.heading - b.state[2]), abs=1e-12)
        a.step(np.array([1.0, 0.3]), 0.1)
        b.step(np.array([0.2, -1.0]), 0.1)


# --- command handling (15) --------------------------------------------------------------------


@pytest.mark.parametrize('command, clipped', [
    ((5.0, -7.0), (2.0, -2.0)),
    ((-1.0, 0.5), (0.0, 0.5)),
    ((1.0, 2.5), (1.0, 2.0)),
    ((0.7, -0.3), (0.7, -0.3)),
])
def test_commands_are_clipped_to_the_bounds(command, clipped):
    plant = Plant(shared(alpha=NO_NOISE))
    np.testing.assert_array_equal(plant.clip(np.array(command)), clipped)
    plant.step(np.array(command), 0.1)
    np.testing.assert_allclose(plant.velocity(), clipped)
    expected = rk4_np(np.zeros(3), np.array(clipped), 0.1, substeps=10)
    np.testing.assert_allclose(plant.state, expected, atol=1e-12)


def test_configured_bounds_are_used():
    plant = Plant(shared(alpha=NO_NOISE, v_min=-0.5, v_max=1.0, w_max=0.4))
    np.testing.assert_array_equal(plant.clip(np.array([-3.0, 3.0])), [-0.5, 0.4])
    np.testing.assert_array_equal(plant.clip(np.array([3.0, -3.0])), [1.0, -0.4])


@pytest.mark.parametrize('command', [(float('nan'), 0.0), (0.0, float('inf')),
                                     (1.0,), (1.0, 0.0, 0.0)])
def test_invalid_command_raises_and_leaves_the_state(command):
    plant = Plant(shared())
    before = plant.state.copy()
    with pytest.raises(ValueError, match='two finite numbers'):
        plant.step(np.array(command), 0.1)
    np.testing.assert_array_equal(plant.state, before)


def test_actuator_faults_scale_and_offset_the_real_control():
    plant = Plant(shared(alpha=NO_NOISE),
                  PlantConfig(actuator_scale=(0.5, 2.0), actuator_bias=(0.1, -0.2)))
    plant.step(np.array([1.0, 0.5]), 0.1)
    np.testing.assert_allclose(plant.velocity(), [0.6, 0.8])


# --- collisions -------------------------------------------------------------------------------


def drive_straight(obstacles: dict, seconds: float = 3.0) -> tuple[Plant, np.ndarray]:
    """Drive at 1 m/s along +x from the origin without noise; return plant and clearances."""
    plant = Plant(shared(alpha=NO_NOISE, **obstacles))
    worst = [plant.step(np.array([1.0, 0.0]), 0.1) for _ in range(int(round(seconds / 0.1)))]
    return plant, np.array(worst)


def test_a_collision_is_counted_once_per_entry():
    plant, worst = drive_straight({'obstacles_x': (1.05,), 'obstacles_y': (0.0,),
                                   'obstacles_radius': (0.2,)})
    assert plant.collisions == 1
    assert plant.min_clearance == pytest.approx(-0.2, abs=1e-6)
    # Inside for 0.85 < x < 1.25: the samples ending at x = 0.9 .. 1.3 saw it.
    assert np.count_nonzero(worst < 0) == 5


def test_two_entries_count_two_collisions():
    plant, _ = drive_straight({'obstacles_x': (1.0, 2.0), 'obstacles_y': (0.0, 0.05),
                               'obstacles_radius': (0.2, 0.2)})
    assert plant.collisions == 2


def test_passing_by_is_no_collision():
    plant, worst = drive_straight({'obstacles_x': (1.5,), 'obstacles_y': (0.5,),
                                   'obstacles_radius': (0.3,)})
    assert plant.collisions == 0
    assert plant.min_clearance == pytest.approx(0.2, abs=1e-6)
    assert worst.min() == pytest.approx(0.2, abs=1e-6)


def test_without_obstacles_the_clearance_is_infinite():
    plant, worst = drive_straight(NO_OBSTACLES, seconds=0.5)
    assert plant.collisions == 0
    assert np.all(np.isinf(worst))


# --- moving obstacles -------------------------------------------------------------------------


MOVING = {'obstacles_x': (3.0, -2.0), 'obstacles_y': (0.0, 1.0), 'obstacles_radius': (0.3, 0.2),
          'obstacles_velocity_x': (-0.5, 0.0), 'obstacles_velocity_y': (0.25, 0.0)}


def test_a_moving_obstacle_is_where_its_velocity_says():
    plant = Plant(shared(alpha=NO_NOISE, **MOVING))
    for _ in range(20):
        plant.step(np.zeros(2), 0.1)
    moving, standing = plant.obstacles_now
    assert plant.t == pytest.approx(2.0)
    assert (moving.x, moving.y) == pytest.approx((2.0, 0.5))
    assert (standing.x, standing.y) == (-2.0, 1.0)
    assert plant.obstacles_moving
    assert (plant.obstacles_at(4.0)[0].x, plant.obstacles_at(4.0)[0].y) == pytest.approx(
        (1.0, 1.0))


def test_a_moving_obstacle_that_runs_into_a_standing_robot_is_a_collision():
    world = {'obstacles_x': (2.0,), 'obstacles_y': (0.0,), 'obstacles_radius': (0.25,),
             'obstacles_velocity_x': (-1.0,), 'obstacles_velocity_y': (0.0,)}
    plant = Plant(shared(alpha=NO_NOISE, **world))
    worst = [plant.step(np.zeros(2), 0.1) for _ in range(40)]  # it passes through by 2.25 s
    np.testing.assert_array_equal(plant.state, np.zeros(3))
    assert plant.collisions == 1
    assert plant.min_clearance == pytest.approx(-0.25, abs=1e-9)
    # Clearance |2 - t| - 0.25: inside for 1.75 < t < 2.25.
    assert worst[0] == pytest.approx(1.65)
    assert np.count_nonzero(np.array(worst) < 0) == 6  # samples ending at 1.8 .. 2.3 s


def test_a_runtime_change_of_the_obstacles_puts_them_there_now():
    plant = Plant(shared(alpha=NO_NOISE, **MOVING))
    for _ in range(10):
        plant.step(np.zeros(2), 0.1)
    plant.set_obstacles(plant.obstacles)  # the same list: nothing moves back
    assert plant.obstacles_now[0].x == pytest.approx(2.5)
    plant.set_obstacles((Obstacle(4.0, 0.0, 0.3, vx=-0.5),))
    assert plant.obstacles_now[0].x == pytest.approx(4.0)
    plant.step(np.zeros(2), 1.0)
    assert plant.obstacles_now[0].x == pytest.approx(3.5)


# --- the laser --------------------------------------------------------------------------------


def test_the_scan_sees_an_obstacle_from_the_mount_where_it_is_now():
    world = {'obstacles_x': (3.0,), 'obstacles_y': (0.0,), 'obstacles_radius': (0.5,),
             'obstacles_velocity_x': (-0.5,), 'obstacles_velocity_y': (0.0,)}
    laser = LaserConfig(enabled=True, sigma=0.0)
    plant = Plant(shared(alpha=NO_NOISE, laser_mount=(0.16, 0.0, 0.0), **world))
    ahead = laser.count // 2
    assert plant.scan(laser)[ahead] == pytest.approx(3.0 - 0.5 - 0.16)
    plant.step(np.zeros(2), 2.0)
    assert plant.scan(laser)[ahead] == pytest.approx(2.0 - 0.5 - 0.16)


def test_the_laser_noise_changes_no_other_draw():
    a, b = Plant(shared(alpha=ALPHA, seed=4)), Plant(shared(alpha=ALPHA, seed=4))
    # The laser's draws are its own stream, not a copy of the sensors' (or the actuator's).
    world = {'obstacles_x': (3.0,), 'obstacles_y': (0.0,), 'obstacles_radius': (0.5,)}
    c = Plant(shared(alpha=ALPHA, seed=4, **world))
    # One ray, to 2.34 m.
    laser = LaserConfig(enabled=True, sigma=1.0, angle_min=0.0, angle_max=0.001)
    z_laser = c.scan(laser)[0] - (3.0 - 0.5 - 0.16)
    z_heading = (c.measure().heading - c.state[2]) / c.shared.sigma_heading
    u = np.array([0.8, 0.3])
    c.step(u, 0.01)
    z_actuator = (c.velocity()[0] - u[0]) / np.sqrt(MotionNoise(ALPHA).variances(u)[0])
    assert min(abs(z_laser - z_heading), abs(z_laser - z_actuator)) > 1e-6
    u = np.array([0.8, 0.3])
    for _ in range(10):
        a.scan(LaserConfig(enabled=True))
        za, zb = a.measure(), b.measure()
        np.testing.assert_array_equal(za.ranges, zb.ranges)
        a.step(u, 0.1)
        b.step(u, 0.1)
        np.testing.assert_array_equal(a.state, b.state)

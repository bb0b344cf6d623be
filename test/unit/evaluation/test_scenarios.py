"""
The named scenarios: valid overrides of the shipped file, and the worlds they say they are.

Each scenario's description is a claim about its world (no obstacle, obstacles on the
circle, a start 0.3 m / 0.2 rad off); the world built from its overrides must be that.
"""

import math

import numpy as np
from p3at_nmpc.app.params import node_specs
from p3at_nmpc.app.params_file import load_parameters
from p3at_nmpc.config import from_values, param_specs, SharedConfig, validate_value
from p3at_nmpc.evaluation.scenarios import flat, Scenario, SCENARIOS
from p3at_nmpc.model import wrap_angle
from p3at_nmpc.trajectory import make_trajectory
import pytest
from support.paths import CONFIG

SHARED = {s.ros_name: s for s in param_specs(SharedConfig)}


def world(name: str) -> SharedConfig:
    """Return the shared world of a scenario over the shipped parameter file."""
    values = load_parameters([CONFIG], 'p3at_plant')
    values.update(SCENARIOS[name].overrides.get('/**', {}))
    return from_values(SharedConfig, values)


@pytest.mark.parametrize('name', SCENARIOS)
def test_every_override_is_a_valid_value_of_a_parameter_of_its_section(name):
    scenario = SCENARIOS[name]
    assert scenario.name == name and scenario.description and scenario.duration > 0
    for section, overrides in scenario.overrides.items():
        specs = SHARED if section == '/**' else node_specs(section)
        for parameter, value in overrides.items():
            assert parameter in specs, (section, parameter)
            validate_value(specs[parameter], value)
    world(name)  # and the fields agree with one another (equal lengths, ...)


def test_flat_merges_the_sections_into_one_mapping():
    scenario = Scenario('s', 'two sections', {'/**': {'dt': 0.2, 'seed': 3},
                                              'nmpc_controller': {'horizon_steps': 7}})
    assert flat(scenario) == {'dt': 0.2, 'seed': 3, 'horizon_steps': 7}
    assert flat(Scenario('empty', 'nothing')) == {}
    assert Scenario('d', 'default').duration == 140.0


def test_the_paper_is_the_file_as_shipped():
    assert SCENARIOS['paper'].overrides == {}
    assert world('paper') == from_values(SharedConfig, load_parameters([CONFIG], 'p3at_plant'))


def test_the_short_horizon_is_one_second_of_tenths():
    nmpc = SCENARIOS['paper_short_horizon'].overrides['nmpc_controller']
    assert nmpc['horizon_steps'] * nmpc['horizon_dt'] == pytest.approx(1.0)
    assert world('paper_short_horizon').dt == nmpc['horizon_dt'] == 0.1
    assert world('real_robot').dt == 0.25


@pytest.mark.parametrize('name', ['free_space', 'figure_eight'])
def test_scenarios_without_obstacles_have_none(name):
    shared = world(name)
    assert shared.obstacles_x == shared.obstacles_y == shared.obstacles_radius == ()


def _offset(shared: SharedConfig) -> tuple[float, float]:
    """Return how far the true start lies from the estimate: metres and radians."""
    pose, estimate = np.array(shared.initial_pose), np.array(shared.initial_estimate)
    return (float(np.hypot(*(pose[:2] - estimate[:2]))),
            abs(float(wrap_angle(pose[2] - estimate[2]))))


@pytest.mark.parametrize('name', ['figure_eight', 'off_origin'])
def test_the_run_starts_off_the_reference_by_0_3_m_and_0_2_rad(name):
    shared = world(name)
    start = make_trajectory(shared)(0.0)
    # the estimate is the reference's start; the robot is 0.3 m / 0.2 rad off it
    np.testing.assert_allclose(shared.initial_estimate, [start.x, start.y, start.theta],
                               atol=1e-3)
    distance, angle = _offset(shared)
    assert distance == pytest.approx(0.3) and angle == pytest.approx(0.2, abs=1e-3)


def test_off_origin_obstacles_sit_on_its_wider_faster_circle():
    shared = world('off_origin')
    assert shared.trajectory_center == (1.5, -1.0) and shared.trajectory_radius == 3.0
    assert shared.trajectory_speed > SharedConfig().trajectory_speed
    cx, cy = shared.trajectory_center
    for x, y in zip(shared.obstacles_x, shared.obstacles_y):
        assert math.hypot(x - cx, y - cy) == pytest.approx(shared.trajectory_radius, abs=1e-4)
    assert sorted(shared.obstacles_radius) == [0.25, 0.5]

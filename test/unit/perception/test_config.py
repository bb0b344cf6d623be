"""Tests of the perception parameters: their names, their defaults and their relation."""

from p3at_nmpc.config import ConfigError, from_values, param_specs, validate_value
from p3at_nmpc.perception.config import PerceptionConfig
import pytest


def test_every_parameter_is_under_obstacles_scan_but_the_switch():
    names = [spec.ros_name for spec in param_specs(PerceptionConfig)]
    assert names[0] == 'obstacles.from_scan'
    assert all(name.startswith('obstacles.scan.') for name in names[1:])
    assert len(set(names)) == len(names)


def test_every_default_is_valid_for_its_spec():
    for spec in param_specs(PerceptionConfig):
        assert validate_value(spec, spec.default) == spec.default, spec.ros_name


def test_values_by_ros_name():
    config = from_values(PerceptionConfig, {'obstacles.scan.gate': 0.8,
                                            'obstacles.from_scan': False})
    assert config.gate == 0.8 and config.from_scan is False


def test_an_empty_radius_interval_is_refused_in_one_line():
    with pytest.raises(ConfigError, match='radius_min') as error:
        from_values(PerceptionConfig, {'obstacles.scan.radius_min': 2.0})
    assert '\n' not in str(error.value)

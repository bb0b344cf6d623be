"""
Tests of the configuration schema: validation, one-line messages, relations, descriptions.

A bad value must be refused with one line that names the parameter and its allowed range,
because that line is all a node prints before it exits (docs/design.md, section 5).
"""

import dataclasses
import importlib
import math
import pkgutil

from hypothesis import given, settings
from hypothesis import strategies as st
import p3at_nmpc
from p3at_nmpc.config import (ConfigError, from_values, param, param_specs, ParamSpec,
                              SharedConfig, to_values, validate_value)
from p3at_nmpc.plant import PlantConfig
import pytest


def spec(cls: type, ros_name: str) -> ParamSpec:
    """Return the spec of ``cls``'s parameter ``ros_name``."""
    return next(s for s in param_specs(cls) if s.ros_name == ros_name)


def refusal(spec_: ParamSpec, value) -> str:
    """Return the message of the ConfigError that ``validate_value`` raises for ``value``."""
    with pytest.raises(ConfigError) as info:
        validate_value(spec_, value)
    return str(info.value)


def assert_one_line_naming(message: str, name: str, *fragments: str) -> None:
    """Assert that the message is one line quoting the parameter name and every fragment."""
    assert '\n' not in message
    assert f"'{name}'" in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


# --- scalars ----------------------------------------------------------------------------------


@pytest.mark.parametrize('value', [-1.0, 0.0, 1e-4, 10.5, 1e9])
def test_out_of_range_float_is_refused_with_its_range(value):
    message = refusal(spec(SharedConfig, 'dt'), value)
    assert_one_line_naming(message, 'dt', '[0.001, 10]', repr(value))


@pytest.mark.parametrize('value', [float('nan'), float('inf'), -float('inf')])
def test_non_finite_float_is_refused(value):
    message = refusal(spec(SharedConfig, 'noise.sigma_range'), value)
    assert_one_line_naming(message, 'noise.sigma_range', 'not finite', '[1e-06, 100]')


@pytest.mark.parametrize('value', ['0.1', None, True, [0.1], {'dt': 0.1}])
def test_wrong_type_for_a_float_is_refused(value):
    assert_one_line_naming(refusal(spec(SharedConfig, 'dt'), value), 'dt', 'not a number')


def test_open_lower_bound_excludes_the_bound():
    radius = spec(SharedConfig, 'trajectory.radius')
    assert_one_line_naming(refusal(radius, 0.0), 'trajectory.radius', '(0, 10000]')
    assert validate_value(radius, 1e-9) == 1e-9


def test_closed_bounds_include_the_bounds():
    dt = spec(SharedConfig, 'dt')
    assert validate_value(dt, 1e-3) == 1e-3
    assert validate_value(dt, 10.0) == 10.0


def test_integer_is_accepted_for_a_float():
    value = validate_value(spec(SharedConfig, 'dt'), 1)
    assert value == 1.0
    assert type(value) is float


def test_integer_parameter_refuses_fractions_and_accepts_whole_floats():
    seed = spec(SharedConfig, 'seed')
    assert_one_line_naming(refusal(seed, 1.5), 'seed', 'not an integer')
    assert_one_line_naming(refusal(seed, -1), 'seed', '[0, 2147483647]')
    assert_one_line_naming(refusal(seed, float('nan')), 'seed')
    assert_one_line_naming(refusal(seed, True), 'seed', 'not a number')
    value = validate_value(seed, 7.0)
    assert value == 7
    assert type(value) is int


def test_choices_are_listed_when_refused():
    message = refusal(spec(SharedConfig, 'trajectory.kind'), 'square')
    assert_one_line_naming(message, 'trajectory.kind', 'one of circle, figure_eight, waypoints')
    assert validate_value(spec(SharedConfig, 'trajectory.kind'), 'waypoints') == 'waypoints'


def test_boolean_parameter_takes_only_booleans():
    closed = spec(SharedConfig, 'trajectory.closed')
    assert_one_line_naming(refusal(closed, 1), 'trajectory.closed', 'not a boolean')
    assert_one_line_naming(refusal(closed, 'true'), 'trajectory.closed', 'true or false')
    assert validate_value(closed, False) is False


def test_string_parameter_takes_only_strings():
    assert_one_line_naming(refusal(spec(SharedConfig, 'trajectory.kind'), 3), 'trajectory.kind',
                           'not a string')


# --- arrays -----------------------------------------------------------------------------------


@pytest.mark.parametrize('value', [(1.0, 2.0), (1.0, 2.0, 3.0, 4.0), ()])
def test_array_of_wrong_length_is_refused(value):
    message = refusal(spec(SharedConfig, 'initial_pose'), value)
    assert_one_line_naming(message, 'initial_pose', 'exactly 3 elements', f'{len(value)} elements')


def test_array_elements_are_checked_for_type_finiteness_and_range():
    alpha = spec(SharedConfig, 'noise.alpha')
    assert_one_line_naming(refusal(alpha, [0.1, float('nan'), 0.1, 0.1]), 'noise.alpha',
                           'not finite')
    assert_one_line_naming(refusal(alpha, [0.1, -0.1, 0.1, 0.1]), 'noise.alpha', '[0, 10]')
    assert_one_line_naming(refusal(alpha, [0.1, 'x', 0.1, 0.1]), 'noise.alpha', 'not a number')


def test_an_obstacle_radius_below_a_millimetre_is_refused():
    # (19) divides by the inflated radius squared: 1e-200 m made it inf (a RuntimeWarning).
    radius = spec(SharedConfig, 'obstacles.radius')
    assert_one_line_naming(refusal(radius, [0.3, 1e-200]), 'obstacles.radius', '[0.001, 100]')
    assert validate_value(radius, [0.001]) == (0.001,)


def test_array_of_integers_becomes_a_tuple_of_floats():
    value = validate_value(spec(SharedConfig, 'initial_pose'), [1, 2, 3])
    assert value == (1.0, 2.0, 3.0)
    assert all(type(v) is float for v in value)


def test_array_accepts_any_sequence_and_none_as_empty():
    xs = spec(SharedConfig, 'landmarks.x')
    assert validate_value(xs, None) == ()
    assert validate_value(xs, range(3)) == (0.0, 1.0, 2.0)


@pytest.mark.parametrize('value', [1.0, 'abc', b'ab'])
def test_scalar_or_string_for_an_array_is_refused(value):
    assert_one_line_naming(refusal(spec(SharedConfig, 'landmarks.x'), value), 'landmarks.x',
                           'not a list')


def test_string_for_a_string_array_is_not_split_into_characters():
    strs = ParamSpec(field_name='names', ros_name='names', default=(), description='names',
                     kind='strs')
    assert validate_value(strs, ['ab', 'cd']) == ('ab', 'cd')
    assert_one_line_naming(refusal(strs, 'abc'), 'names', 'not a list')


# --- from_values / to_values and relations ----------------------------------------------------


def test_from_values_reads_ros_names_and_keeps_defaults():
    config = from_values(SharedConfig, {'dt': 0.2, 'landmarks.x': [1, 2],
                                        'landmarks.y': [3, 4], 'noise.alpha': [0, 0, 0, 0]})
    assert config.dt == 0.2
    assert config.landmarks_x == (1.0, 2.0)
    assert config.landmarks_y == (3.0, 4.0)
    assert config.alpha == (0.0, 0.0, 0.0, 0.0)
    assert config.trajectory_kind == SharedConfig().trajectory_kind


def test_from_values_refuses_a_bad_value_by_name():
    with pytest.raises(ConfigError, match=r"'trajectory\.speed'.*\(0, 2\]"):
        from_values(SharedConfig, {'trajectory.speed': 3.0})


def test_to_values_round_trips():
    config = SharedConfig(dt=0.05, seed=9, trajectory_kind='figure_eight')
    values = to_values(config)
    assert values['trajectory.kind'] == 'figure_eight'
    assert from_values(SharedConfig, values) == config


def test_prefix_applies_to_every_name():
    values = to_values(PlantConfig(), prefix='plant.')
    assert 'plant.sensors.max_range' in values
    assert from_values(PlantConfig, {'plant.rate': 50}, prefix='plant.').rate == 50.0


@pytest.mark.parametrize('values, names', [
    ({'landmarks.x': [1.0, 2.0], 'landmarks.y': [1.0]}, ['landmarks.x', 'landmarks.y']),
    ({'obstacles.x': [1.0], 'obstacles.y': [1.0], 'obstacles.radius': []},
     ['obstacles.x', 'obstacles.radius']),
    ({'obstacles.epsilon': [0.1, 0.1]}, ['obstacles.epsilon']),
    ({'trajectory.waypoints.x': [0, 1, 2], 'trajectory.waypoints.y': [0, 1]},
     ['trajectory.waypoints.x', 'trajectory.waypoints.y']),
    ({'trajectory.kind': 'waypoints', 'trajectory.waypoints.x': [0, 1],
      'trajectory.waypoints.y': [0, 1]}, ['trajectory.waypoints.x']),
    ({'limits.v_min': 1.0, 'limits.v_max': 1.0}, ['limits.v_min', 'limits.v_max']),
])
def test_relations_between_fields_are_checked(values, names):
    with pytest.raises(ConfigError) as info:
        from_values(SharedConfig, values)
    message = str(info.value)
    assert '\n' not in message
    for name in names:
        assert f"'{name}'" in message, message


def test_empty_obstacle_lists_are_consistent():
    config = from_values(SharedConfig, {'obstacles.x': [], 'obstacles.y': [],
                                        'obstacles.radius': []})
    assert config.obstacles_x == ()


# --- the schema itself ------------------------------------------------------------------------


def config_classes() -> list[type]:
    """Find every dataclass with param() fields in the package's importable modules."""
    found = {SharedConfig, PlantConfig}
    for info in pkgutil.walk_packages(p3at_nmpc.__path__, 'p3at_nmpc.'):
        try:
            module = importlib.import_module(info.name)
        except Exception:  # a module another engineer is still writing
            continue
        for value in vars(module).values():
            if (dataclasses.is_dataclass(value) and isinstance(value, type)
                    and value.__module__ == module.__name__ and any(param_specs(value))):
                found.add(value)
    return sorted(found, key=lambda c: f'{c.__module__}.{c.__qualname__}')


@pytest.mark.parametrize('cls', config_classes(), ids=lambda c: c.__qualname__)
def test_every_parameter_has_a_description_and_a_valid_default(cls):
    names = set()
    for s in param_specs(cls):
        assert s.description.strip(), s.ros_name
        assert '\n' not in s.description, s.ros_name
        assert s.ros_name not in names, f'duplicate parameter {s.ros_name}'
        names.add(s.ros_name)
        assert validate_value(s, s.default) == s.default, s.ros_name
        assert s.range_text()
    assert names


def test_param_infers_the_kind_from_the_default():
    @dataclasses.dataclass(frozen=True)
    class Example:
        a: float = param(1.0, 'a float')
        b: int = param(2, 'an int')
        c: bool = param(True, 'a bool')
        d: str = param('x', 'a str')
        e: tuple = param([1.0, 2.0], 'floats')
        f: tuple = param((1, 2), 'ints')
        g: tuple = param(('x',), 'strs')
        h: tuple = param((), 'empty floats', kind='floats')

    kinds = {s.field_name: s.kind_key for s in param_specs(Example)}
    assert kinds == {'a': 'float', 'b': 'int', 'c': 'bool', 'd': 'str', 'e': 'floats',
                     'f': 'ints', 'g': 'strs', 'h': 'floats'}
    assert Example().e == (1.0, 2.0)
    with pytest.raises(TypeError):
        param((), 'no kind for an empty tuple')


@settings(deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_any_float_is_either_accepted_in_range_or_refused(value):
    dt = spec(SharedConfig, 'dt')
    try:
        accepted = validate_value(dt, value)
    except ConfigError:
        assert not (math.isfinite(value) and 1e-3 <= value <= 10.0)
    else:
        assert 1e-3 <= accepted <= 10.0 and accepted == value

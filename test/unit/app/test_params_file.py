"""
Parameter files read without ROS, as rcl reads them: section patterns, nesting, file order.

The sections rcl applies to a node are those whose key is its name, its fully qualified
name or a ``/**`` / ``*`` pattern over it; a node's own section wins over the wildcards, a
later file over an earlier one, an override over every file.
"""

from p3at_nmpc.app.params_file import load_parameters, parse_assignment
from p3at_nmpc.config import ConfigError
import pytest
import yaml


def _file(tmp_path, name, document):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document))
    return path


def test_yaml_sections_match_as_rcl_matches_them(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'dt': 0.2, 'seed': 1}},
        '/**/p3at_plant': {'ros__parameters': {'seed': 2}},
        '/robot1/p3at_plant': {'ros__parameters': {'rate': 50.0}},
        'other_node': {'ros__parameters': {'seed': 9}},
        '/**/q': {'ros__parameters': {'nested': {'a': 1}, 'empty': []}},
    }))
    assert load_parameters([f], 'p3at_plant') == {'dt': 0.2, 'seed': 2}
    assert load_parameters([f], 'p3at_plant', '/robot1') == {'dt': 0.2, 'seed': 2, 'rate': 50.0}
    assert load_parameters([f], 'other_node')['seed'] == 9
    assert load_parameters([f], 'q') == {'dt': 0.2, 'seed': 1, 'nested.a': 1, 'empty': []}
    assert load_parameters([f], 'p3at_plant', overrides={'seed': 5})['seed'] == 5


def test_assignments_are_read_as_yaml():
    assert parse_assignment('obstacles.x=[1, 2.5]') == ('obstacles.x', [1, 2.5])
    assert parse_assignment('cmd_vel_stamped=true') == ('cmd_vel_stamped', True)
    with pytest.raises(ConfigError):
        parse_assignment('x=[1,')


def test_a_later_file_wins_and_its_wildcards_still_lose_to_its_own_section(tmp_path):
    first = _file(tmp_path, 'a.yaml', {'/**/p3at_plant': {'ros__parameters': {'rate': 50.0,
                                                                              'seed': 1}}})
    second = _file(tmp_path, 'b.yaml', {'p3at_plant': {'ros__parameters': {'seed': 3}},
                                        '/**': {'ros__parameters': {'seed': 2, 'dt': 0.5}}})
    assert load_parameters([first, second], 'p3at_plant') == {'rate': 50.0, 'seed': 3,
                                                              'dt': 0.5}
    assert load_parameters([second, first], 'p3at_plant') == {'rate': 50.0, 'seed': 1,
                                                              'dt': 0.5}


# rcl's wildcards (ROS 2 parameter files): ``*`` matches exactly one name token, ``**`` zero
# or more; these answers are rclpy's own, checked against its parser here.
@pytest.mark.parametrize('pattern, namespace, applies', [
    ('/**', '/', True),
    ('/**', '/a/b', True),
    ('/**/q', '/a/b', True),
    ('/*/q', '/a', True),
    ('/*/q', '/a/b', False),
    ('/a/*', '/a/b', False),
    ('/a/*', '/a', True),
    ('/a/q', '/a', True),
    ('/a/q', '/b', False),
    ('a/q', '/a', True),
    ('q', '/', True),
    ('q', '/a', False),
    ('/**/other', '/', False),
    ('/a/**', '/a/b', True),
    ('/a/**', '/a', True),
    ('/a/**', '/c', False),
])
def test_section_patterns_apply_as_rcl_applies_them(tmp_path, pattern, namespace, applies):
    path = _file(tmp_path, 'p.yaml', {pattern: {'ros__parameters': {'hit': True}}})
    assert ('hit' in load_parameters([path], 'q', namespace)) is applies


def test_an_empty_file_sets_nothing_and_an_empty_section_is_refused_as_rcl_refuses_it(tmp_path):
    empty = tmp_path / 'empty.yaml'
    empty.write_text('')
    assert load_parameters([empty], 'q') == {}
    assert load_parameters([empty], 'q', overrides={'x': 1}) == {'x': 1}
    blank = _file(tmp_path, 'blank.yaml', {'/**': {'ros__parameters': None}})
    with pytest.raises(ConfigError, match="'ros__parameters' of section '/\\*\\*' must be a "):
        load_parameters([blank], 'q')


@pytest.mark.parametrize('document, words', [
    ([1, 2], 'must be a mapping of node names'),
    ({'/**': {'dt': 0.1}}, "section '/\\*\\*' lacks 'ros__parameters'"),
    ({'q': 'text'}, "section 'q' lacks 'ros__parameters'"),
])
def test_a_malformed_file_is_a_config_error_naming_it(tmp_path, document, words):
    path = _file(tmp_path, 'bad.yaml', document)
    with pytest.raises(ConfigError, match=words) as err:
        load_parameters([path], 'q')
    assert str(path) in str(err.value)


def test_a_section_of_another_node_is_not_checked(tmp_path):
    path = _file(tmp_path, 'p.yaml', {'other': 'not a section', 'q': {'ros__parameters':
                                                                      {'a': 1}}})
    assert load_parameters([path], 'q') == {'a': 1}


@pytest.mark.parametrize('text, value', [
    ('a=1', 1),
    ('a = 2.5', 2.5),
    ('a=', None),
    ('a=[]', []),
    ("a='x=y'", 'x=y'),
    ('a=x=y', 'x=y'),
])
def test_an_assignment_splits_at_the_first_equals_sign(text, value):
    assert parse_assignment(text) == ('a', value)


@pytest.mark.parametrize('text, words', [
    ('novalue', 'expected NAME=VALUE'),
    ('=3', 'expected NAME=VALUE'),
    ('a\tb=3', 'expected NAME=VALUE'),
    ('x=[1,', "cannot read the value of 'x'"),
    ('x={a: 1', "cannot read the value of 'x'"),
])
def test_an_unreadable_assignment_is_one_line(text, words):
    with pytest.raises(ConfigError, match=words) as err:
        parse_assignment(text)
    assert '\n' not in str(err.value) and len(str(err.value)) < 300


#: rcl types a scalar by strtol, then strtod, else string (rcl_yaml_param_parser), so
#: ``1e3`` is a double and ``1_000`` a string to every node (PyYAML's YAML 1.1 reads them the
#: other way round): the tools read a file as the nodes do.
@pytest.mark.parametrize('text, rcl_value', [('1e3', 1000.0), ('1e-2', 0.01),
                                             ('1_000', '1_000'), ('9' * 5000, '9' * 5000)])
def test_scalars_are_typed_as_rcl_types_them(tmp_path, text, rcl_value):
    path = tmp_path / 'p.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n    x: {text}\n')
    assert load_parameters([path], 'q') == {'x': rcl_value}
    assert parse_assignment(f'x={text}') == ('x', rcl_value)

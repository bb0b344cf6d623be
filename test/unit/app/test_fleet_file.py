"""Fleet files (app/fleet_file.py): robots, their choices and overrides; refusals in one line."""

from p3at_nmpc.app.fleet_file import FleetRobot, read_fleet_file
from p3at_nmpc.app.params import route_overrides
from p3at_nmpc.config import ConfigError
import pytest


def write(tmp_path, text):
    path = tmp_path / 'fleet.yaml'
    path.write_text(text)
    return path


def test_robots_with_their_choices_defaults_and_overrides(tmp_path):
    fleet = read_fleet_file(write(tmp_path, """
robots:
  - {namespace: robot1, controller: dfl, set: {initial_pose: [0, 0, 0], seed: 3}}
  - namespace: robot2
    set: {"nmpc_controller:obstacles.x": [], path.file: /tmp/a b.yaml}
"""), estimator='ekf', controller='nmpc')
    assert fleet[0] == FleetRobot('robot1', 'ekf', 'dfl', ('initial_pose=[0, 0, 0]', 'seed=3'))
    assert (fleet[1].estimator, fleet[1].controller) == ('ekf', 'nmpc')
    routed = route_overrides(fleet[1].overrides, ['p3at_plant', 'nmpc_controller'])
    assert routed['nmpc_controller'] == {'obstacles.x': (), 'path.file': '/tmp/a b.yaml'}
    assert routed['p3at_plant'] == {}


@pytest.mark.parametrize('text, words', [
    ('robots: []', 'non-empty list'),
    ('- a\n- b', 'non-empty list'),
    ('robots: [{estimator: ekf}]', 'namespace None'),
    ('robots: [{namespace: 2robot}]', "namespace '2robot'"),
    ('robots: [{namespace: a/b}]', "namespace 'a/b'"),
    ('robots: [{namespace: r1}, {namespace: r1}]', "['r1'] are given more than once"),
    ('robots: [{namespace: r1, controller: pid}]', "controller 'pid' is not one of"),
    ('robots: [{namespace: r1, colour: red}]', "unknown keys ['colour']"),
    ('robots: [{namespace: r1, set: [seed, 3]}]', 'set must be a mapping'),
    ('robots: [r1]', 'must be a mapping'),
    ('robots: {r1: 1', 'not YAML'),
])
def test_a_wrong_file_is_refused_in_one_line_that_says_what(tmp_path, text, words):
    with pytest.raises(ConfigError, match=None) as err:
        read_fleet_file(write(tmp_path, text))
    message = str(err.value)
    assert words in message and '\n' not in message, message


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(ConfigError, match='--fleet .*missing.yaml'):
        read_fleet_file(tmp_path / 'missing.yaml')


def test_too_many_robots_are_refused(tmp_path):
    text = 'robots: [' + ', '.join(f'{{namespace: r{i}}}' for i in range(40)) + ']'
    with pytest.raises(ConfigError, match='40 robots; at most 32'):
        read_fleet_file(write(tmp_path, text))

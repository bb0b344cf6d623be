"""The shipped YAML, the README and the parameter schema agree; overrides are routed right."""

from __future__ import annotations

from pathlib import Path

from p3at_nmpc.app import roster
from p3at_nmpc.app.params import node_specs, parameter_tables, path_overrides, route_overrides
from p3at_nmpc.app.params_file import load_parameters
from p3at_nmpc.config import ConfigError, validate_value
import pytest
from support.paths import CONFIG, ROOT
import yaml


@pytest.mark.parametrize('node', roster.node_names() + (roster.SIMULATION,))
def test_shipped_yaml_sets_only_declared_parameters_with_valid_values(node):
    specs = node_specs(node)
    values = load_parameters([CONFIG], node)
    unknown = sorted(set(values) - set(specs))
    assert not unknown, f'{node} would warn about {unknown}'
    for name, value in values.items():
        validate_value(specs[name], value)  # raises ConfigError on a bad shipped value


def test_every_declared_parameter_is_documented_in_the_shipped_yaml():
    document = yaml.safe_load(CONFIG.read_text())
    present = set()
    for section in document.values():
        present |= set(section['ros__parameters'])
    text = CONFIG.read_text()
    for node in roster.node_names() + (roster.SIMULATION,):
        for name in node_specs(node):
            if node == 'p3at_recorder' and name == 'output':
                continue  # a per-run value: p3at launch and users set it
            assert name in present, f'{node}: {name} is missing from config/p3at.yaml'
    # robot_localization's ekf.yaml is the model: every parameter, or a group of parameter
    # lines, sits under a comment.
    lines = text.splitlines()

    def is_parameter(line: str) -> bool:
        stripped = line.strip()
        return bool(stripped) and not stripped.startswith('#') and not stripped.endswith(':')
    for i, line in enumerate(lines):
        if not is_parameter(line):
            continue
        j = i - 1
        while j >= 0 and is_parameter(lines[j]):
            j -= 1
        assert j >= 0 and lines[j].strip().startswith('#'), \
            f'config line {i + 1} ({line.strip()}) has no comment above it'


def test_readme_holds_the_current_parameter_tables():
    readme = (ROOT / 'README.md').read_text()
    start = readme.index('<!-- parameter tables')
    start = readme.index('\n', start) + 1
    end = readme.index('<!-- end of parameter tables -->')
    assert readme[start:end].strip() == parameter_tables().strip(), \
        'README parameter tables are stale: regenerate with python -m p3at_nmpc.app.params'


def test_overrides_go_only_to_nodes_that_declare_them():
    routed = route_overrides(['trajectory.speed=0.3', 'rate=200', 'flush_period=0.1'],
                             ['p3at_plant', 'p3at_recorder'])
    assert routed['p3at_plant'] == {'trajectory.speed': 0.3, 'rate': 200.0}
    assert routed['p3at_recorder'] == {'trajectory.speed': 0.3, 'flush_period': 0.1}
    routed = route_overrides(['p3at_plant:seed=7'], ['p3at_plant', 'p3at_recorder'])
    assert routed == {'p3at_plant': {'seed': 7}, 'p3at_recorder': {}}


@pytest.mark.parametrize('text, words', [
    ('no_such_parameter=1', "'no_such_parameter'"),
    ('rate=-5', "'rate'"),
    ('ghost_node:rate=5', "'ghost_node'"),
    ('rate', 'NAME=VALUE'),
])
def test_bad_overrides_are_refused_before_anything_starts(text, words):
    with pytest.raises(ConfigError, match=words):
        route_overrides([text], ['p3at_plant'])


def test_path_stands_for_the_kind_and_the_file_of_the_controllers(tmp_path, monkeypatch):
    folder = tmp_path / 'a # b: c'  # a name YAML would misread unquoted
    folder.mkdir()
    (folder / 'route.yaml').write_text('- [0, 0]\n- [1, 0]\n')
    monkeypatch.chdir(folder)
    overrides = path_overrides(Path('route.yaml'))
    assert path_overrides(None) == []
    nodes = ['p3at_plant', 'ekf_estimator', 'nmpc_controller', 'dfl_controller']
    routed = route_overrides(overrides, nodes)
    for node in nodes:
        assert routed[node]['trajectory.kind'] == 'path', node
    assert routed['nmpc_controller']['path.file'] == str(folder / 'route.yaml')
    assert routed['dfl_controller']['path.file'] == str(folder / 'route.yaml')
    assert 'path.file' not in routed['p3at_plant'] and 'path.file' not in routed['ekf_estimator']


def test_path_must_be_a_path_file_with_poses(tmp_path):
    (tmp_path / 'empty.yaml').write_text('poses: []\n')
    (tmp_path / 'bad.csv').write_text('0,0\n1,x\n')
    for name, words in (('missing.yaml', 'cannot read path file'),
                        ('empty.yaml', 'holds no poses'), ('bad.csv', 'is not x,y')):
        with pytest.raises(ConfigError, match=words):
            path_overrides(tmp_path / name)

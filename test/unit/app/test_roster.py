"""
The roster: one entry per node, found by executable, node name or command-line key.

setup.py reads ``roster.py`` before the package's dependencies are installed, so the module
must import only the standard library at its top; every class it names must exist and be
what its role needs (test_layout checks that the other places agree with it).
"""

import ast
import dataclasses
import importlib.util
import sys

from p3at_nmpc.app import roster
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.estimation.ekf import Ekf, EkfConfig
from p3at_nmpc.interfaces import Controller, Estimator
import pytest

ROLES = ('plant', 'estimator', 'controller', 'recorder')


def test_names_keys_and_executables_are_unique():
    for attribute in ('executable', 'node'):
        names = [getattr(e, attribute) for e in roster.ROSTER]
        assert len(set(names)) == len(names), attribute
    for role in ('estimator', 'controller'):
        keys = roster.choices(role)
        assert keys and len(set(keys)) == len(keys) and all(keys), role
    assert {e.role for e in roster.ROSTER} == set(ROLES)
    assert sorted(roster.STOP_ORDER) == sorted(ROLES)
    assert roster.STOP_ORDER[0] == 'controller' and roster.STOP_ORDER[-1] == 'recorder'


def test_lookups_find_each_entry_and_name_the_known_ones_otherwise():
    for e in roster.ROSTER:
        assert roster.entry(e.executable) is e and roster.by_node(e.node) is e
        if e.key:
            assert roster.chosen(e.role, e.key) is e
    assert roster.node_names() == tuple(e.node for e in roster.ROSTER)
    with pytest.raises(KeyError, match="unknown executable 'x_node'; known: plant_node"):
        roster.entry('x_node')
    with pytest.raises(KeyError, match="unknown node 'x'; known: p3at_plant"):
        roster.by_node('x')
    with pytest.raises(KeyError, match="unknown estimator 'nmpc'; known: ekf, mhe"):
        roster.chosen('estimator', 'nmpc')  # a key of another role


@pytest.mark.parametrize('e', roster.ROSTER, ids=lambda e: e.executable)
def test_each_entry_names_a_node_module_with_a_main(e):
    spec = importlib.util.find_spec(e.module)
    assert spec is not None and spec.origin.endswith(f'ros/{e.executable}.py'), e.module
    with open(spec.origin) as f:
        tree = ast.parse(f.read())
    assert 'main' in {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    module, name = e.node_class.split(':')  # what a shared process builds (ros/node_host.py)
    assert module == e.module
    assert name in {n.name for n in tree.body if isinstance(n, ast.ClassDef)}


@pytest.mark.parametrize('e', roster.ROSTER, ids=lambda e: e.executable)
def test_sections_are_configuration_dataclasses_the_shared_one_first(e):
    classes = roster.sections(e.node)
    assert classes[0] is SharedConfig
    assert all(dataclasses.is_dataclass(c) for c in classes)
    assert len(set(classes)) == len(classes)
    assert bool(e.key) == bool(e.core) == (e.role in ('estimator', 'controller'))


def test_the_simulation_reads_the_shared_world_and_the_transport():
    names = [c.__name__ for c in roster.sections(roster.SIMULATION)]
    assert names == ['SharedConfig', 'TransportConfig']
    assert roster.SIMULATION not in roster.node_names()


def test_load_imports_module_colon_name():
    assert roster.load('p3at_nmpc.config:SharedConfig') is SharedConfig
    with pytest.raises(AttributeError):
        roster.load('p3at_nmpc.config:NoSuchThing')


def test_build_makes_what_the_node_runs_from_its_own_section():
    shared = SharedConfig(dt=0.2)
    dfl = roster.build('controller', 'dfl', shared, {'kp': 2.5, 'detour_d1': 0.4})
    assert isinstance(dfl, DflController) and isinstance(dfl, Controller)
    assert dfl.config == DflConfig(kp=2.5, detour_d1=0.4)
    ekf = roster.build('estimator', 'ekf', shared, {'innovation_gate': 3.0})
    assert isinstance(ekf, Ekf) and isinstance(ekf, Estimator)
    assert ekf.config.innovation_gate == 3.0
    assert roster.build('estimator', 'ekf', shared).config == EkfConfig()
    with pytest.raises(KeyError, match="unknown controller 'pid'"):
        roster.build('controller', 'pid', shared)


def test_the_module_imports_only_the_standard_library_at_its_top():
    with open(roster.__file__) as f:
        tree = ast.parse(f.read())
    imported = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            imported |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, 'a relative import at the top of roster.py'
            imported.add(node.module.split('.')[0])
    assert imported and imported <= set(sys.stdlib_module_names) | {'__future__'}


def test_the_cli_entry_is_a_main_of_the_package():
    script, target = roster.CLI
    module, name = target.split(':')
    assert (script, name) == ('p3at', 'main')
    assert callable(roster.load(target))
    assert module == 'p3at_nmpc.app.cli'

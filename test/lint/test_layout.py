"""
The package's layout rules: a test file per core module, rclpy only in the nodes, one roster.

1. Every core module ``p3at_nmpc/<pkg>/<mod>.py`` (outside ``p3at_nmpc/ros``, not an
   ``__init__.py``) has ``test/unit/<pkg>/test_<mod>.py``, and that file imports the module;
   a top-level ``p3at_nmpc/<mod>.py`` maps to ``test/unit/test_<mod>.py``.  A module added
   without its tests fails here by name.
2. No core module imports rclpy (or the nodes' package) anywhere in its source, function
   bodies included, nor asks importlib for it; and importing every core module in a fresh
   interpreter leaves ``rclpy`` out of ``sys.modules``.
3. ``app/roster.py`` is the single list of nodes: setup.py's console scripts, the launcher's
   node specs, the CLI's ``--estimator`` / ``--controller`` choices, ``p3at launch``'s stop
   order, ``launch/p3at_nmpc.launch.py`` (run with stand-ins for ``launch`` and
   ``launch_ros``) and the executables tables of the README and docs/design.md agree with it.
"""

from __future__ import annotations

import argparse
import ast
import importlib.metadata
import json
from pathlib import Path
import re
import subprocess
import sys

from p3at_nmpc.app import roster
from p3at_nmpc.app.launcher import NodeSpec
import pytest
from support.launch_stubs import arguments, chosen_key, launch_description, nodes
from support.paths import ROOT

PACKAGE = ROOT / 'p3at_nmpc'
UNIT = ROOT / 'test' / 'unit'


# --- 1. a test file per core module --------------------------------------------------------

def core_modules(package: Path = PACKAGE) -> list[Path]:
    """Return the core modules of ``package``: outside ``ros/``, no ``__init__.py``."""
    return sorted(p for p in package.rglob('*.py')
                  if p.name != '__init__.py' and 'ros' not in p.relative_to(package).parts[:1]
                  and '__pycache__' not in p.parts)


def module_name(path: Path, package: Path = PACKAGE) -> str:
    """Return the dotted name of a module file of ``package``."""
    parts = path.relative_to(package.parent).with_suffix('').parts
    return '.'.join(parts)


def unit_test_file(path: Path, package: Path = PACKAGE, unit: Path = UNIT) -> Path:
    """Return the unit test file of a core module: ``test/unit/<pkg>/test_<mod>.py``."""
    relative = path.relative_to(package)
    return unit.joinpath(*relative.parts[:-1], f'test_{relative.name}')


def missing_tests(package: Path, unit: Path) -> list[str]:
    """Return the core modules of ``package`` without their test file under ``unit``."""
    return [str(p.relative_to(package.parent)) for p in core_modules(package)
            if not unit_test_file(p, package, unit).is_file()]


def imported_modules(tree: ast.AST, name: str = '') -> set[str]:
    """
    Return every module an AST imports, anywhere in it, as absolute dotted names.

    ``from a.b import c`` counts as ``a.b`` and ``a.b.c`` (``c`` may be a module);
    relative imports are resolved against the module ``name``.
    """
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split('.')[:-node.level]
                module = '.'.join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ''
            found.add(module)
            found |= {f'{module}.{alias.name}' for alias in node.names}
    return found


CORE = core_modules()


def test_there_are_core_modules_to_check():
    names = {module_name(p) for p in CORE}
    assert {'p3at_nmpc.config', 'p3at_nmpc.app.roster', 'p3at_nmpc.estimation.mhe'} <= names
    assert not any(name.startswith('p3at_nmpc.ros') for name in names)


@pytest.mark.parametrize('module', CORE, ids=lambda p: module_name(p))
def test_every_core_module_has_its_unit_test_file_which_imports_it(module):
    expected = unit_test_file(module)
    assert expected.is_file(), (f'{module.relative_to(ROOT)} has no test file: add '
                                f'{expected.relative_to(ROOT)}')
    name = module_name(module)
    imported = imported_modules(ast.parse(expected.read_text()))
    assert name in imported, f'{expected.relative_to(ROOT)} does not import {name}'
    for directory in expected.relative_to(UNIT).parents:
        assert (UNIT / directory / '__init__.py').is_file(), directory  # unique test names


def test_the_rule_catches_a_module_added_without_tests(tmp_path):
    package, unit = tmp_path / 'p3at_nmpc', tmp_path / 'unit'
    for path in ('__init__.py', 'top.py', 'ros/__init__.py', 'ros/node.py', 'sub/__init__.py',
                 'sub/done.py', 'sub/new.py'):
        (package / path).parent.mkdir(parents=True, exist_ok=True)
        (package / path).write_text('')
    for path in ('test_top.py', 'sub/test_done.py'):
        (unit / path).parent.mkdir(parents=True, exist_ok=True)
        (unit / path).write_text('')
    assert missing_tests(package, unit) == [str(Path('p3at_nmpc/sub/new.py'))]
    (unit / 'sub' / 'test_new.py').write_text('')
    assert missing_tests(package, unit) == []


# --- 2. rclpy only in the nodes ------------------------------------------------------------

def _forbidden(imported: set[str]) -> set[str]:
    return {m for m in imported if m == 'rclpy' or m.startswith('rclpy.')
            or m == 'p3at_nmpc.ros' or m.startswith('p3at_nmpc.ros.')}


def _dynamic_rclpy(tree: ast.AST) -> list[str]:
    """Return the strings naming rclpy that the source hands to an import function."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'attr', getattr(
                node.func, 'id', '')) in ('import_module', '__import__'):
            for arg in node.args:
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and \
                        arg.value.split('.')[0] == 'rclpy':
                    found.append(arg.value)
    return found


@pytest.mark.parametrize('module', CORE, ids=lambda p: module_name(p))
def test_no_core_module_imports_rclpy_anywhere_in_its_source(module):
    tree = ast.parse(module.read_text())
    bad = _forbidden(imported_modules(tree, module_name(module)))
    assert not bad, f'{module.relative_to(ROOT)} imports {sorted(bad)}'
    assert not _dynamic_rclpy(tree), module


def test_the_scan_sees_imports_in_function_bodies_and_relative_ones():
    source = ('def f():\n    import rclpy.node\n'
              'def g():\n    from ..ros import plant_node\n'
              'def h():\n    importlib.import_module("rclpy")\n')
    tree = ast.parse(source)
    assert _forbidden(imported_modules(tree, 'p3at_nmpc.app.x')) == {
        'rclpy.node', 'p3at_nmpc.ros', 'p3at_nmpc.ros.plant_node'}
    assert _dynamic_rclpy(tree) == ['rclpy']


def test_importing_every_core_module_leaves_rclpy_unloaded():
    names = [module_name(p) for p in CORE]
    probe = ('import importlib, json, sys\n'
             f'for name in {names!r}:\n'
             '    importlib.import_module(name)\n'
             'print(json.dumps(sorted(m for m in sys.modules if m == "rclpy" or '
             'm.startswith(("rclpy.", "p3at_nmpc.ros.")))))\n')
    result = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                            timeout=120, cwd=ROOT / 'test')
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.splitlines()[-1]) == []


# --- 3. one roster -------------------------------------------------------------------------

def _expected_scripts() -> dict[str, str]:
    scripts = {e.executable: f'{e.module}:main' for e in roster.ROSTER}
    scripts[roster.CLI[0]] = roster.CLI[1]
    return scripts


def test_setup_py_declares_one_console_script_per_roster_entry(tmp_path):
    # setuptools itself reads setup.py: egg_info writes the entry points it declares
    result = subprocess.run([sys.executable, 'setup.py', '-q', 'egg_info', '-e', str(tmp_path)],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    (entry_points,) = tmp_path.glob('*.egg-info/entry_points.txt')
    lines = entry_points.read_text().split('[console_scripts]')[1].strip().splitlines()
    declared = dict(line.replace(' ', '').split('=') for line in lines if line.strip())
    assert declared == _expected_scripts()


def test_the_installed_package_has_the_same_console_scripts():
    installed = {e.name: e.value for e in importlib.metadata.entry_points(
        group='console_scripts') if e.value.startswith('p3at_nmpc.')}
    assert installed == _expected_scripts(), 'reinstall: make setup'


def test_the_launcher_starts_the_roster_s_module_under_its_node_name():
    for e in roster.ROSTER:
        spec = NodeSpec(e.executable)
        assert spec.node_name == e.node
        assert spec.command()[1:3] == ['-m', e.module]
        assert (ROOT / Path(*e.module.split('.'))).with_suffix('.py').is_file(), e.module


def _choices(add_arguments) -> dict[str, list[str]]:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return {a.dest: list(a.choices) for a in parser._actions
            if a.dest in ('estimator', 'controller')}


def test_the_cli_offers_the_roster_s_estimators_and_controllers():
    from p3at_nmpc.app import sim_command
    from p3at_nmpc.ros import launch as ros_launch  # p3at launch (imports rclpy)
    expected = {role: list(roster.choices(role)) for role in ('estimator', 'controller')}
    assert _choices(sim_command.add_arguments) == expected
    assert _choices(ros_launch.add_arguments) == expected


def test_p3at_launch_stops_every_roster_node_controllers_first_recorder_last():
    from p3at_nmpc.ros.launch import STOP_ORDER
    assert sorted(STOP_ORDER) == sorted(e.executable for e in roster.ROSTER)
    roles = [roster.entry(exe).role for exe in STOP_ORDER]
    assert roles == sorted(roles, key=roster.STOP_ORDER.index)


def test_the_launch_file_starts_the_roster_s_nodes():
    description = launch_description()
    started = {n.kwargs['executable']: (n.kwargs['name'], chosen_key(n))
               for n in nodes(description)}
    assert {exe: name for exe, (name, _) in started.items()} == {
        e.executable: e.node for e in roster.ROSTER}
    for e in roster.ROSTER:
        if e.key:
            assert started[e.executable][1] == (e.role, e.key)
    declared = arguments(description)
    for role in ('estimator', 'controller'):
        assert declared[role].kwargs['choices'] == list(roster.choices(role))


@pytest.mark.parametrize('document', ['README.md', 'docs/design.md'])
def test_the_executables_tables_list_the_roster(document):
    text = (ROOT / document).read_text()
    table = text[text.index('| executable | node name | role |'):]
    table = table[:table.index('\n\n')]
    rows = re.findall(r'^\| `([a-z0-9_]+)` \| (`[a-z0-9_]+`|—) \|', table, re.MULTILINE)
    expected = [(e.executable, f'`{e.node}`') for e in roster.ROSTER] + [(roster.CLI[0], '—')]
    assert rows == expected

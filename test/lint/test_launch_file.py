"""
launch/p3at_nmpc.launch.py, for a full ROS 2 install: syntax, arguments and executables.

``ros2 launch`` is not on PyPI, so the file cannot run here; it is checked as source (and
test_colcon_build checks that it is installed into share/p3at_nmpc/launch).
"""

import ast

from p3at_nmpc.app.launcher import EXECUTABLES
from support.paths import ROOT

LAUNCH = ROOT / 'launch' / 'p3at_nmpc.launch.py'


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and
            getattr(n.func, 'id', getattr(n.func, 'attr', None)) == name]


def test_launch_file_declares_the_documented_arguments():
    tree = ast.parse(LAUNCH.read_text())
    declared = {c.args[0].value for c in _calls(tree, 'DeclareLaunchArgument')}
    assert {'estimator', 'controller', 'params_file', 'namespace', 'use_sim_time',
            'record'} <= declared
    defines = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in defines


def test_launch_file_starts_our_executables_under_their_node_names():
    tree = ast.parse(LAUNCH.read_text())
    literals = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)}
    for executable, (_, node_name) in EXECUTABLES.items():
        assert executable in literals and node_name in literals, executable

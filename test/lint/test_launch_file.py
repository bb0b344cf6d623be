"""
launch/p3at_nmpc.launch.py, for a full ROS 2 install: arguments and executables.

``ros2 launch`` is not on PyPI, so the file runs here with stand-ins for ``launch`` and
``launch_ros`` (:mod:`support.launch_stubs`) that record what it declares and starts;
test_colcon_build checks that it is installed into share/p3at_nmpc/launch and test_layout
that it starts the roster's nodes.
"""

import ast

from p3at_nmpc.app import roster
from support.launch_stubs import (arguments, chosen_key, launch_description, LAUNCH_FILE,
                                  nodes, SHARE)


def test_launch_file_declares_the_documented_arguments():
    declared = arguments(launch_description())
    assert {'estimator', 'controller', 'params_file', 'namespace', 'use_sim_time',
            'record'} <= set(declared)
    assert declared['params_file'].kwargs['default_value'] == f'{SHARE}/config/p3at.yaml'
    for role in ('estimator', 'controller'):
        argument = declared[role].kwargs
        assert argument['choices'] == list(roster.choices(role))
        assert argument['default_value'] in roster.choices(role)
    tree = ast.parse(LAUNCH_FILE.read_text())
    defines = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in defines


def test_every_node_gets_the_parameter_file_and_the_namespace():
    for node in nodes(launch_description()):
        kwargs = node.kwargs
        assert kwargs['package'] == 'p3at_nmpc'
        assert kwargs['namespace'].args == ('namespace',)
        params, sim_time = kwargs['parameters']
        assert params.args == ('params_file',)
        assert sim_time['use_sim_time'].args == ('use_sim_time',)


def test_launch_file_starts_the_roster_executables_under_their_node_names():
    started = {n.kwargs['executable']: n.kwargs['name'] for n in nodes(launch_description())}
    assert started == {e.executable: e.node for e in roster.ROSTER}


def test_exactly_one_estimator_and_one_controller_start_for_each_choice():
    description = launch_description()
    conditions = {n.kwargs['executable']: chosen_key(n) for n in nodes(description)}
    for role in ('estimator', 'controller'):
        for key in roster.choices(role):
            starting = [exe for exe, when in conditions.items() if when == (role, key)]
            assert starting == [roster.chosen(role, key).executable], (role, key)
    assert conditions['recorder_node'] == ('record', 'true')
    assert conditions['plant_node'] is None

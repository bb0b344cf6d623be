"""
The process launcher: the command line of a node, its overrides file, and a group's life.

The command line and the overrides are checked as data; one group of real node processes,
each started with a value it refuses (so that it stops at once, before any DDS traffic),
checks that output is captured, failures are seen and the stop order is kept.
"""

import os
import sys

from p3at_nmpc.app import roster
from p3at_nmpc.app.launcher import NodeGroup, NodeSpec, overrides_yaml, ros_environment
from p3at_nmpc.app.params_file import load_parameters
import pytest
import yaml


def test_the_environment_keeps_discovery_local_unless_told_otherwise():
    env = ros_environment({'PATH': '/bin'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['AMENT_PREFIX_PATH'] == sys.prefix
    assert env['PYTHONUNBUFFERED'] == '1' and env['PATH'] == '/bin'
    mine = ros_environment({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                            'AMENT_PREFIX_PATH': '/opt/ros'})
    assert (mine['ROS_AUTOMATIC_DISCOVERY_RANGE'], mine['AMENT_PREFIX_PATH']) == (
        'SUBNET', '/opt/ros')
    assert ros_environment()['PATH'] == os.environ['PATH']  # default: this process's


def test_overrides_reach_the_node_in_any_namespace(tmp_path):
    text = overrides_yaml('p3at_plant', {'rate': 50.0, 'initial_pose': (1.0, 2.0, 0.5),
                                         'obstacles.x': []})
    path = tmp_path / 'o.yaml'
    path.write_text(text)
    expected = {'rate': 50.0, 'initial_pose': [1.0, 2.0, 0.5], 'obstacles.x': []}
    for namespace in ('/', '/robot1', '/fleet/robot2'):
        assert load_parameters([path], 'p3at_plant', namespace) == expected
    assert load_parameters([path], 'p3at_recorder') == {}
    assert yaml.safe_load(text) == {'/**/p3at_plant': {'ros__parameters': expected}}


def test_the_command_line_runs_the_roster_module_with_the_overrides_last():
    spec = NodeSpec('mhe_node', ['base.yaml', 'more.yaml'], {'window': 2.0},
                    {'cmd_vel': 'robot/cmd_vel', 'odometry/filtered': 'odom'},
                    namespace='/robot1/', log_level='debug')
    assert spec.node_name == 'mhe_estimator' == roster.entry('mhe_node').node
    assert spec.command('over.yaml') == [
        sys.executable, '-m', 'p3at_nmpc.ros.mhe_node', '--ros-args',
        '--params-file', 'base.yaml', '--params-file', 'more.yaml',
        '--params-file', 'over.yaml',
        '-r', 'cmd_vel:=robot/cmd_vel', '-r', 'odometry/filtered:=odom',
        '-r', '__ns:=/robot1', '--log-level', 'debug']
    plain = NodeSpec('plant_node').command()
    assert plain == [sys.executable, '-m', 'p3at_nmpc.ros.plant_node', '--ros-args']


def test_an_unknown_executable_is_a_value_error_naming_the_known_ones():
    with pytest.raises(ValueError, match="unknown executable 'pid_node'; known: plant_node"):
        NodeSpec('pid_node').command()
    with pytest.raises(KeyError):
        NodeSpec('pid_node').node_name


def test_a_group_captures_output_sees_failures_and_stops_in_order(tmp_path):
    group = NodeGroup(tmp_path / 'logs')
    with group:
        plant = group.start(NodeSpec('plant_node', parameters={'dt': -1.0}))
        recorder = group.start(NodeSpec('recorder_node', parameters={'flush_period': 5.0}))
        for node in (plant, recorder):
            node.process.wait(60)
        assert group.failed() == [plant, recorder]
        assert not plant.alive() and plant.name == 'plant_node'
        assert plant.output() == ("error: parameter 'dt' = -1.0 is invalid: allowed "
                                  '[0.001, 10]\n')
        assert "'flush_period' = 5.0" in recorder.output()
        codes = group.stop(first=['plant_node'])
        assert list(codes.items()) == [('plant_node', 2), ('recorder_node', 2)]
    # by default (and on leaving the block) the last started stops first
    assert list(group.stop().items()) == [('recorder_node', 2), ('plant_node', 2)]
    assert sorted(os.listdir(tmp_path / 'logs')) == [
        '00_plant_node.log', '00_plant_node.params.yaml', '01_recorder_node.log',
        '01_recorder_node.params.yaml']
    assert plant.output().startswith('error:')  # readable after the stop too

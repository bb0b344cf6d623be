"""
The process launcher: the command line of a node, its overrides file, and a group's life.

The command line and the overrides are checked as data, and how nodes share processes; one
group of real node processes, each started with a value it refuses (so that it stops at once,
before any DDS traffic), checks that output is captured, failures are seen and the stop order
is kept, and a shared process refuses a bad value of one of its nodes alike.
"""

import os
import sys

from p3at_nmpc.app import roster
from p3at_nmpc.app.launcher import (HOST_MODULE, HostSpec, NodeGroup, NodeSpec, overrides_yaml,
                                    ros_environment, share_processes)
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


def _robot(namespace: str) -> list[NodeSpec]:
    return [NodeSpec(exe, ['p.yaml'], namespace=namespace)
            for exe in ('plant_node', 'ekf_node', 'dfl_node')]


def test_the_nodes_share_a_process_per_robot_or_one_for_the_fleet_the_recorder_its_own():
    recorder = NodeSpec('recorder_node', ['p.yaml'])
    specs = [recorder, *_robot('robot1'), *_robot('robot2')]
    assert share_processes(specs, 'node') == specs
    alone, first, second = share_processes(specs, 'robot')
    assert alone is recorder and first == HostSpec(tuple(specs[1:4])) and \
        second == HostSpec(tuple(specs[4:]))
    assert share_processes(specs, 'fleet') == [recorder, HostSpec(tuple(specs[1:]))]
    with pytest.raises(ValueError, match="process per 'host': choose one of node, robot"):
        share_processes(specs, 'host')
    assert first.executable == 'node_host' and first.nodes[0].nodes == (specs[1],)


def test_a_shared_process_gives_each_node_the_arguments_it_would_have_alone():
    host = HostSpec(tuple(_robot('robot1')))
    command = host.command(None, 'ekf.yaml', None)
    assert command[:3] == [sys.executable, '-m', HOST_MODULE]
    alone = [spec.command(over)[3:] for spec, over in zip(host.nodes, (None, 'ekf.yaml', None))]
    assert command[3:] == [word for spec, args in zip(host.nodes, alone)
                           for word in (spec.executable, *args, '--')]
    assert host.command()[3:8] == ['plant_node', '--ros-args', '--params-file', 'p.yaml', '-r']
    with pytest.raises(KeyError, match="unknown executable 'pid_node'"):
        HostSpec((NodeSpec('pid_node'),)).command()


def test_a_shared_process_refuses_a_bad_value_of_one_node_before_it_starts(tmp_path):
    host = HostSpec((NodeSpec('ekf_node', parameters={'dt': -1.0}, namespace='robot1'),
                     NodeSpec('plant_node', namespace='robot1')))  # never built
    with NodeGroup(tmp_path) as group:
        process = group.start(host)
        assert process.process.wait(60) == 2
        assert process.output() == ("error: parameter 'dt' = -1.0 is invalid: allowed "
                                    '[0.001, 10]\n')
    assert sorted(os.listdir(tmp_path)) == ['00_node_host.ekf_estimator.params.yaml',
                                            '00_node_host.log']

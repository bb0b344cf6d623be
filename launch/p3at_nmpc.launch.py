"""
The whole p3at_nmpc system for a full ROS 2 Jazzy install (ros2 launch).

    ros2 launch p3at_nmpc p3at_nmpc.launch.py estimator:=mhe controller:=nmpc \
        params_file:=/path/to/p3at.yaml namespace:=robot1 record:=true

Starts plant_node, the chosen estimator (ekf | mhe), the chosen controller (nmpc | dfl |
hybrid) and, with record:=true, recorder_node, all with one parameter file.  ``p3at launch``
is the same system for installs without ros2 launch (PyPI wheels).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from p3at_nmpc.app import roster

#: Command-line key -> (executable, node name), from the package's roster.
ESTIMATORS = {e.key: (e.executable, e.node) for e in roster.ROSTER if e.role == 'estimator'}
CONTROLLERS = {e.key: (e.executable, e.node) for e in roster.ROSTER if e.role == 'controller'}
PLANT = roster.entry('plant_node')
RECORDER = roster.entry('recorder_node')


def _chosen(argument, key, executable, name, params, namespace, use_sim_time):
    """Return a node started only when launch argument ``argument`` equals ``key``."""
    return Node(package='p3at_nmpc', executable=executable, name=name, namespace=namespace,
                parameters=[params, {'use_sim_time': use_sim_time}], output='screen',
                condition=IfCondition(PythonExpression(
                    ["'", LaunchConfiguration(argument), f"' == '{key}'"])))


def generate_launch_description():
    """Declare the arguments and the nodes."""
    default_params = os.path.join(get_package_share_directory('p3at_nmpc'), 'config',
                                  'p3at.yaml')
    params = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    use_sim_time = LaunchConfiguration('use_sim_time')
    arguments = [
        DeclareLaunchArgument('estimator', default_value='mhe', choices=list(ESTIMATORS),
                              description='state estimator'),
        DeclareLaunchArgument('controller', default_value='nmpc', choices=list(CONTROLLERS),
                              description='tracking controller'),
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='parameter file for every node'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='run the whole system under this namespace'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (set clock.publish on the plant)'),
        DeclareLaunchArgument('record', default_value='true',
                              description='record every topic with recorder_node'),
    ]
    nodes = [Node(package='p3at_nmpc', executable=PLANT.executable, name=PLANT.node,
                  namespace=namespace, parameters=[params, {'use_sim_time': use_sim_time}],
                  output='screen'),
             Node(package='p3at_nmpc', executable=RECORDER.executable, name=RECORDER.node,
                  namespace=namespace, parameters=[params, {'use_sim_time': use_sim_time}],
                  output='screen', condition=IfCondition(LaunchConfiguration('record')))]
    for key, (executable, name) in ESTIMATORS.items():
        nodes.append(_chosen('estimator', key, executable, name, params, namespace,
                             use_sim_time))
    for key, (executable, name) in CONTROLLERS.items():
        nodes.append(_chosen('controller', key, executable, name, params, namespace,
                             use_sim_time))
    return LaunchDescription(arguments + nodes)

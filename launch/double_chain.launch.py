"""
Launch the simulator, the controller and optionally the recorder: the double_chain example.

    ros2 launch gradnmpc_ros double_chain.launch.py [config:=double_chain_constrained.yaml]
        [record:=true] [output:=runs/double_chain.mcap] [namespace:=robot1]

`config` is a file name in share/gradnmpc_ros/config/ or a path; the simulator runs in real
time (the shipped configs' `lockstep: false`).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

EXAMPLE = 'double_chain'


def _nodes(context):
    """Build the nodes once the launch arguments are known."""
    config = LaunchConfiguration('config').perform(context)
    if os.sep not in config:
        config = os.path.join(get_package_share_directory('gradnmpc_ros'), 'config', config)
    namespace = LaunchConfiguration('namespace')
    return [
        Node(package='gradnmpc_ros', executable='sim', name='sim', namespace=namespace,
             parameters=[config], output='screen'),
        Node(package='gradnmpc_ros', executable='controller', name='controller',
             namespace=namespace, parameters=[config], output='screen'),
        Node(package='gradnmpc_ros', executable='record', name='recorder', namespace=namespace,
             parameters=[{'output': LaunchConfiguration('output')}], output='screen',
             condition=IfCondition(LaunchConfiguration('record'))),
    ]


def generate_launch_description():
    """Return the launch description of the double_chain example."""
    return LaunchDescription([
        DeclareLaunchArgument(
            'config', default_value=EXAMPLE + '.yaml',
            description='params file: a name in share/gradnmpc_ros/config, or a path'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the nodes and their topics'),
        DeclareLaunchArgument('record', default_value='false',
                              description='also run the MCAP recorder'),
        DeclareLaunchArgument('output', default_value='runs/' + EXAMPLE + '.mcap',
                              description='recording path (with record:=true)'),
        OpaqueFunction(function=_nodes),
    ])

"""
The launch description shared by the example launch files in launch/ (sim, controller, record).

With ``robots:=N`` the example runs as a fleet of N robots (the ``fleet`` executable). With
``managed:=true`` the simulator and the controller are lifecycle nodes (``--managed``); with
``autostart:=true`` (the default) launch brings them up in order through launch_ros' lifecycle
events: the simulator configured and active, then the controller configured and active.

Imported only by those files, at launch time: it needs the ``launch`` and ``launch_ros``
packages of a ROS 2 install, which nothing else in gradnmpc_ros imports.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _count(context, name, least):
    """Return the integer launch argument ``name`` (RuntimeError naming it if not >= least)."""
    text = LaunchConfiguration(name).perform(context)
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < least:
        raise RuntimeError(f'launch argument {name} must be an integer >= {least} (got {text!r})')
    return value


def _flag(context, name):
    """Return the boolean launch argument ``name`` (RuntimeError naming it if not a boolean)."""
    text = LaunchConfiguration(name).perform(context)
    if text.lower() not in ('true', 'false', '1', '0'):
        raise RuntimeError(f'launch argument {name} must be true or false (got {text!r})')
    return text.lower() in ('true', '1')


def _managed_pair(namespace, config, autostart):
    """
    Return the actions of a managed simulator and controller; autostart brings them up.

    The chain, each step on the transition event of the one before: configure the simulator;
    once it is inactive, activate it; once it is active, configure the controller; once that is
    inactive, activate it. Each handler matches its start state too, so a later deactivate by
    hand (active -> inactive) is not undone.
    """
    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.events import matches_action
    from launch_ros.actions import LifecycleNode
    from launch_ros.event_handlers import OnStateTransition
    from launch_ros.events.lifecycle import ChangeState
    from lifecycle_msgs.msg import Transition

    sim, controller = (
        LifecycleNode(package='gradnmpc_ros', executable=name, name=name, namespace=namespace,
                      arguments=['--managed'], parameters=[config], output='screen')
        for name in ('sim', 'controller'))
    if not autostart:
        return [sim, controller]

    def request(node, transition):
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                           transition_id=transition))

    def after(node, start, goal, then):
        return RegisterEventHandler(OnStateTransition(
            target_lifecycle_node=node, start_state=start, goal_state=goal, entities=[then]))

    return [
        sim, controller,
        after(sim, 'configuring', 'inactive', request(sim, Transition.TRANSITION_ACTIVATE)),
        after(sim, 'activating', 'active',
              request(controller, Transition.TRANSITION_CONFIGURE)),
        after(controller, 'configuring', 'inactive',
              request(controller, Transition.TRANSITION_ACTIVATE)),
        request(sim, Transition.TRANSITION_CONFIGURE),
    ]


def _nodes(context):
    """Build the nodes once the launch arguments are known."""
    config = LaunchConfiguration('config').perform(context)
    if os.sep not in config:
        config = os.path.join(get_package_share_directory('gradnmpc_ros'), 'config', config)
    namespace = LaunchConfiguration('namespace')
    robots = _count(context, 'robots', 0)
    managed = _flag(context, 'managed')
    autostart = _flag(context, 'autostart')
    if robots:
        # One `fleet` process (or `processes` of them) for robots /<namespace>/robot<i>; no
        # namespace on the Node action, which would move every robot into the same one.
        processes = _count(context, 'processes', 0)
        spread = ['--processes', str(min(robots, processes))] if processes else []
        spread += ['--managed'] if managed else []
        fleet = [Node(package='gradnmpc_ros', executable='fleet', output='screen',
                      arguments=['--robots', str(robots), '--namespace', namespace] + spread,
                      parameters=[config])]
        if managed and autostart:
            from launch.actions import LogInfo
            fleet.append(LogInfo(msg='managed fleet: its nodes start unconfigured (autostart '
                                 'is for one robot); bring each up with ros2 lifecycle set'))
        return fleet
    if managed:
        pair = _managed_pair(namespace, config, autostart)
    else:
        pair = [
            Node(package='gradnmpc_ros', executable='sim', name='sim', namespace=namespace,
                 parameters=[config], output='screen'),
            Node(package='gradnmpc_ros', executable='controller', name='controller',
                 namespace=namespace, parameters=[config], output='screen'),
        ]
    return pair + [
        Node(package='gradnmpc_ros', executable='record', name='recorder', namespace=namespace,
             parameters=[{'output': LaunchConfiguration('output')}], output='screen',
             condition=IfCondition(LaunchConfiguration('record'))),
    ]


def example_launch_description(example):
    """
    Return the launch description of one example: sim, controller and an optional recorder.

    With ``robots:=N`` it is a fleet of N such robots instead (no recorder), in namespaces
    ``/<namespace>/robot1`` .. ``robotN``, run by the ``fleet`` executable.

    Parameters
    ----------
    example : str
        Name of the example; its config ``<example>.yaml`` is the default of ``config``.

    """
    return LaunchDescription([
        DeclareLaunchArgument(
            'config', default_value=example + '.yaml',
            description='params file: a name in share/gradnmpc_ros/config, or a path'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the nodes and their topics'),
        DeclareLaunchArgument('robots', default_value='0',
                              description='N > 0: a fleet of N robots /<namespace>/robot<i> '
                              '(the fleet executable) instead of one'),
        DeclareLaunchArgument('processes', default_value='0',
                              description='with robots:=N, spread them over this many processes '
                              "(0: the fleet's default, one per 5 robots up to one per core)"),
        DeclareLaunchArgument('managed', default_value='false',
                              description='run sim and controller as managed (lifecycle) '
                              'nodes (--managed)'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='with managed:=true, configure and activate them '
                              '(the simulator first); false: they wait unconfigured for '
                              'ros2 lifecycle set or a lifecycle manager'),
        DeclareLaunchArgument('record', default_value='false',
                              description='also run the MCAP recorder'),
        DeclareLaunchArgument('output', default_value='runs/' + example + '.mcap',
                              description='recording path (with record:=true)'),
        OpaqueFunction(function=_nodes),
    ])

"""
Launch the simulation graph (controller, deadtime relay, plant) on ROS 2 Jazzy.

Built from the same node table as the ``bringup`` tool (``hydro_force_control.ros.nodegraph``)::

    ros2 launch hydro_force_control sim.launch.py deadtime:=0.3 environment:=steel
    ros2 launch hydro_force_control sim.launch.py lockstep:=true

Lockstep sets ``RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS`` for the nodes (unless it is set).
"""

from hydro_force_control.ros.nodegraph import (LAUNCH_ARGUMENTS, node_environment, NODES, PACKAGE,
                                               parameter_overrides, params_file)
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    arguments = {name: LaunchConfiguration(name).perform(context) for name in LAUNCH_ARGUMENTS}
    # Lockstep publishes synchronously, as bringup runs it (nodegraph.node_environment).
    environment = node_environment(arguments)
    return [Node(package=PACKAGE, executable=entry.executable, name=entry.name, output='screen',
                 parameters=[params_file(entry, arguments),
                             parameter_overrides(entry, arguments)],
                 additional_env=dict(environment))
            for entry in NODES]


def generate_launch_description():
    """Return the launch description: one argument per nodegraph.LAUNCH_ARGUMENTS entry."""
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in LAUNCH_ARGUMENTS.items()]
        + [OpaqueFunction(function=_nodes)])

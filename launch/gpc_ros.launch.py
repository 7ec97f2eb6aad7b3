"""``ros2 launch gpc_ros gpc_ros.launch.py scenario:=demo_stirred_tank bag:=bags/run1``.

For full ROS 2 Jazzy installs only (``launch``/``launch_ros`` are not on PyPI): the same nodes
``gpc-ros run`` starts, each with the scenario's params file. Not tested here. Unlike
``gpc-ros run`` it neither prints a results table nor stops at the end of the scenario; run
``gpc-ros run --help`` for that. ``wait_for_nodes`` of the plant should list every node (the
scenario files may set it).
"""

from __future__ import annotations

import os
from typing import Any

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

NODES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario')
TOPICS = ['/clock', 'y', 'u', 'u_applied', 'setpoint', 'model', 'prediction_error', '/diagnostics']


def _nodes(context: Any, *args: Any, **kwargs: Any) -> list[Node]:
    scenario = LaunchConfiguration('scenario').perform(context)
    if not os.path.isfile(scenario):
        share = get_package_share_directory('gpc_ros')
        scenario = os.path.join(share, 'params', f'{scenario}.yaml')
    bag = LaunchConfiguration('bag').perform(context)
    recorder = Node(
        package='gpc_ros',
        executable='recorder',
        name='recorder',
        parameters=[scenario, {'bag_path': bag, 'topics': TOPICS, 'snapshot_nodes': list(NODES)}],
        output='screen',
    )
    return [recorder] + [
        Node(package='gpc_ros', executable=name, name=name, parameters=[scenario], output='screen')
        for name in NODES
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument('scenario', default_value='demo_stirred_tank'),
            DeclareLaunchArgument('bag', default_value='bags/launch'),
            OpaqueFunction(function=_nodes),
        ]
    )

"""``ros2 launch gpc_ros gpc_ros.launch.py scenario:=demo_stirred_tank bag:=bags/run1``.

For full ROS 2 Jazzy installs only (``launch``/``launch_ros`` are not on PyPI). It starts what
``gpc-ros run`` starts, from the same plan (:func:`gpc_ros.nodes.run_plan.make_plan`): the recorder
and every node of the scenario, each with the scenario's params file and the generated run
params (the lock-step handshake, the plant's ``wait_for_nodes`` and ``max_samples``, the
recorder's bag, topics and snapshot nodes), so a launched run is the same deterministic run.
Unlike ``gpc-ros run`` it neither prints a results table nor stops at the end of the scenario
(the plant reports the end on ``/diagnostics`` and holds; stop the launch with Ctrl-C, which
closes the bag).

``scenario`` is a params file path or the name of one in the package's ``params/``; ``bag`` the
bag directory to create (the recorder never overwrites one).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from gpc_ros.nodes.run_plan import make_plan, params_yaml
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack
from launch import LaunchDescription


def _nodes(context: Any, *args: Any, **kwargs: Any) -> list[Node]:
    scenario = LaunchConfiguration('scenario').perform(context)
    if not os.path.isfile(scenario):
        share = get_package_share_directory('gpc_ros')
        scenario = os.path.join(share, 'params', f'{scenario}.yaml')
    scenario_file = Path(scenario).resolve()
    bag = Path(LaunchConfiguration('bag').perform(context)).resolve()
    params = load_params_file(scenario_file)
    plan = make_plan(build_stack(params), scenario_file=scenario_file, bag_path=bag)
    run_file = Path(tempfile.mkdtemp(prefix='gpc_ros_launch_')) / 'run_params.yaml'
    run_file.write_text(params_yaml(plan.run_params(params)), encoding='utf-8')
    bag.parent.mkdir(parents=True, exist_ok=True)
    return [
        Node(
            package='gpc_ros',
            executable=name,
            name=name,
            parameters=[str(scenario_file), str(run_file)],
            output='screen',
        )
        for name in plan.started  # the recorder first
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument('scenario', default_value='demo_stirred_tank'),
            DeclareLaunchArgument('bag', default_value='bags/launch'),
            OpaqueFunction(function=_nodes),
        ]
    )

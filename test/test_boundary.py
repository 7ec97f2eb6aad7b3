"""The algorithm modules are ROS-free: importing them loads no ROS module."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALGORITHM_MODULES = sorted(
    [
        f'gpc_ros.{p.stem}'
        for p in (ROOT / 'gpc_ros').glob('*.py')
        if p.stem not in {'__init__'} and not p.stem.startswith(('cli', 'launcher', 'ros_'))
    ]
    + [f'plant_sim.{p.stem}' for p in (ROOT / 'plant_sim').glob('*.py') if p.stem != '__init__']
)
ROS_PREFIXES = (
    'rclpy',
    'rcl_interfaces',
    'std_msgs',
    'rosgraph_msgs',
    'builtin_interfaces',
    'rpyutils',
    'rosidl',
)


@pytest.mark.parametrize('module', ALGORITHM_MODULES)
def test_algorithm_module_imports_no_ros(module: str) -> None:
    code = (
        f'import sys, importlib; importlib.import_module({module!r}); '
        f'bad = [m for m in sys.modules if m.split(".")[0] in {ROS_PREFIXES!r}]; '
        'print(",".join(bad)); sys.exit(1 if bad else 0)'
    )
    result = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=False, cwd=ROOT
    )
    assert result.returncode == 0, f'{module} imports ROS modules: {result.stdout}{result.stderr}'


def test_the_boundary_list_is_not_empty() -> None:
    assert 'gpc_ros.gpc' in ALGORITHM_MODULES and 'gpc_ros.poly' in ALGORITHM_MODULES

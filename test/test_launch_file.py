"""``launch/gpc_ros.launch.py``: the launch file a full ROS 2 install uses starts the same run.

``launch``/``launch_ros`` are not on PyPI, so the file runs here against minimal stand-ins of
the four names it imports (an action records its arguments). What it asks for is then run
the way ``ros2 launch`` runs a ``launch_ros`` Node: the installed executable of each node with
``--ros-args -r __node:=NAME --params-file ...``, as separate processes over DDS. The bag must
equal the in-process simulator sample for sample.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process

pytest.importorskip('rclpy')

from ros_helpers import Observer, Recording, process_group, wait_until
from stack_ros import write_params

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'gpc_ros.launch.py'
BIN = Path(sys.executable).parent


class _Action:
    """Stand-in for a launch action: keeps its arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


class _Configuration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict[str, str]) -> str:
        return context[self.name]


def _load_launch_file(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    stand_ins: dict[str, dict[str, type]] = {
        'launch': {'LaunchDescription': _Action},
        'launch.actions': {'DeclareLaunchArgument': _Action, 'OpaqueFunction': _Action},
        'launch.substitutions': {'LaunchConfiguration': _Configuration},
        'launch_ros.actions': {'Node': _Action},
        'launch_ros': {},
    }
    for name, attributes in stand_ins.items():
        module = types.ModuleType(name)
        for key, value in attributes.items():
            setattr(module, key, value)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('gpc_ros_launch', LAUNCH_FILE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _launched_nodes(monkeypatch: pytest.MonkeyPatch, scenario: Path, bag: Path) -> list[Any]:
    description = _load_launch_file(monkeypatch).generate_launch_description()
    actions = description.args[0]
    defaults = {a.args[0]: a.kwargs['default_value'] for a in actions[:-1]}
    assert defaults == {'scenario': 'demo_stirred_tank', 'bag': 'bags/launch'}
    function = actions[-1].kwargs['function']
    nodes: list[Any] = function({'scenario': str(scenario), 'bag': str(bag)})
    return nodes


def _short_scenario(name: str, samples: int, tmp_path: Path) -> tuple[Path, dict[str, Any]]:
    params = load_params_file(ROOT / 'params' / f'{name}.yaml')
    ts = build_stack(params).sample_time_s
    params.pop('/**', None)
    params['scenario']['duration_s'] = samples * ts
    return write_params(params, tmp_path / f'{name}.yaml'), params


@pytest.mark.parametrize(
    ('scenario', 'expected'),
    [
        ('demo_stirred_tank', ['recorder', 'plant', 'estimator', 'controller', 'supervisor',
                               'scenario']),
        ('pid_comparison', ['recorder', 'plant', 'controller', 'scenario']),
    ],
)  # fmt: skip
def test_the_launch_file_starts_the_nodes_of_the_scenario(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, scenario: str, expected: list[str]
) -> None:
    """Every node the scenario has (no estimator or supervisor for a fixed PID), each an
    installed executable, with the scenario file then the run params that carry the lock-step
    handshake: the plant waits for every other node, the recorder snapshots them."""
    nodes = _launched_nodes(monkeypatch, ROOT / 'params' / f'{scenario}.yaml', tmp_path / 'bag')
    assert [n.kwargs['name'] for n in nodes] == expected
    for node in nodes:
        assert node.kwargs['package'] == 'gpc_ros'
        assert (BIN / node.kwargs['executable']).exists()
        files = node.kwargs['parameters']
        assert files[0] == str((ROOT / 'params' / f'{scenario}.yaml').resolve())
    run = load_params_file(nodes[0].kwargs['parameters'][1])
    others = [name for name in expected if name != 'plant']
    waits, snapshots = run['plant']['lockstep.wait_for_nodes'], run['recorder']['snapshot_nodes']
    assert isinstance(waits, list) and isinstance(snapshots, list), (waits, snapshots)
    assert sorted(waits) == sorted(others)
    assert run['recorder']['bag_path'] == str((tmp_path / 'bag').resolve())
    assert sorted(snapshots) == sorted(expected[1:])  # not itself


def test_a_launched_run_equals_the_in_process_run(
    monkeypatch: pytest.MonkeyPatch, ros_domain_id: int, tmp_path: Path
) -> None:
    """The nodes as ``ros2 launch`` would start them (PP on the interacting tanks, 120
    samples) record y, u and u_applied equal to the in-process simulator to 1e-9."""
    from gpc_ros.bag.io import read_bag
    from gpc_ros.bag.write import write_record

    n = 120
    scenario, params = _short_scenario('ch6_pp', n, tmp_path)
    bag = tmp_path / 'bag'
    nodes = _launched_nodes(monkeypatch, scenario, bag)
    with process_group(ros_domain_id, tmp_path) as group:
        obs = Observer(ros_domain_id)
        try:
            rec = Recording(obs, ())
            for node in nodes:
                name = node.kwargs['name']
                args = [str(BIN / node.kwargs['executable']), '--ros-args', '-r']
                args.append(f'__node:={name}')
                for path in node.kwargs['parameters']:
                    args += ['--params-file', path]
                group.start(name, args)
            wait_until(lambda: rec.finished() is not None, 120.0, 'the plant to finish')
            finished = rec.finished()
            assert finished is not None
            assert (finished['samples'], finished['timeouts']) == (str(n), '0')
        finally:
            obs.close()
    assert [p.popen.returncode for p in group.processes] == [0] * len(nodes), group.outputs()
    stack = build_stack(params)
    initial = stack.plant.reset()  # sample 0 as the plant node publishes it
    write_record(run_in_process(stack), tmp_path / 'offline', initial=initial)
    ros, local = read_bag(bag), read_bag(tmp_path / 'offline')
    for topic in ('y', 'u', 'u_applied'):
        np.testing.assert_allclose(
            ros.signal(topic, n), local.signal(topic, n), rtol=0, atol=1e-9, err_msg=topic
        )

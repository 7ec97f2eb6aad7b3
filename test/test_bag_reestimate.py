"""``gpc-ros bag reestimate``: the estimator offline on a recorded run reproduces the recorded
estimates with the recorded settings (in-process and multi-process lock-step bags) and shows
what other settings would have estimated."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import yaml

from gpc_ros.bag.io import read_bag
from gpc_ros.bag.reestimate import compare, estimator_events, recorded_config
from gpc_ros.cli.main import main as gpc_ros_main

ROOT = Path(__file__).resolve().parents[1]
PROCESS_A = ROOT / 'test' / 'data' / 'process_a_gpc.yaml'
GPC_ROS = [sys.executable, '-c', 'import sys; from gpc_ros.cli.main import main; sys.exit(main())']
DEMO_DURATION_S = '720'
"""90 samples of the demo (Ts = 8 s): the supervisor's first retunes come at samples 70, 79."""


def _module_domain_id() -> int:
    """A domain id of this run's block for a module-scoped fixture: the last of the block of
    this xdist worker (conftest hands out the first ones to tests, one each)."""
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    index = int(worker[2:]) if worker.startswith('gw') and worker[2:].isdigit() else 0
    return int(os.environ.get('GPC_TEST_DOMAIN_BASE', '20')) + 50 * index + 29


def demo_bags(base: Path) -> tuple[Path, Path]:
    """The shortened demo (stirred tank, C_e = (1-0.8q^-1)^2, trace 0.1, supervisor on) as an
    in-process bag and as a multi-process lock-step bag; made once per session under ``base``."""
    in_process, stack = base / 'demo_in_process', base / 'demo_stack'
    if not in_process.exists():
        code = gpc_ros_main(
            ['run', 'demo_stirred_tank', '--duration', DEMO_DURATION_S, '--in-process',
             '--out', str(in_process), '--quiet']
        )  # fmt: skip
        assert code == 0
    if not stack.exists():
        pytest.importorskip('rclpy')
        from ros_helpers import ros_env

        domain = _module_domain_id()
        done = subprocess.run(
            [*GPC_ROS, 'run', 'demo_stirred_tank', '--duration', DEMO_DURATION_S, '--out',
             str(stack), '--quiet', '--domain-id', str(domain)],
            env=ros_env(domain, base / 'roslog'), capture_output=True, text=True, timeout=120,
            check=False,
        )  # fmt: skip
        assert done.returncode == 0, done.stdout + done.stderr
    return in_process, stack


def foreign_bag(
    path: Path,
    topic: str,
    msgtype: str,
    values: Sequence[float | str],
    stamps_ns: list[int] | None = None,
) -> Path:
    """A bag of another program: messages of one topic (``data`` = each value), stamped
    ``stamps_ns`` (default 1 ms apart)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(topic, msgtype, typestore=store)
        for k, value in enumerate(values):
            msg = store.types[msgtype](data=value)
            stamp = 1 + 1_000_000 * k if stamps_ns is None else stamps_ns[k]
            writer.write(conn, stamp, store.serialize_cdr(msg, msgtype))
    return path


def cli_error(capsys: pytest.CaptureFixture[str], args: list[str], values: dict[str, str]) -> str:
    """``gpc-ros ARGS`` (placeholders replaced by ``values``) exits 2; returns the message."""
    for key, value in values.items():
        args = [a.replace(key, value) for a in args]
    capsys.readouterr()
    assert gpc_ros_main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith('gpc-ros: error: '), err
    return err


@pytest.fixture(scope='session')
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return demo_bags(tmp_path_factory.getbasetemp())


@pytest.mark.parametrize('kind', ['in_process', 'multi_process'])
def test_recorded_settings_reproduce_the_recorded_estimates(
    bags: tuple[Path, Path], kind: str
) -> None:
    data = read_bag(bags[0] if kind == 'in_process' else bags[1])
    config = recorded_config(data)
    assert (config.na, config.nb, config.trace, config.gain_sign) == (2, 1, 0.1, 1)
    np.testing.assert_allclose(config.C_e, [1.0, -1.6, 0.64], rtol=0, atol=1e-15)
    result = compare(data)
    assert result.changed == {}
    assert result.recorded is not None
    assert result.new.n_samples == result.recorded.n_samples == data.n_samples
    assert result.new.labels == result.recorded.labels == ('a1', 'a2', 'b0', 'b1')
    np.testing.assert_allclose(result.new.theta, result.recorded.theta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        result.new.prediction_error, result.recorded.prediction_error, rtol=0, atol=1e-9
    )
    np.testing.assert_array_equal(result.new.accepted, result.recorded.accepted)
    assert result.max_difference() <= 1e-9
    # The estimates moved: the equality is not that of two constant trajectories.
    assert np.ptp(result.recorded.theta, axis=0).min() > 1e-3


@pytest.mark.parametrize(
    ('changes', 'labels'),
    [
        ({'trace': 1.0}, ('a1', 'a2', 'b0', 'b1')),
        ({'C_e': '1'}, ('a1', 'a2', 'b0', 'b1')),
        ({'na': 1}, ('a1', 'b0', 'b1')),
        ({'method': 'els', 'nc': 1}, ('a1', 'a2', 'b0', 'b1', 'c1')),
    ],
    ids=['trace', 'C_e', 'na', 'els'],
)
def test_a_changed_setting_changes_the_estimates(
    bags: tuple[Path, Path], changes: dict[str, object], labels: tuple[str, ...]
) -> None:
    data = read_bag(bags[0])
    result = compare(data, changes)
    assert set(result.changed) == set(changes) - {'nc'} | ({'nc'} if 'nc' in changes else set())
    assert result.new.labels == labels
    assert result.recorded is not None
    if labels == result.recorded.labels:
        assert result.max_difference() > 1e-3
    else:
        assert np.isnan(result.max_difference())  # different structures: no element-wise diff
    same_final = [
        abs(result.new.final()[k] - result.recorded.final()[k]) < 1e-6
        for k in set(labels) & set(result.recorded.labels)
    ]
    assert not all(same_final)


def test_scenario_events_of_the_estimator_are_replayed(tmp_path: Path) -> None:
    """A scenario that retunes the estimator mid-run (trace 1 -> 20 at sample 100): the
    reestimate applies the change at the same sample and reproduces the run; without it the
    estimates differ from there on."""
    params = yaml.safe_load(PROCESS_A.read_text())
    params['scenario']['ros__parameters']['events'] = ['100.0 estimator trace 20.0']
    scenario = tmp_path / 'retuned.yaml'
    scenario.write_text(yaml.safe_dump(params))
    bag = tmp_path / 'bag'
    assert gpc_ros_main(['run', str(scenario), '--in-process', '--out', str(bag), '--quiet']) == 0
    data = read_bag(bag)
    assert estimator_events(data) == {100: [('trace', 20.0)]}
    with_events = compare(data)
    assert with_events.max_difference() <= 1e-9
    without = compare(data, events=False)
    assert without.recorded is not None
    diff = np.abs(without.new.theta - without.recorded.theta).max(axis=1)
    assert diff[:100].max() <= 1e-9 < diff[100:].max()


def test_the_command_prints_a_table_json_and_a_plot(
    bags: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = str(bags[0])
    assert gpc_ros_main(['bag', 'reestimate', bag]) == 0
    table = capsys.readouterr().out
    assert 'the recorded estimator settings' in table and 'final a1' in table
    assert 'prediction-error variance' in table
    plot = tmp_path / 'what_if.png'
    code = gpc_ros_main(
        ['bag', 'reestimate', bag, '--trace', '1.0', '--C_e', '1', '--set', 'forgetting_min=0.9',
         '--json', '--plot', str(plot)]
    )  # fmt: skip
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    changed = report['changed']
    assert set(changed) == {'trace', 'C_e', 'forgetting_min'}
    assert changed['trace'] == [0.1, 1.0] and changed['forgetting_min'] == [0.5, 0.9]
    assert changed['C_e'][1] == '1.0'
    result = compare(read_bag(bags[0]), {'trace': 1.0, 'C_e': '1', 'forgetting_min': 0.9})
    assert report['reestimated']['final'] == pytest.approx(result.new.final(), abs=0)
    assert report['recorded']['final'] == pytest.approx(result.recorded.final(), abs=0)  # type: ignore[union-attr]
    assert report['max_abs_difference'] == pytest.approx(result.max_difference(), abs=0)
    from matplotlib.image import imread

    pixels = imread(plot)
    assert pixels.shape[0] > 300 and float(np.std(pixels[..., :3])) > 0.05


@pytest.mark.parametrize(
    ('args', 'match'),
    [
        (['{tmp}/missing'], 'does not exist'),
        (['{tmp}/not_a_bag.mcap'], 'cannot read'),
        (['{clock_only}'], 'no /y, /u_applied'),
        (['{bag}', '--trace', '-1'], 'trace'),
        (['{bag}', '--trace', 'nan'], 'trace'),
        (['{bag}', '--C_e', '1 - 2q^-1'], 'C_e'),
        (['{bag}', '--C_e', 'nonsense'], 'C_e'),
        (['{bag}', '--na', '-1'], 'na'),
        (['{bag}', '--set', 'no_such=1'], 'no_such'),
        (['{bag}', '--set', 'trace'], 'NAME=VALUE'),
        (['{bag}', '--set', 'forgetting=sometimes'], 'forgetting'),
        (['{bag}', '--plot', '{tmp}/out.txt'], '.png'),
    ],
)
def test_bad_input_is_a_clear_error(
    bags: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    match: str,
) -> None:
    (tmp_path / 'not_a_bag.mcap').write_bytes(b'not an mcap file at all' * 10)
    if '{clock_only}' in args:
        foreign_bag(tmp_path / 'clock_only', '/other', 'std_msgs/msg/Float64', [1.0])
    values = {
        '{tmp}': str(tmp_path),
        '{bag}': str(bags[0]),
        '{clock_only}': str(tmp_path / 'clock_only'),
    }
    assert match in cli_error(capsys, ['bag', 'reestimate', *args], values)

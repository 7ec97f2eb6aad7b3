"""``gpc-ros param`` against a real node process."""

from __future__ import annotations

import subprocess
from pathlib import Path

import yaml
from ros_helpers import VENV_BIN, observer, process_group, ros_env

ECHO = 'gpc_ros.nodes.echo_demo'


def _param(domain: int, tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = ros_env(domain, tmp_path)
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE')  # the CLI must set LOCALHOST itself
    return subprocess.run(
        [str(VENV_BIN / 'gpc-ros'), 'param', *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )


def test_list_get_set_dump(ros_domain_id: int, tmp_path: Path) -> None:
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        group.start_module('controller', ECHO, 'controller')
        obs.wait_for_nodes(['echo_controller'])
        listed = _param(ros_domain_id, tmp_path, 'list', 'echo_controller')
        assert listed.returncode == 0, listed.stderr
        assert {'gain', 'setpoint', 'use_sim_time'} <= set(listed.stdout.split())

        ok = _param(ros_domain_id, tmp_path, 'set', 'echo_controller', 'setpoint', '2')
        assert ok.returncode == 0, ok.stderr  # the integer text is coerced to a double
        got = _param(ros_domain_id, tmp_path, 'get', '/echo_controller', 'setpoint', 'gain')
        assert yaml.safe_load(got.stdout) == {'setpoint': 2.0, 'gain': 1.0}

        rejected = _param(ros_domain_id, tmp_path, 'set', 'echo_controller', 'gain', '-1.0')
        assert rejected.returncode == 1
        assert 'gain: must be positive, got -1.0' in rejected.stderr
        out_of_range = _param(ros_domain_id, tmp_path, 'set', 'echo_controller', 'setpoint', '1e3')
        assert out_of_range.returncode == 1

        dumped = _param(ros_domain_id, tmp_path, 'dump', 'echo_controller')
        assert dumped.returncode == 0, dumped.stderr
        document = yaml.safe_load(dumped.stdout)
        assert document['/echo_controller']['ros__parameters']['setpoint'] == 2.0

    missing = _param(ros_domain_id, tmp_path, '--timeout', '0.5', 'list', 'no_such_node')
    assert missing.returncode == 1
    assert 'not found' in missing.stderr
    # --timeout after the action's words too (argparse refused it there before).
    missing = _param(ros_domain_id, tmp_path, 'get', 'no_such_node', 'gain', '--timeout', '0.5')
    assert missing.returncode == 1, missing.stderr
    assert 'not found' in missing.stderr


def test_unknown_name_and_wrong_type_are_refused(ros_domain_id: int, tmp_path: Path) -> None:
    """An unknown name is named with the node's close names (not a zip() error); a bool for a
    double is refused with the parameter's type, not sent as 1.0; nothing is changed."""
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        group.start_module('controller', ECHO, 'controller')
        obs.wait_for_nodes(['echo_controller'])
        unknown = _param(ros_domain_id, tmp_path, 'get', 'echo_controller', 'gian', 'setpoint')
        assert unknown.returncode == 1
        assert unknown.stderr == (
            "gpc-ros param get: node /echo_controller has no parameter 'gian'; close names: gain\n"
        )
        unknown = _param(ros_domain_id, tmp_path, 'set', 'echo_controller', 'xyz', '1.0')
        assert unknown.returncode == 1
        assert "node /echo_controller has no parameter 'xyz'\n" in unknown.stderr

        for text in ('true', 'off', '[1.0]', 'abc'):
            refused = _param(ros_domain_id, tmp_path, 'set', 'echo_controller', 'gain', text)
            assert refused.returncode == 1, (text, refused.stdout)
            assert refused.stderr == (
                f"gpc-ros param set: gain is a double parameter; '{text}' is not a double\n"
            )
        ok = _param(ros_domain_id, tmp_path, 'set', 'echo_controller', 'gain', 'inf')
        assert ok.returncode == 0, ok.stderr
        got = _param(ros_domain_id, tmp_path, 'get', 'echo_controller', 'gain', '--timeout', '9')
        assert got.returncode == 0, got.stderr
        assert yaml.safe_load(got.stdout) == {'gain': float('inf')}

"""A node process on a real-time priority (``GPC_ROS_RT_PRIORITY``, gpc_ros/nodes/common.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from gpc_ros.nodes.common import real_time_priority
from gpc_ros.nodes.launch_env import RT_PRIORITY_ENV, node_environment

PROBE = (
    'import os; from gpc_ros.nodes.common import real_time_priority; real_time_priority(); '
    'print(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)'
)


@pytest.mark.parametrize('value', ['high', '0', '100', '1.5'])
def test_a_bad_priority_is_named(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv(RT_PRIORITY_ENV, value)
    with pytest.raises(
        ValueError, match=rf"{RT_PRIORITY_ENV}: expected an integer from 1 to 99, got '{value}'"
    ):
        real_time_priority()


def test_unset_leaves_the_process_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(RT_PRIORITY_ENV, raising=False)
    before = os.sched_getscheduler(0)
    real_time_priority()
    assert os.sched_getscheduler(0) == before


def test_a_node_process_runs_round_robin_at_the_priority_asked() -> None:
    env = {**os.environ, RT_PRIORITY_ENV: '3'}
    done = subprocess.run(
        [sys.executable, '-c', PROBE], env=env, capture_output=True, text=True, check=True
    )
    if os.geteuid() == 0:  # root may: SCHED_RR at 3
        assert done.stdout.split() == [str(os.SCHED_RR), '3'], done.stdout + done.stderr
    else:  # a plain user may not: said, and the normal priority kept
        assert done.stdout.split() == [str(os.SCHED_OTHER), '0']
        assert f'{RT_PRIORITY_ENV}=3: not permitted here' in done.stderr


def test_a_lock_step_run_drops_the_priority_a_real_time_run_keeps() -> None:
    env = {RT_PRIORITY_ENV: '5', 'ROS_DOMAIN_ID': '7'}
    assert node_environment(env, realtime=True) == env
    assert node_environment(env, realtime=False) == {'ROS_DOMAIN_ID': '7'}
    assert env == {RT_PRIORITY_ENV: '5', 'ROS_DOMAIN_ID': '7'}  # the caller's, untouched

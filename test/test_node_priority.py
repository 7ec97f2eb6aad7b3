"""A node process on a real-time priority (``GPC_ROS_RT_PRIORITY``, gpc_ros/nodes/common.py),
and the stacks of a node stuck after SIGINT (gpc_ros/nodes/processes.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gpc_ros.nodes.common import real_time_priority
from gpc_ros.nodes.launch_env import RT_PRIORITY_ENV, node_environment
from gpc_ros.nodes.processes import STACKS_AFTER_S, NodeProcess, stop_processes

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


def test_a_node_stuck_after_sigint_gets_its_stacks_in_its_log(tmp_path: Path) -> None:
    """``gpc-ros run``'s stop (:func:`gpc_ros.nodes.processes.stop_processes`): a process
    still there STACKS_AFTER_S after SIGINT has its Python and native stacks (py-spy, gdb) added to
    its log before the stop escalates, as a clean-up stuck below Python needs."""
    stuck = (
        'import signal, sys, time\n'
        'signal.signal(signal.SIGINT, lambda *a: None)\n'
        'print("up", flush=True)\n'
        'def stuck_in_clean_up():\n'
        '    time.sleep(30)\n'
        'stuck_in_clean_up()\n'
    )
    process = NodeProcess('stuck', [sys.executable, '-c', stuck], dict(os.environ), tmp_path)
    deadline = time.monotonic() + 30
    while 'up' not in process.log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    stop_processes([process], grace_s=STACKS_AFTER_S + 1.0)
    log = process.log_path.read_text()
    assert f'--- stuck: its stacks {STACKS_AFTER_S} s after SIGINT ---' in log
    if shutil.which('py-spy', path=str(Path(sys.executable).parent)):
        assert 'stuck_in_clean_up' in log, log
    if shutil.which('gdb'):  # every thread, the ones without Python too
        assert '--- gdb ---' in log and 'Thread 1 (Thread ' in log, log
    assert process.poll() is not None  # then SIGTERM ended it

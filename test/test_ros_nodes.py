"""The node stack over real DDS (separate processes, loopback, own domain) vs run_in_process."""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rcl_interfaces.msg import ParameterEvent
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import observer, paced, process_group, wait_until
from stack_ros import MODULES, StackRecording, start_stack, wait_finished

from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process

PARAMS = Path(__file__).resolve().parents[1] / 'params'
DATA = Path(__file__).resolve().parent / 'data'
SCENARIOS = ['demo_stirred_tank', 'tanks_8_2', 'pid_comparison', 'ch5_exact_model_oh']
SCENARIOS += ['ch5_exact_model_supervised']  # test/data: the supervisor on plant/true_model
SCENARIOS += ['process_c_load_steps']  # test/data: the supervisor told of the plant events


def _params(name: str, samples: int) -> dict[str, dict[str, object]]:
    path = PARAMS / f'{name}.yaml'
    params = load_params_file(path if path.exists() else DATA / f'{name}.yaml')
    params['scenario']['duration_s'] = samples * build_stack(params).sample_time_s
    return params


@pytest.mark.parametrize('name', SCENARIOS)
def test_lockstep_stack_equals_in_process(name: str, ros_domain_id: int, tmp_path: Path) -> None:
    samples = 150
    params = _params(name, samples)
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=build_stack(params).estimator is not None)
        stack = start_stack(group, params, tmp_path)
        stats = wait_finished(rec, samples, group, 60.0)
        print(f'\n{name}: {float(stats["samples_per_s"]):.0f} samples/s lock step')
        assert stats['timeouts'] == '0', group.outputs()
        for process in group.processes:  # SIGINT: every node exits cleanly
            os.kill(process.pid, signal.SIGINT)
        for process in group.processes:
            assert process.popen.wait(timeout=10) == 0, process.output()
    ref = run_in_process(build_stack(params))
    y = np.array(rec.values['y'][:samples])
    u = np.array(rec.values['u'][:samples])
    assert len(rec.values['y']) == len(rec.values['u']) == samples  # not the sample after
    np.testing.assert_allclose(y, ref.y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(u, ref.u, rtol=0, atol=1e-9)
    # u_applied of sample t is what the plant applied at t - 1
    np.testing.assert_allclose(rec.values['u_applied'][1:], ref.u_applied[:-1], atol=1e-9)
    if stack.estimator is not None:
        theta = [(*a, *b) for a, b in rec.values['model'][:samples]]
        ref_theta = [(*A[1:], *B) for A, B in ref.theta]
        np.testing.assert_allclose(np.array(theta), np.array(ref_theta), rtol=0, atol=1e-9)
    print(f'{name}: max |y - y_ref| = {np.max(np.abs(y - ref.y)):.3g}')


def test_parameter_sets_while_running(ros_domain_id: int, tmp_path: Path) -> None:
    samples, at = 120, 60
    params = _params('pid_comparison', samples)
    ts = build_stack(params).sample_time_s
    good = f'{at * ts} controller K_c 2.4'
    bad = f'{(at + 10) * ts} controller tau_i_s -1.0'
    params['scenario']['events'] = [good, bad]
    events: list[ParameterEvent] = []
    lock = threading.Lock()
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:

        def on_event(msg: ParameterEvent) -> None:
            with lock:
                events.append(msg)

        obs.node.create_subscription(ParameterEvent, '/parameter_events', on_event, 100)
        reference_params = {k: dict(v) for k, v in params.items()}
        reference_params['scenario']['events'] = [good]
        build_stack(reference_params)
        params_for_nodes = {k: dict(v) for k, v in params.items()}
        # build_stack rejects nothing about the bad event's value (it is checked when applied)
        rec = StackRecording(obs, model=False)
        rec_stack = start_stack(group, params_for_nodes, tmp_path)
        assert rec_stack.schedule.events
        wait_finished(rec, samples, group, 60.0)
        client = AsyncParameterClient(obs.node, '/controller')
        assert client.wait_for_services(timeout_sec=5.0)
        future = client.set_parameters([Parameter('K_c', value=0.0)])
        wait_until(future.done, 5.0, 'the set response')
        result = future.result().results[0]
        assert not result.successful and 'K_c' in result.reason
        got = client.get_parameters(['K_c', 'tau_i_s'])
        wait_until(got.done, 5.0, 'the get response')
        assert [v.double_value for v in got.result().values] == [2.4, 60.0]
    with lock:
        changed = [
            (p.name, p.value.double_value)
            for e in events
            if e.node == '/controller'
            for p in e.changed_parameters
        ]
    assert changed == [('K_c', 2.4)]
    u = np.array(rec.values['u'][:samples])
    with_change = run_in_process(build_stack(reference_params))
    params['scenario']['events'] = []
    without = run_in_process(build_stack(params))
    np.testing.assert_allclose(u, with_change.u, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(without.u[:at], with_change.u[:at])
    assert abs(without.u[at] - with_change.u[at]) > 1e-6  # acts from that very sample


def test_controller_killed_and_restarted(ros_domain_id: int, tmp_path: Path) -> None:
    samples, kill_at = 200, 60
    params = _params('pid_comparison', samples)
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=False)
        extra = {
            'lockstep.timeout_s': 0.3,
            'lockstep.credit_topic': 'recorder/written',
            'lockstep.max_ahead': 1,
        }
        # the observer paces the plant through the credit topic
        with paced(obs, 'recorder/written', kill_at, group) as grant:
            start_stack(group, params, tmp_path, plant_extra=extra)
            controller = next(p for p in group.processes if p.name == 'controller')
            wait_until(lambda: len(rec.values['u']) >= kill_at, 40.0, 'the first samples')
            os.kill(controller.pid, signal.SIGKILL)
            controller.popen.wait(timeout=5)
            controller.killed = True
            grant[0] = samples
            n_before = len(rec.values['u'])
            wait_until(lambda: len(rec.warnings()) >= 5, 20.0, 'the plant to hold u')
            args = ['--ros-args', '--params-file', str(tmp_path / 'run_params.yaml')]
            group.start_module('controller2', MODULES['controller'], *args)
            stats = wait_finished(rec, n_before + 1, group, 90.0)
    assert int(stats['samples']) == samples
    assert int(stats['timeouts']) >= 5
    u_applied = np.array(rec.values['u_applied'])
    u = np.array(rec.values['u'])
    held_at = sorted(
        int(kv.value) for w in rec.warnings() for kv in w.values if kv.key == 'sample'
    )
    first, n_held = held_at[0], len(held_at)
    assert held_at == list(range(first, first + n_held))  # consecutive samples held
    held = u[first - 1]  # the last u of the killed controller
    gap = u_applied[first + 1 : first + 1 + n_held]  # u_applied(t) is published at t + 1
    np.testing.assert_array_equal(gap, np.full(n_held, held))  # the plant holds u
    first_new = u[first]  # the restarted controller's first output
    y = np.array(rec.values['y'])
    error = np.max(np.abs(np.array(build_stack(params).schedule.setpoint_array()) - y[:samples]))
    k_c, ts, tau_i = 1.2, 8.0, 60.0
    assert abs(first_new - held) <= abs(k_c) * (1.0 + ts / tau_i) * error + 1e-9
    print(f'\nrestart: held u = {held:.4f}, first new u = {first_new:.4f}')


STUCK_NODE = """
import sys, time
from rclpy.node import Node
from gpc_ros.nodes.common import run_node

class Stuck(Node):
    def __init__(self):
        super().__init__('stuck')
        self.create_timer(0.05, self.hang)

    def hang(self):
        print('in the callback', flush=True)
        while True:  # a callback that never returns, SIGINT or not: the executor cannot stop
            try:
                time.sleep(1000)
            except KeyboardInterrupt:
                pass

sys.exit(run_node(Stuck, sys.argv, stop_grace_s=1.0))
"""


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_node_stuck_after_a_stop_signal_still_exits(
    ros_domain_id: int, tmp_path: Path, sig: int
) -> None:
    """A stop signal only asks the node to leave its executor (between callbacks); a node
    stuck in a callback that never returns is ended by the stop watchdog after its grace
    time, exit code 0, with a message and every thread's stack (where it hung)."""
    script = tmp_path / 'stuck.py'
    script.write_text(STUCK_NODE, encoding='utf-8')
    with process_group(ros_domain_id, tmp_path) as group:
        import sys

        stuck = group.start('stuck', [sys.executable, str(script)])
        wait_until(lambda: 'in the callback' in stuck.output(), 30.0, 'the stuck callback')
        os.kill(stuck.pid, sig)
        assert stuck.popen.wait(timeout=15) == 0, stuck.output()
    assert 'stuck in the executor' in stuck.output()
    assert 'in hang' in stuck.output()  # the stuck callback's frame in the stack dump


GIL_HELD_IN_CLEANUP = """
import ctypes, sys
from rclpy.node import Node
from gpc_ros.nodes.common import run_node

class HeldInCleanup(Node):
    def __init__(self):
        super().__init__('held')
        print('running', flush=True)

    def destroy_node(self):
        # a C call that blocks holding the GIL (PyDLL does not release it): no Python thread,
        # the stop watchdog's included, runs again
        ctypes.PyDLL(None).sleep(1000)

sys.exit(run_node(HeldInCleanup, sys.argv, stop_grace_s=1.0))
"""


def test_a_node_whose_cleanup_blocks_holding_the_gil_still_exits(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """The clean-up after the executor (destroy, shutdown, the interpreter's finalization)
    runs in rclpy and Fast DDS with the GIL held, where the watchdog thread cannot run: the
    process still ends (faulthandler's timer, ``stop_grace_s`` + 1 s), exit code 1, with the
    main thread's stack (the frame it hung in)."""
    script = tmp_path / 'held.py'
    script.write_text(GIL_HELD_IN_CLEANUP, encoding='utf-8')
    with process_group(ros_domain_id, tmp_path) as group:
        import sys

        held = group.start('held', [sys.executable, str(script)])
        wait_until(lambda: 'running' in held.output(), 30.0, 'the node')
        os.kill(held.pid, signal.SIGINT)
        assert held.popen.wait(timeout=15) == 1, held.output()
    assert 'Timeout (0:00:02)!' in held.output()
    assert 'in destroy_node' in held.output()


SLOW_FINALIZATION = """
import os, sys, time
from rclpy.node import Node
from gpc_ros.nodes.common import run_node

class SlowTeardown:
    # a module global of __main__, deleted in the interpreter's finalization (daemon threads,
    # the stop watchdog's included, are frozen by then): finalization that is slow, not hung
    def __del__(self, _sleep=time.sleep, _write=os.write):
        _sleep(4.0)
        _write(2, b'finalized\\n')

class Quick(Node):
    def __init__(self):
        super().__init__('quick')
        print('running', flush=True)

slow = SlowTeardown()
sys.exit(run_node(Quick, sys.argv, stop_grace_s=1.0))
"""


def test_a_node_whose_finalization_is_slow_exits_cleanly(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """The interpreter's finalization after ``run_node`` (the garbage collector, the modules'
    teardown) took 1-7 s on a loaded machine; faulthandler's timer, still armed, ended such
    healthy nodes with code 1 ("Timeout ... <no Python frame>"). The timer covers the clean-up
    only: a finalization 4 s long (beyond ``stop_grace_s`` + 1 s = 2 s) ends with code 0."""
    script = tmp_path / 'slow.py'
    script.write_text(SLOW_FINALIZATION, encoding='utf-8')
    with process_group(ros_domain_id, tmp_path) as group:
        import sys

        slow = group.start('slow', [sys.executable, str(script)])
        wait_until(lambda: 'running' in slow.output(), 30.0, 'the node')
        os.kill(slow.pid, signal.SIGINT)
        assert slow.popen.wait(timeout=15) == 0, slow.output()
    assert 'finalized' in slow.output()
    assert 'Timeout' not in slow.output()

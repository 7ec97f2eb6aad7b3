"""Real-time mode over real DDS (separate processes, loopback, own domain).

The plant advances on the wall clock (``lockstep.mode: realtime``, ``lockstep.realtime_scale``);
the controller (``timing.mode: realtime``) answers each sample as soon as its inputs are in and
closes it at a wall-clock deadline (half a period after the plant published it) when an input
is late: held u, or the latest value of a late setpoint (``timing.late_input``), reported
either way. The scenario is ``pid_comparison`` (Ts = 8 s, PI K_c = 1.2, tau_I = 60 s) scaled to
20 samples/s.

Timing assertions, both loose: the wall-clock sample rate (-20 %/+5 %: rclpy timers do not
drift, but on a loaded 2-core machine a callback can be late and rcl then skips the missed
period, so a run can only get slower; this still fails a plant that runs lock step or is paced
by anything other than its timer), and the median delay from y(t) to u(t) seen by the observer
below 30 % of the period (15 ms; measured 1-3 ms; a controller that waits for a timer tick
half a period after the plant, the previous design, has 25 ms).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # type: ignore[import-untyped]
from ros_helpers import (
    Observer,
    ProcessGroup,
    observer,
    process_group,
    stop_all_cleanly,
    wait_until,
)
from stack_ros import MODULES, StackRecording, write_params
from std_msgs.msg import Float64, UInt64

from gpc_ros.nodes.qos import diagnostics_qos, lockstep_qos
from gpc_ros.scenario.handshake import handshake_parameters
from gpc_ros.scenario.params_files import NODE_NAMES, load_params_file
from gpc_ros.scenario.stack import Stack, build_stack, run_in_process

PARAMS = Path(__file__).resolve().parents[1] / 'params'
RATE = 20.0  # samples/s on the wall clock
TS = 8.0  # pid_comparison's sample time, s


def _params(samples: int) -> dict[str, dict[str, object]]:
    params = load_params_file(PARAMS / 'pid_comparison.yaml')
    params['scenario']['duration_s'] = samples * TS
    params['scenario']['events'] = []  # setpoint steps only: the error at a step's end is ~0
    return params


PLANT_RT = {'lockstep.mode': 'realtime', 'lockstep.realtime_scale': TS * RATE}
CONTROLLER_RT = {'timing.mode': 'realtime', 'timing.period_s': 1.0 / RATE}


def start_realtime(
    group: ProcessGroup,
    params: dict[str, dict[str, object]],
    workdir: Path,
    controller_extra: dict[str, object] | None = None,
) -> tuple[Stack, list[str]]:
    """Like ``stack_ros.start_stack`` with the plant and the controller in real-time mode
    (``timing.*`` is a node parameter, unknown to ``build_stack``). Returns the stack and the
    command-line arguments of a node (to restart one)."""
    stack = build_stack(params)
    full = {name: dict(values) for name, values in params.items()}
    for node, values in handshake_parameters(stack, observers=2).items():
        full.setdefault(node, {}).update(values)
    full['plant'].update(PLANT_RT)
    full['controller'].update({**CONTROLLER_RT, **(controller_extra or {})})
    args = ['--ros-args', '--params-file', str(write_params(full, workdir / 'run_params.yaml'))]
    for name in NODE_NAMES:
        if (name == 'estimator' and stack.estimator is None) or (
            name == 'supervisor' and stack.supervisor is None
        ):
            continue
        group.start_module(name, MODULES[name], *args)
    return stack, args


class Timeline:
    """Wall-clock arrival of every y and every /diagnostics status (for ordering, not timing)."""

    def __init__(self, obs: Observer) -> None:
        self.lock = threading.Lock()
        self.y_at: list[float] = []
        self.diag: list[tuple[float, DiagnosticStatus]] = []
        self.u: list[tuple[float, float]] = []
        self.done: list[int] = []
        obs.node.create_subscription(Float64, 'y', self._on_y, lockstep_qos())
        obs.node.create_subscription(UInt64, 'controller/done', self._on_done, lockstep_qos())
        obs.node.create_subscription(Float64, 'u', self._on_u, lockstep_qos())
        # a second reader of u_applied too: the plant waits for observers=2 readers of each
        obs.node.create_subscription(Float64, 'u_applied', lambda _msg: None, lockstep_qos())
        obs.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diag, diagnostics_qos()
        )

    def _on_y(self, msg: Float64) -> None:
        with self.lock:
            self.y_at.append(time.monotonic())

    def _on_u(self, msg: Float64) -> None:
        with self.lock:
            self.u.append((time.monotonic(), msg.data))

    def _on_done(self, msg: UInt64) -> None:
        with self.lock:
            self.done.append(int(msg.data))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        with self.lock:
            self.diag.extend((now, s) for s in msg.status)

    def warnings(self, node: str) -> list[tuple[float, DiagnosticStatus]]:
        with self.lock:
            return [
                (at, s)
                for at, s in self.diag
                if s.level == DiagnosticStatus.WARN and s.name.startswith(f'/{node}:')
            ]


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _finished_at(tl: Timeline) -> float:
    with tl.lock:
        return next(
            at
            for at, s in tl.diag
            if s.level == DiagnosticStatus.OK and s.message.startswith('finished')
        )


def _runs(indices: list[int]) -> list[list[int]]:
    """Consecutive runs of sorted sample indices."""
    runs: list[list[int]] = []
    for i in sorted(indices):
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


def test_realtime_loop_runs_on_the_wall_clock(ros_domain_id: int, tmp_path: Path) -> None:
    samples = 100  # 5 s at 20 samples/s; the setpoint steps 35 -> 40 degC at sample 50
    params = _params(samples)
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=False)
        tl = Timeline(obs)
        start_realtime(group, params, tmp_path)
        wait_until(lambda: rec.finished() is not None, 30.0, 'the plant to finish')
        wait_until(lambda: len(rec.values['u']) >= samples, 5.0, 'the last u')
        time.sleep(0.3)  # anything the controller would send after the end
        stats = rec.finished()
        assert stats is not None
        finished = _finished_at(tl)
        controller_warnings = [s for at, s in tl.warnings('controller') if at < finished]
        plant_warnings = tl.warnings('plant')
        with tl.lock:
            y_at, u_at, done = list(tl.y_at), [at for at, _ in tl.u], list(tl.done)
    # the wall clock: samples / elapsed, seen by the plant and by the observer (y arrivals)
    elapsed = y_at[-1] - y_at[0]
    observed_rate = (len(y_at) - 1) / elapsed
    print(f'\nrealtime: {samples} samples in {elapsed:.2f} s = {observed_rate:.2f} samples/s')
    assert int(stats['samples']) == samples
    assert 0.8 * RATE < float(stats['samples_per_s']) < 1.05 * RATE
    assert 0.8 * RATE < observed_rate < 1.05 * RATE
    # exactly one u per sample (each with its ack, in order), none after the end
    assert done == sorted(set(done)), done
    assert len(done) == len(u_at) == samples, (len(done), len(u_at))
    assert done == list(range(samples))
    # u(t) goes out as soon as the inputs of t are in, not on a timer tick
    delays = sorted(u - y for u, y in zip(u_at, y_at, strict=False))
    median = delays[len(delays) // 2]
    print(f'y -> u delay: median {1e3 * median:.2f} ms, max {1e3 * delays[-1]:.2f} ms')
    assert median < 0.3 / RATE, delays
    # no held or missed samples beyond a few: on an idle machine there are none (measured:
    # 0 of 100 in each of 3 runs); with another test's stack starting on the same 2 cores a
    # delivery can exceed the deadline, and then it must be reported: every held sample is a
    # plant WARN, every late controller input a controller WARN
    held = int(stats['timeouts'])
    print(f'held samples {held}, late controller samples {len(controller_warnings)}')
    assert held <= 5, (stats, [s.message for _, s in plant_warnings])
    assert len([w for _, w in plant_warnings if _values(w)['missing']]) == held
    assert len(controller_warnings) <= 5
    # the loop controlled: y is within 0.3 degC of the setpoint at the end of the step ...
    y = np.array(rec.values['y'])
    assert y.size == samples  # samples 0 .. samples - 1, not the one after the last step
    assert np.max(np.abs(y[90:] - 40.0)) < 0.3, y[90:]
    # ... and u(t) was computed from y(t) of the same sample: up to the first reported late
    # input (on an idle machine: the whole run) the run equals the lock-step loop
    late = [int(_values(w)['sample']) for w in controller_warnings]
    late += [int(_values(w)['sample']) for _, w in plant_warnings]
    first_late = min([samples, *late])
    print(f'equal to the lock-step loop over samples 0..{first_late - 1}')
    ref = run_in_process(build_stack(params))
    n_y = min(first_late + 1, samples)  # y(t) depends on u up to t - 1 only
    np.testing.assert_allclose(y[:n_y], ref.y[:n_y], rtol=0, atol=1e-9)
    u = np.array(rec.values['u'][:first_late])
    np.testing.assert_allclose(u, ref.u[:first_late], rtol=0, atol=1e-9)


def test_realtime_controller_killed_and_restarted(ros_domain_id: int, tmp_path: Path) -> None:
    samples, kill_at = 200, 70
    params = _params(samples)
    params['scenario']['setpoint_times_s'] = [0.0, 400.0]  # 40 degC from sample 50 on
    params['scenario']['setpoint_values'] = [35.0, 40.0]
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=False)
        tl = Timeline(obs)
        _, args = start_realtime(group, params, tmp_path)
        controller = next(p for p in group.processes if p.name == 'controller')
        wait_until(lambda: len(rec.values['y']) >= kill_at, 30.0, 'the first samples')
        os.kill(controller.pid, signal.SIGKILL)
        controller.popen.wait(timeout=5)
        controller.killed = True
        wait_until(lambda: len(tl.warnings('plant')) >= 10, 10.0, 'the plant to hold u')
        group.start_module('controller2', MODULES['controller'], *args)
        wait_until(lambda: rec.finished() is not None, 30.0, 'the plant to finish')
        wait_until(lambda: len(rec.values['u_applied']) >= samples, 5.0, 'the last sample')
        stats = rec.finished()
        assert stats is not None
        plant_warnings = [_values(s) for _, s in tl.warnings('plant')]
    assert int(stats['samples']) == samples
    held_at = [int(v['sample']) for v in plant_warnings if 'u' in v['missing'].split(',')]
    gap = max(_runs(held_at), key=len)  # the samples without a controller
    print(f'\nkilled at ~{kill_at}: plant held u over samples {gap[0]}..{gap[-1]}')
    assert len(gap) >= 10
    assert gap[-1] < samples - 20, f'the restarted controller came too late: {gap}'
    # Both inputs (u and controller/done) are held for every sample of the gap, except that the
    # controller may die between publishing u and its ack: then the first sample holds one.
    assert int(stats['held_inputs']) >= 2 * len(gap) - 1
    u_applied = np.array(rec.values['u_applied'])  # u_applied[t] = u applied over sample t - 1
    y = np.array(rec.values['y'])
    held = u_applied[gap[0]]  # the last u of the killed controller
    np.testing.assert_array_equal(u_applied[gap[0] + 1 : gap[-1] + 2], np.full(len(gap), held))
    # bumpless: the restarted controller starts from (u_applied, y); its first move is one PI
    # step on the current error, no jump back to 0 or to a stale u
    # The first u of the new controller is the first applied value after the gap that differs
    # from the held one: u(t) applied over sample t (u_applied[t + 1]), computed from y(t).
    k = next(i for i in range(gap[-1] + 1, len(u_applied)) if u_applied[i] != held)
    first_new = u_applied[k]
    # One PI step from the reset: K_c[(1 + Ts/tau_i) e(t) - e(t-1)], with e(t-1) of the sample
    # before (under load the first u the plant applies can be the second one computed, whose
    # e(t-1) is then not e(t)); a jump back to 0 or to a stale u is far outside.
    error, previous = abs(40.0 - y[k - 1]), abs(40.0 - y[k - 2])
    k_c, tau_i = 1.2, 60.0
    assert abs(first_new - held) <= k_c * ((1.0 + TS / tau_i) * error + previous) + 1e-9
    print(f'held u = {held:.3f}, first new u = {first_new:.3f} (error {error:.3f} degC)')
    # the loop goes on: few held samples after the restart (none when idle; load, see test 1)
    assert len([i for i in held_at if i > gap[-1] + 2]) <= 5
    assert np.max(np.abs(y[samples - 10 : samples] - 40.0)) < 0.5, y[-10:]


@pytest.mark.parametrize('policy', ['latest', 'hold'])
def test_realtime_stale_input_is_reported(ros_domain_id: int, tmp_path: Path, policy: str) -> None:
    """The scenario (setpoint) is paused with SIGSTOP: at every sample's deadline the controller
    reports ``setpoint`` late on /diagnostics and, with ``timing.late_input: latest``, computes u
    from the fresh y and the last setpoint it has (the loop stays closed), with ``hold`` holds u;
    never silently. The reported u is the one the plant applied."""
    samples, pause_at = 110, 30
    params = _params(samples)
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=False)
        tl = Timeline(obs)
        start_realtime(group, params, tmp_path, {'timing.late_input': policy})
        scenario = next(p for p in group.processes if p.name == 'scenario')

        def late_setpoint() -> list[DiagnosticStatus]:
            return [
                s for _, s in tl.warnings('controller')
                if 'setpoint' in _values(s).get('late', '').split(',')
            ]  # fmt: skip

        wait_until(lambda: len(rec.values['y']) >= pause_at, 30.0, 'the first samples')
        os.kill(scenario.pid, signal.SIGSTOP)
        try:
            # Wait for ten late-setpoint reports, not ten warnings of any kind: under load a
            # controller warning can also be a late y, which the count below does not take.
            wait_until(lambda: len(late_setpoint()) >= 10, 10.0, 'the late setpoint')
        finally:
            os.kill(scenario.pid, signal.SIGCONT)
        wait_until(lambda: rec.finished() is not None, 30.0, 'the plant to finish')
        wait_until(lambda: len(rec.values['u_applied']) >= samples, 5.0, 'the last sample')
        stats = rec.finished()
        assert stats is not None
        finished = _finished_at(tl)
        reports = [_values(s) for at, s in tl.warnings('controller') if at < finished]
        plant_held = {
            int(v['sample'])
            for v in (_values(s) for _, s in tl.warnings('plant'))
            if 'u' in v['missing'].split(',')
        }
    assert int(stats['samples']) == samples
    late = [int(v['sample']) for v in reports]
    run = max(_runs(late), key=len)
    print(f'\nsetpoint paused: controller reported {len(run)} consecutive late samples')
    assert len(run) >= 5  # under load a sample may still see one setpoint of the backlog
    assert len([v for v in reports if 'setpoint' in v['late'].split(',')]) >= 10
    during = [v for v in reports if int(v['sample']) in run]
    assert all(v['late'] == 'setpoint' for v in during), during
    assert all(v['action'] == ('latest' if policy == 'latest' else 'held') for v in during)
    # the plant applied the u the controller reported for each of these samples (except where
    # the plant reported that u came too late for its step: under load, past the deadline)
    u_applied = np.array(rec.values['u_applied'])  # u_applied[t + 1] = u(t)
    on_time = [v for v in during if int(v['sample']) not in plant_held]
    assert len(on_time) >= len(during) - 2, (during, plant_held)
    reported = np.array([float(v['u']) for v in on_time])
    applied = np.array([u_applied[int(v['sample']) + 1] for v in on_time])
    np.testing.assert_array_equal(applied, reported)
    reported = np.array([float(v['u']) for v in during])
    if policy == 'hold':
        assert len(set(reported)) == 1  # u held, not recomputed on the stale setpoint
    else:
        # u recomputed at every sample from the fresh y (the PI moves on the error; a held u
        # would repeat one value)
        assert len(set(reported)) == len(reported), reported
    # after SIGCONT the loop runs on: the last 10 samples on the setpoint (40 degC)
    y = np.array(rec.values['y'])
    assert np.max(np.abs(y[samples - 10 : samples] - 40.0)) < 0.5, y[-10:]


def test_realtime_plant_killed_and_restarted_resumes_from_its_journal(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """Real time: SIGKILL to the plant node between two ticks, a new one started 1 s later on
    the same journal (``restart.journal``). The process continues from its exact state (the
    observed y equals a plant that never stopped, driven by the observed u_applied), the
    sample whose u went to the dead node is held, the new node resumes with the next sample on
    its own wall-clock timer, and the controller answers its samples at once (no held sample
    after the resume but what load gives). Every node exits cleanly."""
    samples, kill_at, down_s = 160, 60, 1.0
    params = _params(samples)
    params['plant']['restart.journal'] = str(tmp_path / 'plant.journal')
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = StackRecording(obs, model=False)
        tl = Timeline(obs)
        _, args = start_realtime(group, params, tmp_path)
        plant = next(p for p in group.processes if p.name == 'plant')
        try:
            wait_until(lambda: len(rec.values['y']) >= kill_at, 30.0, f'sample {kill_at}')
            # stop the plant between two ticks: every message of its last sample is in
            for _ in range(20):
                os.kill(plant.pid, signal.SIGSTOP)
                time.sleep(0.2)
                if len(rec.values['y']) == len(rec.values['u_applied']):
                    break
                os.kill(plant.pid, signal.SIGCONT)
                time.sleep(0.01)
            os.kill(plant.pid, signal.SIGKILL)
            plant.popen.wait(timeout=5)
            plant.killed = True
            published = len(rec.values['y'])
            assert published == len(rec.values['u_applied']), 'stopped mid-publication'
            time.sleep(down_s)
            group.start_module('plant2', MODULES['plant'], *args)
            wait_until(lambda: rec.finished() is not None, 60.0, 'the plant to finish')
            wait_until(lambda: len(rec.values['u_applied']) >= samples, 5.0, 'the last')
        except BaseException:
            print(group.outputs())
            raise
        stats = rec.finished()
        assert stats is not None
        stop_all_cleanly(group)
        restart = [_values(s) for _, s in tl.diag if s.name.endswith(': restart')]
        plant_warnings = [_values(s) for _, s in tl.warnings('plant')]
    assert len(restart) == 1, restart
    resumed = int(restart[0]['sample'])
    assert resumed == published, (resumed, published)
    assert int(restart[0].get('held_sample', -1)) == resumed - 1
    assert int(stats['samples']) == samples
    y, u_applied = np.array(rec.values['y']), np.array(rec.values['u_applied'])
    assert len(y) == samples and len(u_applied) == samples  # each sample once
    twin = build_stack(params).plant
    y_twin = [twin.reset().y] + [twin.step(float(v)).y for v in u_applied[1:]]
    np.testing.assert_allclose(y, y_twin, rtol=0, atol=1e-9)
    held = [int(v['sample']) for v in plant_warnings if 'u' in v.get('missing', '').split(',')]
    later = [t for t in held if t > resumed + 1]
    assert len(later) <= 5, (resumed, held)  # misaligned, every later sample would be held
    print(f'\nreal-time plant restart: resumed at sample {resumed}, held {held}')

"""Faults over real DDS: separate node processes on loopback, a domain of their own.

* measurement faults injected at the plant node (``fault.*`` by scenario events) with the
  plant's screen on, and a burst of random parameter sets from outside while it runs; NaN, a
  spike and a frozen sensor give the in-process run sample for sample;
* transport: relay nodes (:mod:`gpc_ros.nodes.relay_node`) between the controller and the plant
  and supervisor (``u`` with its stamp ``controller/done``) and between the estimator and the
  controller (``model`` with ``estimator/done``): seeded drops, duplicates, delays; the
  controller starts late;
* node restarts: the estimator, the supervisor and the scenario killed (SIGKILL) and started
  again, one after the other; the recorder killed.

Every test keeps to a few hundred samples and a short ``lockstep.timeout_s``.
"""

from __future__ import annotations

import math
import os
import random
import signal
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import (
    Observer,
    ProcessGroup,
    observer,
    paced,
    process_group,
    stop_all_cleanly,
    wait_until,
)
from stack_ros import MODULES, StackRecording, start_stack, wait_finished
from std_msgs.msg import Float64MultiArray

from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.nodes.messages import array_parts
from gpc_ros.nodes.param_tools import params_document
from gpc_ros.nodes.qos import lockstep_qos
from gpc_ros.nodes.run_plan import params_yaml
from gpc_ros.scenario.handshake import handshake_parameters
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import Stack, build_stack, run_in_process
from gpc_ros.supervision.screen import SensorFault

PARAMS = Path(__file__).resolve().parents[1] / 'params'
# the demo before issue 15 (N2 from 10, a smooth start): these tests' screen counts are
# about that run; the Figure 10.7 demo's poor start on purpose swings y beyond the screen
STIRRED_TANK = Path(__file__).resolve().parent / 'data' / 'stirred_tank_2400s.yaml'
RELAY = 'gpc_ros.nodes.relay_node'
TS = 8.0  # demo_stirred_tank


def _demo(samples: int, *, supervisor: bool = True) -> dict[str, dict[str, object]]:
    params = load_params_file(STIRRED_TANK)
    params['scenario']['duration_s'] = samples * TS
    params['scenario']['events'] = []
    if not supervisor:
        del params['supervisor']
    return params


def _status_values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


class FaultRecording(StackRecording):
    """y, u, u_applied, model (with ``accepted``) and every /diagnostics status."""

    def __init__(self, obs: Observer) -> None:
        super().__init__(obs, model=False)
        self.values['accepted'] = []
        obs.node.create_subscription(Float64MultiArray, 'model', self._on_model2, lockstep_qos())

    def _on_model2(self, msg: Float64MultiArray) -> None:
        parts = array_parts(msg)
        with self.lock:
            self.values['model'].append((*parts['a'], *parts['b']))
            self.values['accepted'].append(parts['accepted'][0])

    def statuses(self, name_suffix: str) -> list[dict[str, str]]:
        with self.lock:
            return [
                {'message': s.message, **_status_values(s)}
                for s in self.diagnostics
                if s.name.endswith(name_suffix)
            ]


def write_quoted_params(params: Mapping[str, Mapping[str, object]], path: Path) -> Path:
    """A params file with every string quoted (rcl reads a bare ``y`` in a list as a bool)."""
    document: dict[str, Any] = {}
    for node, values in params.items():
        document.update(params_document(node, dict(values)))
    path.write_text(params_yaml(document), encoding='utf-8')
    return path


def _merged(*layers: Mapping[str, Mapping[str, object]]) -> dict[str, dict[str, object]]:
    """``{node: {parameter: value}}`` layers merged, later layers winning."""
    out: dict[str, dict[str, object]] = {}
    for layer in layers:
        for node, values in layer.items():
            out.setdefault(node, {}).update(values)
    return out


@dataclass
class Launch:
    stack: Stack
    params_file: Path
    args: dict[str, list[str]]


def launch(
    group: ProcessGroup,
    params: Mapping[str, Mapping[str, object]],
    workdir: Path,
    *,
    extra: Mapping[str, Mapping[str, object]] | None = None,
    remaps: Mapping[str, Sequence[str]] | None = None,
    skip: Sequence[str] = (),
    observers: int = 1,
    recorder: bool = False,
) -> Launch:
    """Start the stack's nodes with one params file plus ``extra`` values per node and
    ``remaps`` (``-r`` arguments) per node; nodes in ``skip`` are left for the caller."""
    stack = build_stack(params)
    handshake = handshake_parameters(stack, observers=observers, recorder=recorder)
    path = write_quoted_params(
        _merged(params, handshake, extra or {}), workdir / 'run_params.yaml'
    )
    args: dict[str, list[str]] = {}
    for name in MODULES:
        if name == 'supervisor' and stack.supervisor is None:
            continue
        argv = ['--ros-args', '--params-file', str(path)]
        for remap in (remaps or {}).get(name, ()):
            argv += ['-r', remap]
        args[name] = argv
        if name not in skip:
            group.start_module(name, MODULES[name], *argv)
    return Launch(stack, path, args)


def start_relay(
    group: ProcessGroup,
    name: str,
    topics: Sequence[str],
    readers: Mapping[str, int],
    **values: Any,
) -> None:
    """A relay node named ``name`` for ``topics`` (first the value, then its ack)."""
    argv = ['--ros-args', '-r', f'__node:={name}']
    argv += ['-p', f'topics:={list(topics)!r}']
    argv += ['-p', f'handshake.subscribers:={[f"{t}:{n}" for t, n in readers.items()]!r}']
    for key, value in values.items():
        argv += ['-p', f'{key}:={value!r}']
    group.start_module(name, RELAY, *argv)


def _finished(rec: FaultRecording, group: ProcessGroup, timeout_s: float) -> dict[str, str]:
    try:
        wait_until(lambda: rec.finished() is not None, timeout_s, 'the plant to finish')
    except BaseException:
        print(group.outputs())
        raise
    stats = rec.finished()
    assert stats is not None
    return stats


# -- measurement faults + a parameter burst ---------------------------------------------------
BURST_VALUES: dict[str, list[Any]] = {
    'controller': [
        ('n2', [0, 1, 25, -3, 10**9]),
        ('lam', [math.nan, -1.0, 1e300, 0.5, math.inf]),
        ('P', ['', '1 - 0.7q^-1', '(((', '0', 'nan']),
        ('C_c', ['1 - 0.8q^-1', '1, 2', '1 - 1.2q^-1', 'q']),
        ('limits.u_max', [100.0, -5.0, math.nan, 1e308]),
        ('nu', [1, 0, 50]),
        ('controller_type', ['pp']),
    ],
    'estimator': [
        ('trace', [0.1, -1.0, math.inf, 1e300]),
        ('C_e', ['(1 - 0.8q^-1)^2', '', '2', '1,' * 2000 + '1']),
        ('na', [5]),
        ('forgetting_min', [0.0, 2.0, 0.6]),
    ],
    'supervisor': [
        ('variance_target', [4.0, -1.0, math.nan]),
        ('rise_time_target_s', [80.0, 0.0, math.inf]),
        ('n2_bounds', [[3, 30], [30, 3], [1]]),
    ],
}


def _burst(obs: Observer, rng: random.Random, count: int) -> list[tuple[str, str, Any, bool, str]]:
    """``count`` random single sets on the controller, estimator and supervisor services."""
    clients = {n: AsyncParameterClient(obs.node, f'/{n}') for n in BURST_VALUES}
    for client in clients.values():
        assert client.wait_for_services(timeout_sec=10.0)
    out = []
    for _ in range(count):
        node = rng.choice(list(BURST_VALUES))
        name, values = rng.choice(BURST_VALUES[node])
        value = rng.choice(values)
        future = clients[node].set_parameters([Parameter(name, value=value)])
        wait_until(future.done, 10.0, f'the reply of {node} to {name}')
        result = future.result().results[0]
        out.append((node, name, value, result.successful, result.reason))
    return out


def test_measurement_faults_and_parameter_burst(ros_domain_id: int, tmp_path: Path) -> None:
    samples = 130
    params = _demo(samples)
    at = {'nan': 70, 'spike': 90, 'range': 110}  # samples whose y is corrupted
    params['scenario']['events'] = [
        f'{(at["nan"] - 1) * TS} plant fault.mode nan',
        f'{(at["spike"] - 1) * TS} plant fault.value 15.0',
        f'{(at["spike"] - 1) * TS} plant fault.mode offset',
        f'{(at["range"] - 1) * TS} plant fault.value 54.0',
        f'{(at["range"] - 1) * TS} plant fault.mode value',
    ]
    screen = {
        'screen.enabled': True,
        'screen.max_rate': 6.0,
        'screen.y_min': 22.0,
        'screen.y_max': 54.0,
        'lockstep.timeout_s': 2.0,
    }
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = FaultRecording(obs)
        launch(group, params, tmp_path, extra={'plant': screen})
        wait_until(lambda: len(rec.values['u']) >= 20, 60.0, 'the first samples')
        burst = _burst(obs, random.Random(7), 16)
        stats = _finished(rec, group, 90.0)
        stop_all_cleanly(group)
    assert int(stats['samples']) == samples
    assert stats['measurements_rejected'] == '3' and stats['faults_injected'] == '3'
    measurement = rec.statuses(': measurement')
    assert sorted(int(s['sample']) for s in measurement) == sorted(at.values())
    assert all(s['rejected'] == 'True' and s['reason'] for s in measurement)
    y, u = np.array(rec.values['y']), np.array(rec.values['u'])
    model, accepted = rec.values['model'], rec.values['accepted']
    for t in at.values():
        assert math.isnan(y[t]), t  # published as NaN
        assert u[t] == u[t - 1], t  # the controller holds u
        assert model[t] == model[t - 1] and accepted[t] == 0.0, t  # theta not absorbed
    rest = np.delete(y[:samples], list(at.values()))
    assert np.all(np.isfinite(rest))
    assert np.all(np.isfinite(u)) and np.all((u >= 0.0) & (u <= 100.0))
    rejected = [b for b in burst if not b[3]]
    assert rejected and all(b[4] for b in rejected)
    named = [b for b in rejected if not b[4].startswith('Wrong parameter type')]
    assert all(b[1] in b[4] for b in named), named
    print(f'\nburst: {len(burst) - len(rejected)} accepted, {len(rejected)} rejected')


# -- injected faults: the node stack equals the in-process run ------------------------------
def test_injected_faults_equal_in_process(ros_domain_id: int, tmp_path: Path) -> None:
    """NaN, a spike and a frozen sensor injected by scenario events, screened by the plant:
    separate node processes give the in-process run (``build_stack`` applies ``fault.*`` and
    ``screen.*`` as the plant node does) sample for sample, NaNs included, and the plant
    reports exactly the in-process chain's corrupted and rejected readings."""
    from test_faults_measurement import SPAN, fault_params

    samples = 110
    faults = {
        50: SensorFault(mode='nan', samples=2),
        65: SensorFault(mode='offset', value=15.0, samples=1),
        80: SensorFault(mode='frozen', samples=9),
    }
    params = fault_params(faults, SPAN)
    params['scenario']['duration_s'] = samples * TS
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = FaultRecording(obs)
        start_stack(group, params, tmp_path)
        stats = wait_finished(rec, samples, group, 90.0)
        stop_all_cleanly(group)
    ref_stack = build_stack(params)
    ref = run_in_process(ref_stack)
    assert int(stats['samples']) == samples and stats['timeouts'] == '0', stats
    y, u = np.array(rec.values['y'][:samples]), np.array(rec.values['u'][:samples])
    np.testing.assert_allclose(y, ref.y, rtol=0, atol=1e-9)  # NaN where the screen rejected
    np.testing.assert_allclose(u, ref.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.values['u_applied'][1:], ref.u_applied[:-1], atol=1e-9)
    theta = np.array(rec.values['model'][:samples])
    ref_theta = np.array([(*A[1:], *B) for A, B in ref.theta])
    np.testing.assert_allclose(theta, ref_theta, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec.values['accepted'][:samples], ref.accepted)
    events = [(t, m) for t, m in ref_stack.plant.events if t < samples]
    rejected = [t for t, m in events if not m.ok]
    assert rejected == [int(t) for t in np.flatnonzero(np.isnan(ref.y))]
    assert {50, 51, 65} <= set(rejected) and set(range(84, 89)) <= set(rejected), rejected
    reported = [(int(s['sample']), s['rejected'] == 'True') for s in rec.statuses(': measurement')]
    assert sorted(reported) == [(t, not m.ok) for t, m in events]
    assert stats['faults_injected'] == str(sum(f.samples for f in faults.values()))
    assert stats['measurements_rejected'] == str(len(rejected))


# -- transport: relays, a late controller ------------------------------------------------------
def test_relayed_drops_duplicates_delays_and_late_controller(
    ros_domain_id: int, tmp_path: Path
) -> None:
    samples, timeout_s = 150, 1.0  # long enough that the suite's load adds no timeout
    # Without the supervisor: its first retune (decided at sample 70) is a parameter-service
    # round trip that took longer than timeout_s under the full suite's load, a held sample
    # that is no transport fault.
    params = _demo(samples, supervisor=False)
    stack = build_stack(params)
    hs = handshake_parameters(stack, observers=1)
    u_readers = int(str(hs['controller']['handshake.subscribers'][0]).rpartition(':')[2])  # type: ignore[index]
    model_readers = int(str(hs['estimator']['handshake.subscribers'][0]).rpartition(':')[2])  # type: ignore[index]
    faults = {
        'drop_probability': 0.03,
        'duplicate_probability': 0.1,
        'delay_s': 0.005,
        'delay_jitter_s': 0.02,
        'faults_from': 30,
    }
    extra: dict[str, dict[str, object]] = {
        'plant': {'lockstep.timeout_s': timeout_s},
        'controller': {'handshake.subscribers': ['u:1']},
        'estimator': {'handshake.subscribers': ['model:1']},
    }
    remaps = {
        'controller': ['u:=u_raw', 'controller/done:=controller/done_raw'],
        'estimator': ['model:=model_raw', 'estimator/done:=estimator/done_raw'],
    }
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = FaultRecording(obs)
        run = launch(group, params, tmp_path, extra=extra, remaps=remaps, skip=['controller'])
        start_relay(
            group,
            'relay_u',
            ['u', 'controller/done:std_msgs/msg/UInt64'],
            {'u': u_readers},
            seed=11,
            **faults,
        )
        start_relay(
            group,
            'relay_model',
            ['model:std_msgs/msg/Float64MultiArray', 'estimator/done:std_msgs/msg/UInt64'],
            {'model': model_readers},
            seed=12,
            **faults,
        )
        time.sleep(2.0)  # the controller starts late: the plant waits for it
        assert not rec.values['y'] or len(rec.values['u']) == 0
        group.start_module('controller', MODULES['controller'], *run.args['controller'])
        stats = _finished(rec, group, 120.0)
        stop_all_cleanly(group)
    relay = rec.statuses(': relay')
    drops = {int(s['sample']) for s in relay if s['fault'] == 'drop'}
    dups = [int(s['sample']) for s in relay if s['fault'] == 'duplicate']
    held = rec.statuses(': lockstep')
    held_samples = {int(s['sample']) for s in held if 'sample' in s and 'missing' in s}
    assert int(stats['samples']) == samples
    assert drops and dups, relay
    # every dropped bundle cost exactly its sample (the index its ack carries) a timeout;
    # duplicates and delays cost nothing
    assert held_samples == {k for k in drops if k < samples}, (held_samples, drops)
    assert int(stats['timeouts']) == len(held_samples)
    u_applied = np.array(rec.values['u_applied'])
    for t in held_samples:
        if t + 1 < len(u_applied):  # u_applied(t) is published at t + 1: the held value
            assert u_applied[t + 1] == u_applied[t], t
    y, u = np.array(rec.values['y'][:samples]), np.array(rec.values['u'])
    assert np.all(np.isfinite(y)) and np.all(np.isfinite(u))
    # the late start changed nothing: the samples before the first fault are the reference's
    ref = run_in_process(build_stack(params))
    first = min(drops | set(dups) | {samples})
    np.testing.assert_allclose(u[:first], ref.u[:first], rtol=0, atol=1e-9)
    err = np.abs(y[-50:] - ref.w[-50:]).mean()
    err_ref = np.abs(ref.y[-50:] - ref.w[-50:]).mean()
    assert err <= 2.0 * err_ref + 0.5, (err, err_ref)
    print(f'\nrelays: {len(drops)} drops, {len(dups)} duplicates; {stats}')


# -- restarts --------------------------------------------------------------------------------
@dataclass
class RestartRun:
    rec: FaultRecording
    stats: dict[str, str]
    kills: dict[str, int]
    """node -> the sample reached when it was killed."""
    restarted_at: dict[str, int]
    models: dict[str, tuple[int, int]]
    """node -> the model messages received when it was killed and when it was started again."""
    samples: int
    outputs: str


@pytest.fixture(scope='module')
def restart_run(
    tmp_path_factory: pytest.TempPathFactory, module_ros_domain_id: int
) -> Iterator[RestartRun]:
    """One run of the demo with the estimator, the supervisor and the scenario killed
    (SIGKILL) one after the other and started again."""
    domain = module_ros_domain_id
    tmp_path = tmp_path_factory.mktemp('restarts')
    samples = 170
    params = _demo(samples)
    order = [('estimator', 35), ('supervisor', 80), ('scenario', 125)]
    kills: dict[str, int] = {}
    restarted: dict[str, int] = {}
    models: dict[str, tuple[int, int]] = {}
    with observer(domain) as obs, process_group(domain, tmp_path) as group:
        rec = FaultRecording(obs)
        extra = {
            'plant': {
                'lockstep.timeout_s': 0.3,
                'lockstep.credit_topic': 'paced/written',
                'lockstep.max_ahead': 1,
            }
        }
        # the observer paces the plant, so each kill falls at its sample
        with paced(obs, 'paced/written', order[0][1], group) as grant:
            run = launch(group, params, tmp_path, extra=extra)
            for i, (name, at) in enumerate(order):

                def reached(at: int = at) -> bool:
                    return len(rec.values['y']) >= at

                wait_until(reached, 60.0, f'sample {at}')
                process = next(p for p in group.processes if p.name == name)
                os.kill(process.pid, signal.SIGKILL)
                process.popen.wait(timeout=5)
                process.killed = True
                kills[name] = len(rec.values['u_applied'])
                killed_models = len(rec.values['model'])
                grant[0] = order[i + 1][1] if i + 1 < len(order) else samples
                n = len(rec.warnings())

                def held(n: int = n) -> bool:
                    return len(rec.warnings()) >= n + 3

                wait_until(held, 20.0, 'the plant to hold')
                group.start_module(f'{name}2', MODULES[name], *run.args[name])
                restarted[name] = len(rec.values['u_applied'])
                models[name] = (killed_models, len(rec.values['model']))
            stats = _finished(rec, group, 120.0)
        outputs = group.outputs()
        stop_all_cleanly(group)
    yield RestartRun(rec, stats, kills, restarted, models, samples, outputs)


def _held_samples(rec: FaultRecording) -> list[int]:
    return sorted(
        int(s['sample']) for s in rec.statuses(': lockstep') if 'sample' in s and 'missing' in s
    )


def test_restarts_loop_keeps_controlling(restart_run: RestartRun) -> None:
    """Every sample is stepped; while a node is down the plant holds what is missing, names it
    and goes on; u stays finite and within its limits throughout."""
    run = restart_run
    assert int(run.stats['samples']) == run.samples, run.outputs
    u = np.array(run.rec.values['u'])
    assert np.all(np.isfinite(u)) and np.all((u >= 0.0) & (u <= 100.0))
    missing = {s['missing'] for s in run.rec.statuses(': lockstep') if s.get('missing')}
    assert any('estimator/done' in m for m in missing)
    assert any('supervisor/done' in m for m in missing)
    assert any('scenario/done' in m for m in missing)


def test_restarted_estimator_and_supervisor_resume(restart_run: RestartRun) -> None:
    """After the estimator and the supervisor come back the plant stops timing out: the gaps
    are the down times only (the bag shows them as held samples)."""
    run = restart_run
    held = _held_samples(run.rec)
    for name in ('estimator', 'supervisor'):
        down = range(run.kills[name] - 2, run.restarted_at[name] + 30)
        assert any(t in down for t in held), (name, held)
    later = [
        t for t in held if run.restarted_at['supervisor'] + 30 < t < run.kills['scenario'] - 3
    ]
    missing = {
        int(s['sample']): s['missing']
        for s in run.rec.statuses(': lockstep')
        if 'sample' in s and 'missing' in s and int(s['sample']) in later
    }
    assert later == [], (later, missing, run.restarted_at)


def test_estimator_restart_warms_up_then_is_accepted(restart_run: RestartRun) -> None:
    """The restarted estimator starts from its initial estimate: it joins the run in progress, so
    its first ``startup_samples`` (25) models are published as not accepted (the controller keeps
    the model it had) and the ones after are accepted; u stays finite.

    Without the warm-up the initial estimate was accepted at once, and in 5 of 8 runs y
    overshot the next setpoint step, in 4 of them to the 54 degC clip (the test below)."""
    run = restart_run
    y = np.array(run.rec.values['y'])
    start, end = run.restarted_at['estimator'], run.kills['supervisor']
    assert np.all(np.isfinite(y[start:end]))
    first, last = run.models['estimator'][1], run.models['supervisor'][0]
    accepted = run.rec.values['accepted'][first:last]
    print(f'\nrestarted estimator: {len(accepted)} models: {accepted}')
    warmup = EstimatorConfig().startup_samples
    assert len(accepted) > warmup, (first, last)  # the new estimator's models, up to the kill
    # the observer may have missed the first models of the new node (before it matched): the
    # not-accepted ones form one run at the start, at most warmup long, and all later ones pass
    k = next(i for i, a in enumerate(accepted) if a == 1.0)
    assert k <= warmup and all(a == 0.0 for a in accepted[:k]), accepted
    assert k >= warmup - 5, accepted  # the warm-up happened (a few first models may be unseen)
    after = accepted[k:]  # the estimator's own checks may still reject an update now and then
    assert sum(a == 1.0 for a in after) >= 0.5 * len(after) and after[-1] == 1.0, accepted


def test_estimator_restart_keeps_y_near_the_setpoint(restart_run: RestartRun) -> None:
    """By the supervisor's kill (30-40 samples after the estimator's restart) y is back near
    the setpoint: mean |y - w| over the last 10 samples < 1.0 degC (measured in the good runs
    0.56-0.62 degC, the fault-free in-process run 0.56: the noise; no model would leave the
    loop near 35 degC, 5 from the setpoint)."""
    run = restart_run
    y = np.array(run.rec.values['y'])
    end = run.kills['supervisor']
    w = build_stack(_demo(run.samples)).schedule.setpoint_array()
    error = float(np.mean(np.abs(y[end - 10 : end] - w[end - 10 : end])))
    print(f'\nafter the estimator restart: mean |y - w| {error:.2f} degC')
    assert error < 1.0, np.round(y[end - 20 : end], 2).tolist()


def test_scenario_restart_realigns_the_supervisor(restart_run: RestartRun) -> None:
    run = restart_run
    held = _held_samples(run.rec)
    after = [t for t in held if t > run.restarted_at['scenario'] + 30]
    # Misaligned, the supervisor never acknowledges again: every later sample is held (about
    # 15 here). An isolated hold is a 0.3 s timeout under the load of the parallel suite.
    assert len(after) <= 2, f'{len(after)} samples held after the scenario came back: {after}'


# -- the plant killed and restarted ------------------------------------------------------------
RECORDER = 'gpc_ros.nodes.recorder_node'


def test_plant_killed_and_restarted_resumes_from_its_journal(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """SIGKILL to the plant node mid-run, a new one started 1.5 s later on the same journal
    (``restart.journal``): it replays the journal, so the simulated process continues from the
    exact state it had (the observed y equals a plant that never stopped, driven by the
    observed u_applied); the sample it had published is held (its u went to the dead node) and
    it resumes with the next, and the other nodes take its samples at once (``plant/sample``).
    The bag has every sample once, the down time as a gap between two samples, and the restart
    on ``/diagnostics``; every node exits cleanly. The controller is stopped (SIGSTOP) while
    the plant is killed, so the plant is waiting for u, not in the middle of a publication
    (the journal's other case, a node killed between a step and the next sample, is in
    test_stack)."""
    from gpc_ros.bag.io import read_bag

    samples, kill_at, down_s = 150, 60, 1.5
    params = _demo(samples)
    stack = build_stack(params)
    bag = tmp_path / 'bag'
    extra: dict[str, dict[str, object]] = {
        'plant': {'restart.journal': str(tmp_path / 'plant.journal'), 'lockstep.timeout_s': 2.0},
        'recorder': {'topics': [*stack.topics, '/diagnostics'], 'bag_path': str(bag)},
    }
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = FaultRecording(obs)
        run = launch(group, params, tmp_path, extra=extra, recorder=True)
        argv = ['--ros-args', '--params-file', str(run.params_file)]
        group.start_module('recorder', RECORDER, *argv)
        plant = next(p for p in group.processes if p.name == 'plant')
        controller = next(p for p in group.processes if p.name == 'controller')
        try:
            wait_until(lambda: len(rec.values['y']) >= kill_at, 60.0, f'sample {kill_at}')
            os.kill(controller.pid, signal.SIGSTOP)
            # the plant has published its sample and waits for u: the observer has every
            # message of it (a message still in flight when the node dies can be lost)
            deadline = time.monotonic() + 30.0
            seen = (-1, -1)
            while True:
                now = len(rec.values['y']), len(rec.values['u_applied'])
                if now == seen and (now[0] == now[1] or time.monotonic() > deadline):
                    break
                seen = now
                time.sleep(0.3)
            os.kill(plant.pid, signal.SIGKILL)
            plant.popen.wait(timeout=5)
            plant.killed = True
            os.kill(controller.pid, signal.SIGCONT)
            time.sleep(down_s)
            published = len(rec.values['y'])
            group.start_module('plant2', MODULES['plant'], *run.args['plant'])
            stats = _finished(rec, group, 120.0)
            wait_until(lambda: len(rec.values['u']) >= samples, 10.0, 'the last u')
        except BaseException:
            os.kill(controller.pid, signal.SIGCONT)
            counts = {topic: len(rec.values[topic]) for topic in ('y', 'u', 'u_applied')}
            print(f'the observer has {counts} messages (a "last u" timeout, once: which?)')
            print(group.outputs())
            raise
        stop_all_cleanly(group)
    restart = rec.statuses(': restart')
    assert len(restart) == 1, restart
    resumed = int(restart[0]['sample'])
    held = int(restart[0]['held_sample']) if 'held_sample' in restart[0] else None
    assert resumed == published and held == resumed - 1, (resumed, published, held)
    assert int(stats['samples']) == samples
    y, u = np.array(rec.values['y']), np.array(rec.values['u'])
    u_applied = np.array(rec.values['u_applied'])
    assert len(y) == samples and len(u_applied) == samples  # each sample once
    assert np.all(np.isfinite(y)) and np.all(np.isfinite(u))
    # the process went on from its state: a plant that never stopped, driven by the same
    # u_applied (u_applied(t) is published with sample t + 1), gives the same y
    twin = build_stack(params).plant
    y_twin = [twin.reset().y] + [twin.step(float(v)).y for v in u_applied[1:]]
    np.testing.assert_allclose(y, y_twin, rtol=0, atol=1e-9)
    # the others took the new plant's samples at once: no sample held after the resume
    # (misaligned, every later sample would be; an isolated one is the suite's load)
    later = [t for t in _held_samples(rec) if t > resumed]
    assert len(later) <= 2, later
    reported = {
        int(s['sample'])
        for s in rec.statuses(': lockstep')
        if 'u' in s.get('missing', '').split(',')
    }
    # the actuator: u as commanded, except the sample whose u was lost with the node and the
    # samples the plant reported held (it held u_applied over them)
    for t in range(samples - 1):
        expected = u_applied[t] if t == held or t in reported else u[t]
        context = (t, resumed, held, sorted(reported), u[t - 2 : t + 3], u_applied[t - 1 : t + 4])
        assert u_applied[t + 1] == pytest.approx(expected, abs=1e-12), context
    data = read_bag(bag)
    assert data.n_samples == samples
    np.testing.assert_allclose(np.diff(data.clock_s), TS)  # every sample once, in order
    stamps = data.series('/clock').stamps_ns
    gap_s = (stamps[resumed] - stamps[resumed - 1]) * 1e-9
    assert gap_s >= down_s, gap_s
    np.testing.assert_allclose(data.signal('y'), y, rtol=0, atol=0)
    bag_restart = [
        status
        for msg in data.series('/diagnostics').values
        for status in msg.status
        if status.name.endswith(': restart')
    ]
    assert len(bag_restart) == 1
    print(f'\nplant restart: resumed at sample {resumed} (held {held}), gap {gap_s:.2f} s')

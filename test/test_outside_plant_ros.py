"""An outside plant under ``gpc-ros run`` over real DDS (docs/outside-plant.md).

The plant is :mod:`outside_plant` (test/outside_plant.py): plain rclpy written against the
documented contract only (Float64 ``y`` on its own wall-clock timer, ``u`` applied when it
arrives, optionally ``u_applied``), no gpc_ros import, its own process. The stack is
``gpc-ros run FILE`` with ``plant: external``: every node but the plant, in real time, Ts = 0.2
s, self-tuning GPC with the supervisor on. The plant is first order plus dead time (K = 1,
tau = 1 s, L = 0.2 s). Everything is judged from the run's bag.

What the test does to the plant is timed by the plant's own count of ``u`` received (one per
sample: its state file), never by sleeping for the stack; the 3 s pause is the one wall-clock
interval the test sets on purpose (SIGSTOP, 3 s, SIGCONT).
"""

from __future__ import annotations

import itertools
import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

from ros_helpers import observer, process_group, ros_env, shm_clean, wait_until
from std_msgs.msg import Float64

from gpc_ros.bag.io import BagData, read_bag

HERE = Path(__file__).resolve().parent
PLANT = HERE / 'outside_plant.py'
TS = 0.2
STEPS = ((6.0, 1.0), (20.0, 2.0))
"""(time s, setpoint): two steps of 1.0."""
DURATION_S = 34.0
MAX_AGE_S = 0.4
DOWN_S = 1.0
"""How long the killed plant stays down before it is started again."""
RUN_TIMEOUT_S = 120.0
TUNING_DECISIONS = ('servo', 'regulatory')
"""The supervisor's tuning decisions; any other kind (instability, detune, backup, ...) is an
alarm, false on this well-behaved plant."""


def scenario(path: Path) -> Path:
    """The run's params file."""
    doc: dict[str, Any] = {
        '/**': {'ros__parameters': {'sample_time_s': TS}},
        # a y older than 2 Ts misses the sample: a plant process stalled for less (a loaded
        # machine) is not a fault
        'plant': {'ros__parameters': {'plant': 'external', 'max_age_s': MAX_AGE_S}},
        'controller': {
            'ros__parameters': {
                'controller_type': 'gpc',
                'adaptive': True,
                'n1': 1,
                'n2': 10,
                'nu': 1,
                'lam': 0.0,
                'C_c': '1 - 0.8q^-1',
                'startup': {'levels': [0.5, 0.0], 'period': 5, 'n_samples': 20},
            }
        },
        'estimator': {
            'ros__parameters': {
                'na': 1,
                'nb': 1,
                'C_e': '(1 - 0.9q^-1)^2',
                'trace': 0.02,
                'gain_sign': 1,
                'gain_min': 0.1,
                'gain_max': 10.0,
                'require_stable_A': True,
            }
        },
        'supervisor': {
            'ros__parameters': {
                'enabled': True,
                'servo_knob': 'n2',
                'servo_objective': 'rise_time',
                'rise_time_target_s': 1.2,
                'regulatory_objective': 'variance',
                'variance_target': 0.01,
                'na': 1,
                'start_sample': 100,
                'servo_window': 20,
                'regulatory_period': 30,
                'monitor_start_sample': 25,
                'detune_step': 0.5,
                'du_floor': 0.3,
                'settle_before_level': True,
            }
        },
        'scenario': {
            'ros__parameters': {
                'duration_s': DURATION_S,
                'setpoint_times_s': [0.0, *(t for t, _ in STEPS)],
                'setpoint_values': [0.0, *(w for _, w in STEPS)],
            }
        },
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class Plant:
    """The outside plant process (restartable on its state file)."""

    def __init__(self, env: dict[str, str], workdir: Path, *args: str) -> None:
        self.env, self.workdir, self.args = env, workdir, args
        self.state = workdir / 'plant_state.json'
        self.starts = 0
        self.proc = self.start()

    def start(self) -> subprocess.Popen[bytes]:
        self.starts += 1
        log = (self.workdir / f'plant{self.starts}.log').open('wb')
        argv = [sys.executable, str(PLANT), '--state', str(self.state), *self.args]
        self.proc = subprocess.Popen(argv, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        return self.proc

    def u_count(self) -> int:
        try:
            return int(json.loads(self.state.read_text())['u_count'])
        except (OSError, ValueError, KeyError):
            return 0

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def env(ros_domain_id: int, tmp_path: Path) -> dict[str, str]:
    return ros_env(ros_domain_id, tmp_path / 'roslog')


def start_run(env: dict[str, str], tmp_path: Path) -> subprocess.Popen[str]:
    file = scenario(tmp_path / 'fopdt.yaml')
    argv = [sys.executable, '-m', 'gpc_ros', 'run', str(file), '--out', str(tmp_path / 'bag')]
    argv += ['--quiet', '--domain-id', env['ROS_DOMAIN_ID']]
    return subprocess.Popen(
        argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


@pytest.fixture
def running(env: dict[str, str], tmp_path: Path) -> Iterator[Any]:
    """``start(plant_args...) -> plant``; the run and the plant are stopped at the end."""
    made: list[tuple[Plant, subprocess.Popen[str]]] = []

    def start(*args: str) -> tuple[Plant, subprocess.Popen[str]]:
        plant = Plant(env, tmp_path, *args)
        made.append((plant, start_run(env, tmp_path)))
        return made[-1]

    yield start
    for plant, run in made:
        if run.poll() is None:
            run.send_signal(signal.SIGINT)
            try:
                run.wait(timeout=20)
            except subprocess.TimeoutExpired:
                run.kill()
        plant.stop()
    shm_clean()


def finish(plant: Plant, run: subprocess.Popen[str]) -> tuple[BagData, str]:
    out, _ = run.communicate(timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, out
    plant.stop()
    return read_bag(plant.workdir / 'bag'), out


def statuses(data: BagData, name: str) -> list[Any]:
    return [s for msg in data.series('/diagnostics').values for s in msg.status if s.name == name]


def last_quarter_offsets(data: BagData, bounds: list[int] | None = None) -> list[float]:
    """Max |y - w| over the last quarter of each step (``bounds``: the samples of the steps
    and the end), relative to the step (1.0)."""
    y, w = data.series('y').values, data.series('setpoint').values
    if bounds is None:
        bounds = [round(t / TS) for t, _ in STEPS] + [round(DURATION_S / TS)]
    n = min(y.size, w.size)  # a run stopped by Ctrl-C may end between a sample's messages
    out = []
    for start, end in itertools.pairwise([min(b, n) for b in bounds]):
        first = end - (end - start) // 4
        out.append(float(np.max(np.abs(y[first:end] - w[first:end]))))
    return out


def sampled(data: BagData) -> dict[str, np.ndarray]:
    sig = data.series('plant/signals')
    return {label: sig.values[:, i] for i, label in enumerate(sig.labels)}


def check_no_alarm(data: BagData) -> None:
    decisions = list(data.series('supervisor/decision').values)
    kinds = [text.split(' ', 2)[1].rstrip(':') for text in decisions]
    assert all(kind in TUNING_DECISIONS for kind in kinds), decisions


def latency_ms(data: BagData, skip: int = 10) -> np.ndarray:
    """Sample instant (the recorder's receive time of /clock) to u (its receive time of u)."""
    clock, u = data.series('/clock').stamps_ns, data.series('u').stamps_ns
    n = min(clock.size, u.size)
    return (u[skip:n] - clock[skip:n]) / 1e6


def test_pause_kill_restart_and_nan_bursts(running: Any) -> None:
    plant, run = running('--rate', '20', '--u-applied')
    # step 1 (from sample 30) has settled by sample 60: pause the plant process for 3 s
    wait_until(lambda: plant.u_count() >= 60, 60.0, 'the loop to reach sample 60')
    plant.proc.send_signal(signal.SIGSTOP)
    time.sleep(3.0)
    plant.proc.send_signal(signal.SIGCONT)
    # step 2 is at sample 100: kill the plant at 110 and start it again
    wait_until(lambda: plant.u_count() >= 110, 30.0, 'the loop to reach sample 110')
    plant.proc.kill()
    plant.proc.wait()
    # down 1 s before the new process starts: its start-up alone (0.5-1.6 s, the machine's
    # load) could be shorter than the age limit (0.4 s) plus a sample's phase, and on a quiet
    # machine no sample was missed at the kill (2 of 6 runs)
    time.sleep(DOWN_S)
    plant.start()
    wait_until(lambda: plant.u_count() >= 125, 30.0, 'the restarted plant to get u again')
    plant.proc.send_signal(signal.SIGUSR1)  # 0.5 s of NaN readings
    data, _ = finish(plant, run)

    sig = sampled(data)
    missed = sig['missed'] > 0.5
    u = data.series('u').values
    model = data.series('model')
    theta = model.values[:, [i for i, label in enumerate(model.labels) if label != 'accepted']]
    n = min(missed.size, u.size, theta.shape[0])
    # a missed sample holds u and leaves the model as it was
    held = [t for t in range(1, n) if missed[t]]
    assert held
    assert all(u[t] == u[t - 1] for t in held)
    assert all(np.array_equal(theta[t], theta[t - 1]) for t in held)
    # each run of missed samples reported once at its start and once at its end, with the count
    sampler = statuses(data, '/plant: sampler')
    starts = [s for s in sampler if 'missed (' in s.message]
    ends = [{kv.key: kv.value for kv in s.values} for s in sampler if 'fresh again' in s.message]
    assert len(starts) == len(ends) >= 1, [s.message for s in sampler]
    first = [int({kv.key: kv.value for kv in a.values}['sample']) for a in starts]
    runs = [(f, int(e['missed'])) for f, e in zip(first, ends, strict=True)]
    assert int(missed.sum()) == sum(count for _, count in runs)
    # the pause: 3 s at Ts = 0.2 s, less the age limit (2 samples), +-1 for the ticks
    pause = [(first, count) for first, count in runs if 60 <= first < 100]
    assert len(pause) == 1 and 12 <= pause[0][1] <= 15, runs
    # the kill: down DOWN_S and the new process's start-up, less the age limit, at least
    # (1.0 - 0.4) / 0.2 samples less one for the phase; ended by the new process's first y
    kill = [(first, count) for first, count in runs if first >= 100]
    assert len(kill) == 1 and kill[0][1] >= round((DOWN_S - MAX_AGE_S) / TS) - 1, runs
    # the NaN readings are fresh but bad: u held there too, the model untouched
    nan = [t for t in range(1, n) if not missed[t] and math.isnan(data.series('y').values[t])]
    assert nan
    assert all(u[t] == u[t - 1] for t in nan)
    # clean resumption: the loop settles again after each fault (the last quarter of each step)
    offsets = last_quarter_offsets(data)
    assert max(offsets) < 0.05, offsets
    check_no_alarm(data)
    assert '/u_applied_plant' in data  # the plant's own, beside the sampled one


def test_100_hz_with_jitter_y_only(running: Any) -> None:
    plant, run = running('--rate', '100', '--jitter', '0.004')
    data, _ = finish(plant, run)
    offsets = last_quarter_offsets(data)
    assert max(offsets) < 0.05, offsets
    check_no_alarm(data)
    assert '/u_applied_plant' not in data
    (final,) = [s for s in statuses(data, '/plant: lockstep') if s.message.startswith('finished')]
    values = {kv.key: kv.value for kv in final.values}
    assert values['missed_samples'] == '0', values
    assert int(values['samples']) == round(DURATION_S / TS)
    lat = latency_ms(data)
    p50, p99 = np.percentile(lat, [50, 99])
    print(f'sample instant -> u: p50 {p50:.1f} ms, p99 {p99:.1f} ms')
    assert p50 < 20.0  # measured 2-5 ms; loose for a loaded machine
    sig = sampled(data)
    assert not np.any(sig['missed'] > 0.5)
    assert np.max(sig['y_age_s']) < MAX_AGE_S
    # each sample's wall-clock instant (what bag plot draws it at), Ts apart
    assert np.median(np.diff(sig['wall_s'])) == pytest.approx(TS, rel=0.05)
    assert sig['wall_s'][0] == 0.0
    # without the plant's u_applied the sampler reports the u the stack sent: u_applied(t) =
    # u(t-1), or u_applied(t-1) (u held) where the controller's u(t-1) came after sample t, one
    # of the sampler's held samples (held_samples; seen once at load 10)
    u, ua = data.series('u').values, data.series('u_applied').values
    n = min(u.size, ua.size)
    applied, sent, before = ua[11:n], u[10 : n - 1], ua[10 : n - 1]
    other = applied != sent
    assert np.array_equal(applied[other], before[other])
    assert np.count_nonzero(other) <= int(values['held_samples']), values


DOCS = HERE.parent / 'docs'


def test_the_documented_plant_and_command_with_the_operators_setpoint(
    ros_domain_id: int, env: dict[str, str], tmp_path: Path
) -> None:
    """docs/outside-plant.md shows docs/examples/my_process.py as it is; that plant under the
    documented command and params file (no schedule, no duration): the operator sets the
    setpoint (the scenario's parameter, then the ``setpoint`` topic), the loop follows, Ctrl-C
    ends the run with exit code 0."""
    example = DOCS / 'examples' / 'my_process.py'
    assert f'```python\n{example.read_text()}```' in (DOCS / 'outside-plant.md').read_text()
    log = (tmp_path / 'my_process.log').open('wb')
    plant = subprocess.Popen([sys.executable, str(example)], env=env, stdout=log, stderr=log)
    command = [sys.executable, '-m', 'gpc_ros', 'run', str(DOCS / 'examples' / 'my_process.yaml')]
    command += ['--out', str(tmp_path / 'bag'), '--quiet', '--domain-id', env['ROS_DOMAIN_ID']]
    run = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        with observer(ros_domain_id) as obs:
            count = [0]

            def on_u(_msg: Float64) -> None:
                count[0] += 1

            obs.node.create_subscription(Float64, 'u', on_u, 10)
            wait_until(lambda: count[0] >= 26, 60.0, 'the start-up sequence (24 samples) to end')
            param = [sys.executable, '-m', 'gpc_ros', 'param', 'set', '/scenario', 'setpoint']
            subprocess.run([*param, '1.0'], env=env, check=True, capture_output=True, timeout=30)
            first = count[0]
            pub = obs.node.create_publisher(Float64, 'setpoint', 10)
            wait_until(lambda: pub.get_subscription_count() > 0, 10.0, "the scenario's reader")
            wait_until(lambda: count[0] >= first + 30, 60.0, 'step 1 to settle')
            pub.publish(Float64(data=2.0))
            second = count[0]
            wait_until(lambda: count[0] >= second + 30, 60.0, 'step 2 to settle')
            # the controller's manual mode, then back to automatic
            param = [sys.executable, '-m', 'gpc_ros', 'param', 'set', '/controller', 'manual.u']
            subprocess.run([*param, '0.7'], env=env, check=True, capture_output=True, timeout=30)
            third = count[0]
            wait_until(lambda: count[0] >= third + 10, 60.0, 'ten samples in manual')
            subprocess.run([*param, '.nan'], env=env, check=True, capture_output=True, timeout=30)
            fourth = count[0]
            wait_until(lambda: count[0] >= fourth + 40, 60.0, 'automatic to settle again')
        run.send_signal(signal.SIGINT)
        out, _ = run.communicate(timeout=RUN_TIMEOUT_S)
        assert run.returncode == 0, out
        assert 'stopped (Ctrl-C)' in out
    finally:
        if run.poll() is None:
            run.kill()
        plant.send_signal(signal.SIGINT)
        plant.wait(timeout=10)
    data = read_bag(tmp_path / 'bag')
    assert not np.any(sampled(data)['missed'] > 0.5)
    w = data.series('setpoint').values
    steps = [int(k) + 1 for k in np.flatnonzero(np.diff(w))]
    assert w[0] == 0.0 and [w[k] for k in steps] == [1.0, 2.0], steps
    offsets = last_quarter_offsets(data, [*steps, w.size])
    assert max(offsets) < 0.05, offsets
    # both changes are parameter events of the scenario node, in the bag
    events = [
        p.value.double_value
        for e in data.series('/parameter_events').values
        if e.node == '/scenario'
        for p in e.changed_parameters
        if p.name == 'setpoint'
    ]
    assert events == [1.0, 2.0]
    # manual: u held at 0.7 exactly (the start-up sequence uses 0.5) up to the return
    u, y = data.series('u').values, data.series('y').values
    manual = np.flatnonzero(u == 0.7)
    assert manual.size >= 8 and np.all(np.diff(manual) == 1), manual
    # automatic again, bumplessly: the first move answers the error as the law answered the
    # setpoint step (the same du per unit of error, measured 0.87 against 0.89), no jump of
    # its own; then y settles at w again
    back, step = int(manual[-1]) + 1, steps[1]
    gain_back = (u[back] - u[back - 1]) / (w[back] - y[back])
    gain_step = (u[step] - u[step - 1]) / (w[step] - y[step])
    assert gain_back == pytest.approx(gain_step, rel=0.25), (gain_back, gain_step)
    assert abs(y[-10:] - 2.0).max() < 0.05


def test_a_recorder_started_by_hand_records_every_topic(
    ros_domain_id: int, env: dict[str, str], tmp_path: Path
) -> None:
    """The recorder's default (no ``topics``): every topic of the graph as it appears, here
    an outside plant's ``y`` and ``u_applied`` and a ``u`` published later."""
    bag = tmp_path / 'by_hand'
    plant = Plant(env, tmp_path, '--rate', '20', '--u-applied')
    argv = [sys.executable, '-m', 'gpc_ros.nodes.recorder_node', '--ros-args']
    recorder = subprocess.Popen([*argv, '-p', f'bag_path:={bag}'], env=env)
    try:
        with observer(ros_domain_id) as obs:
            pub = obs.node.create_publisher(Float64, 'u', 10)
            wait_until(
                lambda: all(obs.node.count_subscribers(t) >= 1 for t in ('y', 'u_applied')),
                30.0,
                "the recorder's readers of y and u_applied",
            )
            # the plant reads u too: wait for a second reader, the recorder's
            wait_until(lambda: pub.get_subscription_count() >= 2, 30.0, "the recorder's u")
            for value in (1.0, 2.0, 3.0):
                pub.publish(Float64(data=value))
            wait_until(lambda: plant.u_count() >= 3, 10.0, 'the plant to get u')
    finally:
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=20)
        plant.stop()
    data = read_bag(bag)
    for topic in ('/y', '/u_applied', '/u', '/parameter_events'):
        assert topic in data, sorted(data.topics)
    assert data.series('y').values.size > 0
    assert list(data.series('u').values) == [1.0, 2.0, 3.0]


def test_realtime_scale_paces_a_simulated_plant(env: dict[str, str], tmp_path: Path) -> None:
    """``gpc-ros run --realtime-scale X``: the plant steps every Ts / X of wall time."""
    scenario = HERE / 'data' / 'process_a_gpc.yaml'  # Ts = 1 s
    command = [sys.executable, '-m', 'gpc_ros', 'run', str(scenario), '--realtime-scale', '20']
    command += ['--duration', '30', '--out', str(tmp_path / 'bag'), '--quiet']
    command += ['--domain-id', env['ROS_DOMAIN_ID']]
    done = subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False
    )
    assert done.returncode == 0, done.stdout + done.stderr
    data = read_bag(tmp_path / 'bag')
    period = np.diff(data.series('/clock').stamps_ns) / 1e9
    assert period.size >= 29  # 30 steps (the sample after the last one may not be in the bag)
    assert np.median(period) == pytest.approx(0.05, rel=0.1)
    snapshot = data.params['/plant']
    assert (snapshot['lockstep.mode'], snapshot['lockstep.realtime_scale']) == ('realtime', 20.0)


def run_beside(
    plant: subprocess.Popen[bytes], scenario: Path, scale: float, out: Path, env: dict[str, str]
) -> None:
    """``gpc-ros run SCENARIO --realtime-scale SCALE`` against an outside plant process
    already started; it must end with code 0. The plant gets SIGINT afterwards."""
    command = [sys.executable, '-m', 'gpc_ros', 'run', str(scenario), '--realtime-scale']
    command += [str(scale), '--out', str(out), '--quiet', '--domain-id', env['ROS_DOMAIN_ID']]
    try:
        done = subprocess.run(
            command, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False
        )
        assert done.returncode == 0, done.stdout + done.stderr
    finally:
        plant.send_signal(signal.SIGINT)
        plant.wait(timeout=10)


def test_a_simulated_plant_runs_as_an_outside_plant(env: dict[str, str], tmp_path: Path) -> None:
    """Process A (Ts = 1 s) behind the outside-plant contract (the outside-sim node, 10 times
    real time) under the self-tuning GPC scenario of the lock-step tests: every sample taken,
    none missed, and the IAE within 20 % of the lock-step run's (the issue's criterion;
    measured 13.3-14.4 against 14.2). It spread from 11.8 to 21.8 while the outside-sim node's
    free-running step raced the step each u starts (two plant steps in one sample whenever a u
    came a millisecond later than the one before)."""
    from gpc_ros.bag.report import run_metrics

    source = HERE / 'data' / 'process_a_gpc.yaml'
    lockstep_bag = tmp_path / 'lockstep'
    command = [sys.executable, '-m', 'gpc_ros', 'run', str(source), '--in-process', '--quiet']
    subprocess.run([*command, '--out', str(lockstep_bag)], env=env, check=True, timeout=60)
    doc = yaml.safe_load(source.read_text())
    doc['plant'] = {'ros__parameters': {'plant': 'external'}}
    outside = tmp_path / 'process_a_outside.yaml'
    outside.write_text(yaml.safe_dump(doc))
    argv = [sys.executable, '-m', 'gpc_ros.nodes.outside_sim_node', '--ros-args']
    argv += ['-p', 'plant:=A', '-p', 'realtime_scale:=10.0']
    plant = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run_beside(plant, outside, 10.0, tmp_path / 'outside', env)
    iae = {}
    for name in ('lockstep', 'outside'):
        rows, _ = run_metrics(read_bag(tmp_path / name), n_samples=200)
        iae[name] = sum(row.iae for row in rows)
    print(f'IAE lock step {iae["lockstep"]:.4g}, outside plant {iae["outside"]:.4g}')
    data = read_bag(tmp_path / 'outside')
    assert data.series('y').values.size >= 200  # every step (and maybe the sample after)
    assert not np.any(sampled(data)['missed'] > 0.5)
    assert iae['outside'] == pytest.approx(iae['lockstep'], rel=0.2), iae


def test_the_outside_sim_steps_once_per_u_that_comes_a_little_later_each_time(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """The outside-sim node (Process A, Ts = 1 s, twice real time: a period of 0.5 s) steps
    half a period after each u, and on its own only after a period without u. u's that come
    every 0.51 s (each a little later than a period after the one before) give one step, one
    y, each. Before the fix its own step came due a period after the last step, 10 ms before
    the step the next u started, and fired first: two steps and two y's per u (21 steps for
    11 u's). A u that the machine delays by more than half a period still gives one step of
    the plant's own, as it should (one more y: seen once in 3 runs at load 10), so the test
    separates one step per u from two, not from one and a bit."""
    n_u, period = 12, 0.5
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        ys: list[float] = []

        def on_y(msg: Float64) -> None:
            ys.append(msg.data)

        obs.node.create_subscription(Float64, 'y', on_y, 10)
        u_pub = obs.node.create_publisher(Float64, 'u', 10)
        argv = [sys.executable, '-m', 'gpc_ros.nodes.outside_sim_node', '--ros-args']
        group.start('outside', [*argv, '-p', 'plant:=A', '-p', 'realtime_scale:=2.0'])
        wait_until(lambda: u_pub.get_subscription_count() > 0 and len(ys) > 0, 30.0, 'the node')
        start = time.monotonic()
        first = 0
        for i in range(n_u):
            time.sleep(max(0.0, start + i * (period + 0.01) - time.monotonic()))
            u_pub.publish(Float64(data=1.0))
            if i == 0:  # count from after the first u's step (its own steps came before)
                time.sleep(0.75 * period)
                first = len(ys)
        time.sleep(0.75 * period)  # the last u's step, half a period after it, not the next
        stepped = len(ys) - first
    assert n_u - 1 <= stepped < 1.5 * (n_u - 1), stepped


TANK_DURATION_S = 480.0
"""60 samples of Ts = 8 s: 48 s of wall time at 10 times real time."""
TANK_SCALE = 10.0


def short_tank_scenario(path: Path) -> dict[str, Any]:
    """The demo scenario (params/demo_stirred_tank.yaml: stirred tank, self-tuning GPC,
    supervisor on) cut to 60 samples: the start-up sequence (25 samples), a setpoint step
    35 -> 40 at 240 s and an inlet flow step 53 -> 66 cm3/s at 360 s (the plant event).
    With C_c = 1 - 0.7 q^-1: the demo's C_c = 1 swings u between its limits (0 and 100) from
    the end of the start-up until its supervisor detunes it (from sample 63 on); the IAE of
    that swing over 60 samples is mostly its phase (sd 18 % of the mean over seeds 0-9 in lock
    step, against 7.7 % here)."""
    doc: dict[str, Any] = yaml.safe_load(
        (HERE.parent / 'params' / 'demo_stirred_tank.yaml').read_text()
    )
    doc['controller']['ros__parameters']['C_c'] = '1 - 0.7q^-1'
    doc['scenario']['ros__parameters'].update(
        duration_s=TANK_DURATION_S,
        setpoint_times_s=[0.0, 240.0],
        setpoint_values=[35.0, 40.0],
        events=['360.0 plant inlet_flow_cm3_s 66.0'],
    )
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return doc


def test_the_stirred_tank_as_an_outside_plant_takes_the_plant_events(
    env: dict[str, str], tmp_path: Path
) -> None:
    """The stirred tank behind the outside-plant contract (the outside-sim node, 10 times real
    time) under the demo's self-tuning GPC with the supervisor, against the same scenario in
    lock step: the scenario's inlet flow event reaches the outside-sim node (a parameter set,
    as on the plant node in lock step), every sample is taken, none missed, and the IAE is
    within 20 % of the lock-step run's (the issue's criterion; measured 518.2 against 518.2 in
    3 runs at load 7-9: the outside-sim rests until the first u, so both runs are the same
    realisation of the tank's noise)."""
    from gpc_ros.bag.report import run_metrics

    doc = short_tank_scenario(tmp_path / 'tank.yaml')
    command = [sys.executable, '-m', 'gpc_ros', 'run', str(tmp_path / 'tank.yaml'), '--quiet']
    subprocess.run(
        [*command, '--in-process', '--out', str(tmp_path / 'lockstep')],
        env=env, check=True, timeout=60,
    )  # fmt: skip
    plant_params = doc['plant']['ros__parameters']
    doc['plant'] = {'ros__parameters': {'plant': 'external'}}
    (tmp_path / 'outside.yaml').write_text(yaml.safe_dump(doc))
    sim_file = tmp_path / 'outside_plant.yaml'
    sim_file.write_text(yaml.safe_dump({'outside_plant': {'ros__parameters': plant_params}}))
    argv = [sys.executable, '-m', 'gpc_ros.nodes.outside_sim_node', '--ros-args']
    argv += ['--params-file', str(sim_file), '-p', f'realtime_scale:={TANK_SCALE}']
    log = (tmp_path / 'outside_plant.log').open('wb')
    plant = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    run_beside(plant, tmp_path / 'outside.yaml', TANK_SCALE, tmp_path / 'outside', env)
    n = round(TANK_DURATION_S / 8.0)
    data = read_bag(tmp_path / 'outside')
    # the plant event went to the outside-sim node and was accepted there
    flows = [
        (e.node, p.value.double_value)
        for e in data.series('/parameter_events').values
        for p in e.changed_parameters
        if p.name == 'inlet_flow_cm3_s'
    ]
    assert flows == [('/outside_plant', 66.0)], flows
    assert data.series('y').values.size >= n
    assert not np.any(sampled(data)['missed'] > 0.5)
    iae = {}
    for name in ('lockstep', 'outside'):
        rows, _ = run_metrics(read_bag(tmp_path / name), n_samples=n)
        iae[name] = sum(row.iae for row in rows)
    print(f'stirred tank IAE: lock step {iae["lockstep"]:.4g}, outside plant {iae["outside"]:.4g}')
    assert iae['outside'] == pytest.approx(iae['lockstep'], rel=0.2), iae


def test_a_plant_event_naming_a_parameter_the_outside_plant_lacks_is_rejected(
    env: dict[str, str], tmp_path: Path
) -> None:
    """An outside plant's parameters are its own: the stack cannot check a plant event's name
    before the run (a simulated plant's events are checked at load). The scenario node asks the
    plant node for the parameter when the event comes, and on no answer logs the event as
    rejected, naming the node and the parameter; the run goes on (the next event is applied,
    every sample taken) and ends with code 0."""
    doc = yaml.safe_load((HERE / 'data' / 'process_a_gpc.yaml').read_text())
    doc['plant'] = {'ros__parameters': {'plant': 'external'}}
    doc['scenario']['ros__parameters'].update(
        duration_s=40.0,
        setpoint_times_s=[0.0, 25.0],
        setpoint_values=[0.0, 1.0],
        events=['30.0 plant no_such_setting 2.0', '32.0 plant input_disturbance 0.1'],
    )
    (tmp_path / 'outside.yaml').write_text(yaml.safe_dump(doc))
    argv = [sys.executable, '-m', 'gpc_ros.nodes.outside_sim_node', '--ros-args']
    argv += ['-p', 'plant:=A', '-p', 'realtime_scale:=10.0']
    plant = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    work = tmp_path / 'work'  # gpc-ros run's node logs go under TMPDIR (gpc_ros_run_*)
    work.mkdir()
    run_beside(
        plant, tmp_path / 'outside.yaml', 10.0, tmp_path / 'bag', {**env, 'TMPDIR': str(work)}
    )
    (log,) = work.glob('gpc_ros_run_*/scenario.log')
    text = log.read_text()
    assert 'sample 30: plant {' in text and 'no_such_setting' in text, text
    assert 'rejected: /outside_plant has no parameter no_such_setting' in text, text
    data = read_bag(tmp_path / 'bag')
    changed = [
        (e.node, p.name, p.value.double_value)
        for e in data.series('/parameter_events').values
        for p in e.changed_parameters
        if e.node == '/outside_plant'
    ]
    assert changed == [('/outside_plant', 'input_disturbance', 0.1)], changed
    assert data.series('y').values.size >= 40
    assert not np.any(sampled(data)['missed'] > 0.5)

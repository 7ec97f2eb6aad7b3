# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The whole node stack over DDS: lock-step rate, real-time latency, time to the first sample.

Rows (each beside a baseline measured in the same run):

- lock-step samples/s of the stack (plant, estimator, controller, scenario, recorder; Process A
  under self-tuning GPC) as separate processes and in a single process, against the two-process
  echo loop of :mod:`gpc_ros.nodes.echo_demo` (goal >= 1000 samples/s and >= half the echo);
- real time at 10 Hz (``lockstep.mode realtime``): the delay from ``y(t)`` to ``u(t)`` seen by
  an observer process (the same two hops as plant -> controller -> plant; p50, p99, max) and
  the samples the plant missed (inputs held or dropped); goal p99 < 5 ms, none missed. The
  issue asks for 10 minutes: ``--realtime-s`` (or ``GPC_BENCH_REALTIME_S``), default 600;
- seconds from starting ``gpc-ros run`` to sample 0 on ``/clock`` (goal < 3 s), against the
  start of a bare ``python -c 'import rclpy'``.

Run alone: ``python benchmarks/bench_stack.py --realtime-s 20``.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# The demo: all six nodes (plant, estimator, controller, supervisor, scenario, recorder).
SCENARIO = ROOT / 'params' / 'demo_stirred_tank.yaml'
ECHO = 'gpc_ros.nodes.echo_demo'
LOCKSTEP_SAMPLES = 3000
REALTIME_HZ = 10.0

Row = dict[str, object]


def _realtime_seconds() -> float:
    return float(os.environ.get('GPC_BENCH_REALTIME_S', '600'))


def _echo_rate(samples: int) -> float:
    """Samples/s of the two-process echo loop (the plant's final report)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from gpc_ros import launcher

    lease = launcher.lease_domain('free')
    work = Path(tempfile.mkdtemp(prefix='gpc_bench_echo_'))
    env = launcher.ros_environment(lease.domain_id, work / 'roslog')
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR'):
        os.environ.setdefault(key, env[key])
    py = sys.executable
    procs = [
        launcher.NodeProcess('echo_controller', [py, '-m', ECHO, 'controller'], env, work),
        launcher.NodeProcess(
            'echo_plant',
            [
                py, '-m', ECHO, 'plant', '--ros-args', '-p', f'lockstep.max_samples:={samples}',
                '-p', 'lockstep.wait_for_nodes:=[echo_controller]',
            ],
            env,
            work,
        ),
    ]  # fmt: skip
    try:
        with launcher.ros_context(lease.domain_id):
            monitor = launcher.Monitor()
            executor = SingleThreadedExecutor()
            executor.add_node(monitor.node)
            spinner = launcher.Spinner(executor)
            deadline = time.monotonic() + 120.0
            while monitor.snapshot().finished is None and time.monotonic() < deadline:
                time.sleep(0.05)
            finished = monitor.snapshot().finished
            spinner.stop()
            monitor.node.destroy_node()
    finally:
        launcher.stop_processes(procs)
        lease.release()
    del rclpy
    if finished is None:
        msg = 'echo loop did not finish'
        raise RuntimeError(msg)
    return float(finished['samples_per_s'])


def _stack_run(
    *, single_process: bool, duration_s: float, realtime: bool = False, observe: Any = None
) -> dict[str, str]:
    """One run of the stack through the launcher; returns the plant's final report."""
    from gpc_ros import launcher
    from gpc_ros.stack import build_stack, load_params_file

    params = load_params_file(SCENARIO)
    params.setdefault('scenario', {})['duration_s'] = duration_s
    overrides: dict[str, dict[str, Any]] = {'scenario': {'duration_s': duration_s}}
    if realtime:
        ts = float(str(params['plant'].get('sample_time_s', 1.0)))
        overrides['plant'] = {'lockstep.realtime_scale': ts * REALTIME_HZ}
    stack = build_stack(params)
    work = Path(tempfile.mkdtemp(prefix='gpc_bench_stack_'))
    plan = launcher.make_plan(
        stack, scenario_file=SCENARIO, bag_path=work / 'bag', overrides=overrides,
        realtime=realtime,
    )  # fmt: skip
    lease = launcher.lease_domain('free')
    try:
        result = launcher.run_stack(
            plan,
            domain_id=lease.domain_id,
            work_dir=work,
            single_process=single_process,
            observe=observe,
        )
    finally:
        lease.release()
    if not result.ok or result.finished is None:
        msg = f'stack run failed: {result.failures}'
        raise RuntimeError(msg)
    return result.finished


class _Latency:
    """Observer callbacks: receive times of y(t) and u(t) (Float64 streams, FIFO)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.y: list[float] = []
        self.u: list[float] = []

    def attach(self, node: Any) -> None:
        from std_msgs.msg import Float64

        from gpc_ros.nodes.lockstep import lockstep_qos

        node.create_subscription(Float64, 'y', self._stamp(self.y), lockstep_qos())
        node.create_subscription(Float64, 'u', self._stamp(self.u), lockstep_qos())

    def _stamp(self, into: list[float]) -> Any:
        def receive(_msg: Any) -> None:
            with self.lock:
                into.append(time.perf_counter())

        return receive

    def delays_ms(self) -> list[float]:
        with self.lock:
            n = min(len(self.y), len(self.u))
            return sorted(1e3 * (self.u[i] - self.y[i]) for i in range(n))


def _percentile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return float('nan')
    index = min(len(sorted_values) - 1, round(q * (len(sorted_values) - 1)))
    return sorted_values[index]


def _first_sample_s(repeats: int = 3) -> tuple[float, float]:
    """Median seconds to sample 0 of ``gpc-ros run`` and of a bare ``import rclpy``."""
    ours, bare = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix='gpc_bench_first_') as tmp:
            env = dict(os.environ, ROS_LOG_DIR=tmp)
            env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
            code = 'import sys; from gpc_ros.cli import main; sys.exit(main())'
            args = ['run', str(SCENARIO), '--quiet', '--duration', '160']
            args += ['--out', str(Path(tmp) / 'bag')]
            done = subprocess.run(
                [sys.executable, '-c', code, *args],
                env=env,
                capture_output=True,
                text=True,
                timeout=120,
                check=False,
            )
            match = re.search(r'first sample after ([0-9.]+) s', done.stdout)
            if done.returncode != 0 or match is None:
                msg = f'gpc-ros run failed: {done.stdout}\n{done.stderr}'
                raise RuntimeError(msg)
            ours.append(float(match.group(1)))
            start = time.perf_counter()
            subprocess.run([sys.executable, '-c', 'import rclpy'], env=env, check=True)
            bare.append(time.perf_counter() - start)
    return statistics.median(ours), statistics.median(bare)


def run(realtime_s: float | None = None) -> list[Row]:
    """The rows of this suite (see the module docstring)."""
    rows: list[Row] = []
    echo = _echo_rate(LOCKSTEP_SAMPLES)
    from gpc_ros.stack import build_stack, load_params_file

    ts = build_stack(load_params_file(SCENARIO)).sample_time_s
    duration = LOCKSTEP_SAMPLES * ts
    for single, label in ((False, 'separate processes'), (True, 'single process')):
        finished = _stack_run(single_process=single, duration_s=duration)
        rate = float(finished['samples_per_s'])
        rows.append({
            'name': f'stack lock-step, {label} ({LOCKSTEP_SAMPLES} samples)',
            'value': rate, 'unit': 'samples/s', 'baseline': echo,
            'baseline_name': 'two-process echo loop, same run',
            'goal': '>= 1000 samples/s and >= 0.5 x echo',
            'detail': {'timeouts': finished.get('timeouts'), 'echo_samples_per_s': echo},
        })  # fmt: skip
    seconds = _realtime_seconds() if realtime_s is None else realtime_s
    latency = _Latency()
    finished = _stack_run(
        single_process=False,
        duration_s=seconds * REALTIME_HZ * ts,  # samples of Ts run at 10 per second
        realtime=True,
        observe=latency.attach,
    )
    delays = latency.delays_ms()
    missed = int(finished.get('held_inputs', '0')) + int(finished.get('dropped_inputs', '0'))
    for q, name in ((0.5, 'p50'), (0.99, 'p99'), (1.0, 'max')):
        rows.append({
            'name': f'real time 10 Hz, y -> u delay {name} ({seconds:.0f} s)',
            'value': _percentile(delays, q), 'unit': 'ms', 'baseline': 5.0,
            'baseline_name': 'goal p99', 'goal': 'p99 < 5 ms',
            'detail': {'samples': len(delays)},
        })  # fmt: skip
    rows.append({
        'name': f'real time 10 Hz, missed samples ({seconds:.0f} s)', 'value': float(missed),
        'unit': 'samples', 'baseline': 0.0, 'baseline_name': 'none', 'goal': '0',
        'detail': {'samples': finished.get('samples'), 'timeouts': finished.get('timeouts')},
    })  # fmt: skip
    first, bare = _first_sample_s()
    rows.append({
        'name': 'gpc-ros run to first sample', 'value': first, 'unit': 's', 'baseline': bare,
        'baseline_name': "python -c 'import rclpy'", 'goal': '< 3 s',
    })  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--realtime-s', type=float, default=_realtime_seconds())
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    for row in run(args.realtime_s):
        print(f'{row["name"]:58} {float(str(row["value"])):10.4g} {row["unit"]}  '
              f'(baseline {float(str(row["baseline"])):.4g}: {row["baseline_name"]}; '
              f'goal {row["goal"]})')  # fmt: skip
    return 0


if __name__ == '__main__':
    sys.exit(main())

# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The whole node stack over DDS: lock-step rate, real-time latency, time to the first sample.

Rows (each beside a baseline measured in the same run):

- lock-step samples/s of the stack (the demo: plant, estimator, controller, supervisor,
  scenario, recorder) as separate processes, in a single process and as separate processes with
  :data:`PROPOSED_HANDSHAKE`, against the two-process echo loop of
  :mod:`gpc_ros.nodes.echo_demo` (goal >= 1000 samples/s and >= half the echo); ``--cpu``
  measures the CPU milliseconds per sample of each node process instead (why the goal is out of
  reach on 2 cores); beside them the message floor of the stack's topic graph and of the
  issue's own topic set (:mod:`benchmarks.graph_floor`: the same messages, readers, QoS and
  processes with no computation), the most any implementation of those graphs gets here;
- real time at 10 Hz (``lockstep.mode realtime``): the delay from ``y(t)`` to ``u(t)`` seen by
  an observer process (the same two hops as plant -> controller -> plant; p50, p99, max), the
  samples the plant missed (stepped without u(t), holding the last u) and, apart, the samples
  whose acknowledgement (supervisor, estimator, scenario) came after the step; goal p99 < 5 ms,
  none missed. The issue asks for 10 minutes: ``--realtime-s`` (or ``GPC_BENCH_REALTIME_S``),
  default 600;
- seconds from starting ``gpc-ros run`` to sample 0 on ``/clock`` (goal < 3 s), against the
  start of a bare ``python -c 'import rclpy'``;
- an outside plant at 10 Hz (``plant: external``, docs/outside-plant.md; the plain-rclpy
  first-order plus dead time plant of test/outside_plant.py publishing ``y`` at 100 Hz): the
  delay from the sample instant (``/clock``) to ``u(t)`` seen by an observer (p50, p99, max;
  the stack's own part, which the goal p99 < 5 ms is for), from the arrival of the ``y`` each
  sample used to ``u(t)`` (p50, p99: that plus the age of the ``y``, which a plant publishing
  at 100 Hz makes up to 10 ms whatever the stack does), the age of the newest ``y`` at the
  sample instants (p50, p99) and the missed samples (goal none); as long as the real-time
  part (``--realtime-s``, default 600 s: ``make bench`` runs both 10-minute rows; ``make
  bench-realtime`` runs only them).

Run alone: ``python benchmarks/bench_stack.py --realtime-s 20`` (``--only`` ``lockstep``,
``realtime``, ``first`` or ``outside``, repeatable; ``--verbose`` prints the details, such as
which samples were missed; ``--profile DIR`` writes a cProfile of every node process;
``--cpu``). The ROS domain is ``ROS_DOMAIN_ID`` when set, else a free one.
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


PROFILE_ENV = 'GPC_BENCH_PROFILE_DIR'
"""Set by ``--profile``/``--cpu``: every Python process started below writes its CPU time (and,
with ``GPC_BENCH_PROFILE=1``, a cProfile) to this directory at exit (a ``sitecustomize`` put
first on ``PYTHONPATH``; the node files are not touched)."""

_SITECUSTOMIZE = """
import atexit, os, sys
_dir = os.environ.get('GPC_BENCH_PROFILE_DIR')
if _dir:
    _prof = None
    if os.environ.get('GPC_BENCH_PROFILE') == '1':
        import cProfile
        _prof = cProfile.Profile()
        _prof.enable()

    def _gpc_bench_dump():
        name = os.path.basename(sys.argv[0] if sys.argv and sys.argv[0] else 'python')
        name = name.removesuffix('.py') + '-' + str(os.getpid())
        if _prof is not None:
            _prof.disable()
            _prof.dump_stats(os.path.join(_dir, name + '.prof'))
        t = os.times()
        with open(os.path.join(_dir, name + '.cpu'), 'w') as f:
            f.write(f'{t.user + t.system}\\n')

    atexit.register(_gpc_bench_dump)
"""


def _profile_into(directory: Path, *, cprofile: bool) -> None:
    """Make every Python process started from now on report into ``directory``."""
    site = directory / 'site'
    site.mkdir(parents=True, exist_ok=True)
    (site / 'sitecustomize.py').write_text(_SITECUSTOMIZE)
    os.environ['PYTHONPATH'] = os.pathsep.join(
        p for p in (str(site), os.environ.get('PYTHONPATH', '')) if p
    )
    os.environ[PROFILE_ENV] = str(directory)
    os.environ['GPC_BENCH_PROFILE'] = '1' if cprofile else '0'


def _cpu_seconds(directory: Path) -> dict[str, float]:
    """CPU seconds per process name (``<module>-<pid>.cpu`` files) in ``directory``."""
    out: dict[str, float] = {}
    for path in directory.glob('*.cpu'):
        name = path.stem.rsplit('-', 1)[0]
        out[name] = out.get(name, 0.0) + float(path.read_text())
    return out


def cpu_per_sample(short: int = 500, long: int = LOCKSTEP_SAMPLES) -> dict[str, float]:
    """CPU ms per lock-step sample of each node process (separate processes): the difference
    of two runs of ``short`` and ``long`` samples, so start-up costs cancel out."""
    from gpc_ros.scenario.params_files import load_params_file
    from gpc_ros.scenario.stack import build_stack

    ts = build_stack(load_params_file(SCENARIO)).sample_time_s
    base = Path(tempfile.mkdtemp(prefix='gpc_bench_cpu_'))
    runs: list[tuple[dict[str, float], float]] = []
    for n in (short, long):
        directory = base / str(n)
        directory.mkdir()
        os.environ[PROFILE_ENV] = str(directory)
        finished = _stack_run(single_process=False, duration_s=n * ts)
        runs.append((_cpu_seconds(directory), float(finished['samples_per_s'])))
    (a, rate_a), (b, rate_b) = runs
    per = {name: 1e3 * (b[name] - a.get(name, 0.0)) / (long - short) for name in b}
    per['total'] = sum(per.values())
    per['samples_per_s_short'], per['samples_per_s_long'] = rate_a, rate_b
    return per


def _echo_rate(samples: int) -> float:
    """Samples/s of the two-process echo loop (the plant's final report)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from gpc_ros.nodes import launch_env, processes

    lease = launch_env.lease_domain(None)  # ROS_DOMAIN_ID when set, else a free one
    work = Path(tempfile.mkdtemp(prefix='gpc_bench_echo_'))
    env = launch_env.ros_environment(lease.domain_id, work / 'roslog')
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR'):
        os.environ.setdefault(key, env[key])
    py = sys.executable
    procs = [
        processes.NodeProcess('echo_controller', [py, '-m', ECHO, 'controller'], env, work),
        processes.NodeProcess(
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
        with processes.ros_context(lease.domain_id):
            monitor = processes.Monitor()
            executor = SingleThreadedExecutor()
            executor.add_node(monitor.node)
            spinner = processes.Spinner(executor)
            deadline = time.monotonic() + 120.0
            while monitor.snapshot().finished is None and time.monotonic() < deadline:
                time.sleep(0.05)
            finished = monitor.snapshot().finished
            spinner.stop()
            monitor.node.destroy_node()
    finally:
        processes.stop_processes(procs)
        lease.release()
    del rclpy
    if finished is None:
        msg = 'echo loop did not finish'
        raise RuntimeError(msg)
    return float(finished['samples_per_s'])


PROPOSED_HANDSHAKE: dict[str, dict[str, Any]] = {
    # Sample 0 still waits until the estimator and the supervisor are ready (their ack
    # writers exist): a node not ready at sample 0 would skip it.
    'plant': {
        'lockstep.ack_topics': ['scenario/done'],
        'lockstep.wait_for_publishers': ['estimator/done', 'supervisor/done'],
    },
    'controller': {'timing.previous_acks': ['supervisor/done']},
}
"""The shorter lock-step chain (tested in test/test_ros_lockstep.py to equal the in-process run):
u(t) waits for the supervisor's ack of t-1, so the supervisor runs beside the plant's step and
the estimator of the next sample; the plant waits only for u(t) (which implies model(t)) and
the scenario's ack."""


def _stack_run(
    *,
    single_process: bool,
    duration_s: float,
    realtime: bool = False,
    observe: Any = None,
    extra: dict[str, dict[str, Any]] | None = None,
) -> dict[str, str]:
    """One run of the stack through the launcher; returns the plant's final report."""
    from gpc_ros.nodes import launch_env, launcher, run_plan
    from gpc_ros.scenario.params_files import load_params_file
    from gpc_ros.scenario.stack import build_stack

    params = load_params_file(SCENARIO)
    params.setdefault('scenario', {})['duration_s'] = duration_s
    overrides: dict[str, dict[str, Any]] = {'scenario': {'duration_s': duration_s}}
    for node, values in (extra or {}).items():
        overrides.setdefault(node, {}).update(values)
    if realtime:
        ts = float(str(params['plant'].get('sample_time_s', 1.0)))
        overrides['plant'] = {'lockstep.realtime_scale': ts * REALTIME_HZ}
    stack = build_stack(params)
    work = Path(tempfile.mkdtemp(prefix='gpc_bench_stack_'))
    plan = run_plan.make_plan(
        stack, scenario_file=SCENARIO, bag_path=work / 'bag', overrides=overrides,
        realtime=realtime,
    )  # fmt: skip
    lease = launch_env.lease_domain(None)  # ROS_DOMAIN_ID when set, else a free one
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
    """Observer callbacks: receive times of y(t) and u(t) (Float64 streams, FIFO) and the
    WARN statuses on ``/diagnostics`` (which samples were missed, which inputs were late)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.y: list[float] = []
        self.u: list[float] = []
        self.warnings: list[str] = []

    def attach(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]
        from std_msgs.msg import Float64

        from gpc_ros.nodes.qos import diagnostics_qos, lockstep_qos

        node.create_subscription(Float64, 'y', self._stamp(self.y), lockstep_qos())
        node.create_subscription(Float64, 'u', self._stamp(self.u), lockstep_qos())
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, diagnostics_qos())

    def _stamp(self, into: list[float]) -> Any:
        def receive(_msg: Any) -> None:
            with self.lock:
                into.append(time.perf_counter())

        return receive

    def _diag(self, msg: Any) -> None:
        with self.lock:
            self.warnings.extend(
                f'{s.name}: {s.message}' for s in msg.status if s.level == b'\x01'
            )

    def delays_ms(self) -> list[float]:
        with self.lock:
            n = min(len(self.y), len(self.u))
            return sorted(1e3 * (self.u[i] - self.y[i]) for i in range(n))


def _percentile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return float('nan')
    index = min(len(sorted_values) - 1, round(q * (len(sorted_values) - 1)))
    return sorted_values[index]


GOAL_5_MS: Row = {'baseline': 5.0, 'baseline_name': 'goal p99', 'goal': 'p99 < 5 ms'}
"""The latency rows' baseline: issue 16's goal."""

PLANT_PERIOD: Row = {'baseline': 10.0, 'baseline_name': "the plant's period (100 Hz)", 'goal': '-'}
"""The outside plant's own period as the baseline of its y-arrival and y-age rows."""


def _percentile_rows(
    what: str, seconds: float, values: list[float], names: tuple[str, ...], baseline: Row
) -> list[Row]:
    """One row per percentile (``p50``, ``p99``, ``max``) of sorted ``values`` in ms, named
    ``'<what> <percentile> (<seconds> s)'``."""
    q = {'p50': 0.5, 'p99': 0.99, 'max': 1.0}
    return [
        {
            'name': f'{what} {name} ({seconds:.0f} s)',
            'value': _percentile(values, q[name]),
            'unit': 'ms',
            **baseline,
            'detail': {'samples': len(values)},
        }
        for name in names
    ]


def _first_sample_s(repeats: int = 3) -> tuple[float, float]:
    """Median seconds to sample 0 of ``gpc-ros run`` and of a bare ``import rclpy``."""
    ours, bare = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix='gpc_bench_first_') as tmp:
            env = dict(os.environ, ROS_LOG_DIR=tmp)
            env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
            code = 'import sys; from gpc_ros.cli.main import main; sys.exit(main())'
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


PARTS = ('lockstep', 'realtime', 'first', 'outside')


def run(realtime_s: float | None = None, only: tuple[str, ...] = PARTS) -> list[Row]:
    """The rows of this suite (see the module docstring); ``only`` picks parts of it."""
    rows: list[Row] = []
    from gpc_ros.scenario.params_files import load_params_file
    from gpc_ros.scenario.stack import build_stack

    ts = build_stack(load_params_file(SCENARIO)).sample_time_s
    if 'lockstep' in only:
        echo = _echo_rate(LOCKSTEP_SAMPLES)
        duration = LOCKSTEP_SAMPLES * ts
        variants = (
            (False, 'separate processes', None),
            (True, 'single process', None),
            (False, 'separate, proposed handshake', PROPOSED_HANDSHAKE),
        )
        for single, label, extra in variants:
            finished = _stack_run(single_process=single, duration_s=duration, extra=extra)
            rate = float(finished['samples_per_s'])
            rows.append({
                'name': f'stack lock-step, {label} ({LOCKSTEP_SAMPLES} samples)',
                'value': rate, 'unit': 'samples/s', 'baseline': echo,
                'baseline_name': 'two-process echo loop, same run',
                'goal': '>= 1000 samples/s and >= 0.5 x echo',
                'detail': {'timeouts': finished.get('timeouts'), 'echo_samples_per_s': echo},
            })  # fmt: skip
        rows.extend(_floor_rows(echo))
    if 'realtime' in only:
        rows.extend(_realtime_rows(_realtime_seconds() if realtime_s is None else realtime_s, ts))
    if 'outside' in only:
        rows.extend(_outside_rows(_realtime_seconds() if realtime_s is None else realtime_s))
    if 'first' in only:
        first, bare = _first_sample_s()
        rows.append({
            'name': 'gpc-ros run to first sample', 'value': first, 'unit': 's',
            'baseline': bare, 'baseline_name': "python -c 'import rclpy'", 'goal': '< 3 s',
        })  # fmt: skip
    return rows


def _floor_rows(echo: float) -> list[Row]:
    """The message floor (:mod:`benchmarks.graph_floor`) of the stack's topic graph and of the
    issue's own topic set: the lock-step rate of those graphs with no computation, an upper
    bound for the stack on this machine."""
    from benchmarks.graph_floor import measure

    rows: list[Row] = []
    for graph, what in (('stack', "the stack's topics"), ('issue', "the issue's topics")):
        for single in (False, True):
            rate = measure(graph, single_process=single, samples=LOCKSTEP_SAMPLES)
            label = 'single process' if single else 'separate processes'
            rows.append({
                'name': f'message floor, {what}, {label}',
                'value': rate, 'unit': 'samples/s', 'baseline': echo,
                'baseline_name': 'two-process echo loop, same run',
                'goal': '- (bound: >= 1000 and >= 0.5 x echo reachable only below it)',
            })  # fmt: skip
    return rows


def _realtime_rows(seconds: float, ts: float) -> list[Row]:
    latency = _Latency()
    finished = _stack_run(
        single_process=False,
        duration_s=seconds * REALTIME_HZ * ts,  # samples of Ts run at 10 per second
        realtime=True,
        observe=latency.attach,
    )
    delays = latency.delays_ms()
    # A missed sample: the plant stepped without u(t) and held the last u. Late acknowledgements
    # (u on time, a supervisor's ack after the step: its retune lands a sample late) are a row
    # of their own.
    missed = int(finished.get('held_samples', '0'))
    late_acks = int(finished.get('late_acks', '0'))
    rows: list[Row] = []
    what = 'real time 10 Hz, y -> u delay'
    rows += _percentile_rows(what, seconds, delays, ('p50', 'p99', 'max'), GOAL_5_MS)
    with latency.lock:
        warnings = list(latency.warnings)
    rows.append({
        'name': f'real time 10 Hz, missed samples ({seconds:.0f} s)', 'value': float(missed),
        'unit': 'samples', 'baseline': 0.0, 'baseline_name': 'none', 'goal': '0',
        'detail': {
            'samples': finished.get('samples'), 'timeouts': finished.get('timeouts'),
            'held_inputs': finished.get('held_inputs'),
            'dropped_inputs': finished.get('dropped_inputs'),
            'warnings': warnings[:50], 'n_warnings': len(warnings),
        },
    })  # fmt: skip
    rows.append({
        'name': f'real time 10 Hz, late acknowledgements ({seconds:.0f} s)',
        'value': float(late_acks), 'unit': 'samples', 'baseline': 0.0, 'baseline_name': 'none',
        'goal': '-',
    })  # fmt: skip
    return rows


OUTSIDE_PLANT = ROOT / 'test' / 'outside_plant.py'
OUTSIDE_SCENARIO = ROOT / 'docs' / 'examples' / 'my_process.yaml'


class _SampleLatency(_Latency):
    """The outside plant's: receive times of ``/clock`` (the sample instants) and ``u``, and
    the age of each sample's ``y`` (``plant/signals``)."""

    def __init__(self) -> None:
        super().__init__()
        self.ages: list[float] = []

    def arrival_delays_ms(self, age_limit_s: float) -> list[float]:
        """Per sample with a fresh ``y``: from that ``y``'s arrival at the sampler to ``u(t)``
        at the observer, ms (the age of ``y`` at the sample instant plus the sample -> u
        delay; the streams are per sample, FIFO, so position i is sample i)."""
        with self.lock:
            n = min(len(self.y), len(self.u), len(self.ages))
            return sorted(
                1e3 * (self.ages[i] + self.u[i] - self.y[i])
                for i in range(n)
                if self.ages[i] <= age_limit_s
            )

    def attach(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64, Float64MultiArray

        from gpc_ros.nodes.messages import array_parts
        from gpc_ros.nodes.qos import diagnostics_qos, lockstep_qos

        def signals(msg: Any) -> None:
            with self.lock:
                self.ages.extend(array_parts(msg).get('y_age_s', []))

        node.create_subscription(Clock, '/clock', self._stamp(self.y), lockstep_qos())
        node.create_subscription(Float64, 'u', self._stamp(self.u), lockstep_qos())
        node.create_subscription(Float64MultiArray, 'plant/signals', signals, lockstep_qos())
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, diagnostics_qos())


def _outside_rows(seconds: float) -> list[Row]:
    """An outside plant under ``gpc-ros run``'s launcher at Ts = 0.1 s for ``seconds``."""
    import yaml

    from gpc_ros.nodes import launch_env, launcher, run_plan
    from gpc_ros.scenario.params_files import load_params_file
    from gpc_ros.scenario.stack import build_stack

    doc = yaml.safe_load(OUTSIDE_SCENARIO.read_text())
    doc['/**']['ros__parameters']['sample_time_s'] = 1.0 / REALTIME_HZ
    doc['scenario'] = {'ros__parameters': {'duration_s': float(seconds), 'setpoint': 1.0}}
    work = Path(tempfile.mkdtemp(prefix='gpc_bench_outside_'))
    scenario = work / 'outside_10hz.yaml'
    scenario.write_text(yaml.safe_dump(doc))
    stack = build_stack(load_params_file(scenario))
    plan = run_plan.make_plan(stack, scenario_file=scenario, bag_path=work / 'bag')
    latency = _SampleLatency()
    lease = launch_env.lease_domain(None)
    env = launch_env.ros_environment(lease.domain_id, work / 'plant_log')
    plant = subprocess.Popen(
        [sys.executable, str(OUTSIDE_PLANT), '--rate', '100', '--tau', '2.0', '--gain', '1.5'],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        result = launcher.run_stack(
            plan, domain_id=lease.domain_id, work_dir=work, observe=latency.attach
        )
    finally:
        plant.terminate()
        plant.wait(timeout=10)
        lease.release()
    if not result.ok or result.finished is None:
        msg = f'outside-plant run failed: {result.failures}'
        raise RuntimeError(msg)
    finished = result.finished
    delays = latency.delays_ms()
    arrivals = latency.arrival_delays_ms(1.5 / REALTIME_HZ)  # the sampler's default age limit
    with latency.lock:
        ages = sorted(1e3 * a for a in latency.ages)
        warnings = list(latency.warnings)
    rows: list[Row] = []
    head, pairs = 'outside plant 10 Hz,', ('p50', 'p99')
    rows += _percentile_rows(
        f'{head} sample -> u delay', seconds, delays, (*pairs, 'max'), GOAL_5_MS
    )
    rows += _percentile_rows(f'{head} y arrival -> u', seconds, arrivals, pairs, PLANT_PERIOD)
    rows += _percentile_rows(f'{head} age of y at the sample', seconds, ages, pairs, PLANT_PERIOD)
    rows.append({
        'name': f'outside plant 10 Hz, missed samples ({seconds:.0f} s)',
        'value': float(finished.get('missed_samples', 'nan')), 'unit': 'samples',
        'baseline': 0.0, 'baseline_name': 'none', 'goal': '0',
        'detail': {
            'samples': finished.get('samples'), 'missed_runs': finished.get('missed_runs'),
            'held_samples': finished.get('held_samples'),
            'warnings': warnings[:50], 'n_warnings': len(warnings),
        },
    })  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--realtime-s', type=float, default=_realtime_seconds())
    parser.add_argument(
        '--only', action='append', choices=PARTS, help='run only this part (repeatable)'
    )
    parser.add_argument('--verbose', action='store_true', help='print the details of each row')
    parser.add_argument(
        '--profile',
        type=Path,
        metavar='DIR',
        help='write a cProfile and the CPU time of every node process into DIR',
    )
    parser.add_argument(
        '--cpu',
        action='store_true',
        help='only measure the CPU ms per lock-step sample of each node process and exit',
    )
    args = parser.parse_args()
    if not args.realtime_s > 0:
        parser.error(f'--realtime-s: must be positive, got {args.realtime_s!r}')
    sys.path.insert(0, str(ROOT))
    if args.cpu:
        _profile_into(Path(tempfile.mkdtemp(prefix='gpc_bench_cpu_')), cprofile=False)
        for name, value in sorted(cpu_per_sample().items()):
            print(f'{name:28} {value:10.3f}')
        return 0
    if args.profile is not None:
        args.profile.mkdir(parents=True, exist_ok=True)
        _profile_into(args.profile.resolve(), cprofile=True)
    for row in run(args.realtime_s, tuple(args.only or PARTS)):
        print(f'{row["name"]:58} {float(str(row["value"])):10.4g} {row["unit"]}  '
              f'(baseline {float(str(row["baseline"])):.4g}: {row["baseline_name"]}; '
              f'goal {row["goal"]})')  # fmt: skip
        if args.verbose and row.get('detail'):
            print(f'    {row["detail"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

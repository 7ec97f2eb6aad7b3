# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Bags: ``bag report`` + ``bag plot`` on a million messages, and the recorder's lossless rate.

Rows (each beside a baseline measured in the same run):

- ``gpc-ros bag report`` and ``gpc-ros bag plot`` (every figure) of a bag of 1,000,000
  messages (goal: under 10 s together), against a plain rosbags read of the same bag
  (``AnyReader``, every message deserialised). The bag is written synthetically with
  :func:`gpc_ros.bag.write.write_record`, the same rosbags MCAP writer the recorder uses: a
  83,334-sample closed loop with setpoint steps, estimates and decisions, the 12 per-sample
  topics the in-process record has (the stack's less its diagnostics). ``report`` alone is
  a row of its own.
- The recorder's sustained rate without loss: a publisher process sends numbered Float64
  messages at a fixed rate for a few seconds to a recorder process; the highest rate of
  :data:`RATES_HZ` at which the closed bag holds every message (goal >= 5,000 messages/s),
  against the same publisher and a plain rclpy subscriber process that only counts
  (``raw=True`` and the events executor, like the recorder).

Run alone: ``python benchmarks/bench_bag.py`` (``--skip-recorder``, ``--skip-report``,
``--repeats N``); or in ``make bench``: ``python benchmarks/run.py --only bench_bag``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

N_MESSAGES = 1_000_000
RATES_HZ = (5_000, 10_000, 20_000)
PUBLISH_S = 3.0
TOPIC = '/bench/counter'

Row = dict[str, object]


# -- the million-message bag ----------------------------------------------------------------
def synthetic_record(n_messages: int = N_MESSAGES) -> Any:
    """A closed-loop-looking :class:`~gpc_ros.sim.simulator.Record` whose bag has ``n_messages``.

    First-order plant ``y(t+1) = 0.9 y(t) + 0.1 u(t) + noise`` under a PI-like law, a
    setpoint step every 500 samples, estimates ``(a1, b0, b1)`` drifting slowly, a decision
    every 1000 samples: 12 messages per sample (clock, y, u_applied, plant/signals, setpoint,
    model, prediction_error, u, 4 acks), plus the sparse decisions, 5 snapshots, the run info.
    """
    from gpc_ros.sim.simulator import Record

    per_sample = 12
    n = math.ceil(n_messages / per_sample)
    rng = np.random.default_rng(0)
    w = np.where((np.arange(n) // 500) % 2 == 1, 1.0, 0.0)
    y = np.zeros(n)
    u = np.zeros(n)
    integral = 0.0
    for t in range(n):
        e = w[t] - y[t]
        integral += e
        u[t] = 2.0 * e + 0.2 * integral
        if t + 1 < n:
            y[t + 1] = 0.9 * y[t] + 0.1 * u[t] + 0.01 * rng.normal()
    record = Record(sample_time_s=1.0, w=w, y=y, u=u, u_applied=u.copy())
    drift = (1e-4 * np.arange(n)).tolist()
    record.theta = [
        ((1.0, -0.9 + 1e-3 * math.sin(d)), (0.1, 0.05 + 1e-3 * math.cos(d))) for d in drift
    ]
    record.accepted = [True] * n
    record.prediction_error = list(0.01 * rng.normal(size=n))
    record.signals = {'disturbance': list(0.01 * rng.normal(size=n))}
    record.tuning = [{'sample': t, 'lam': 0.1 * (t // 1000)} for t in range(1000, n, 1000)]
    return record


def write_bag(path: Path, n_messages: int = N_MESSAGES) -> tuple[Path, int]:
    """Write the synthetic bag; returns it and its message count."""
    from gpc_ros.bag.write import write_record
    from gpc_ros.core.contracts import PlantSample

    record = synthetic_record(n_messages)
    params = {
        node: {'sample_time_s': 1.0}
        for node in ('plant', 'estimator', 'controller', 'supervisor', 'scenario')
    }
    params['scenario'].update({'duration_s': float(record.y.size)})
    initial = PlantSample(y=0.0, u_applied=0.0, signals={'disturbance': 0.0})
    topics = [
        '/clock', 'y', 'u_applied', 'plant/signals', 'setpoint', 'model', 'prediction_error',
        'u', 'supervisor/decision', 'controller/done', 'estimator/done', 'supervisor/done',
        'scenario/done',
    ]  # fmt: skip
    write_record(record, path, params=params, initial=initial, topics=topics)
    return path, _message_count(path)


def _message_count(bag: Path) -> int:
    import yaml

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    return int(meta['rosbag2_bagfile_information']['message_count'])


def rosbags_read(bag: Path) -> int:
    """The baseline: read and deserialise every message with rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    count = 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    return count


def cli(*args: str) -> None:
    """``gpc-ros ARGS`` in this process, output swallowed; a non-zero exit raises."""
    from gpc_ros.cli.main import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = main(list(args))
    if code != 0:
        msg = f'gpc-ros {" ".join(args)}: exit code {code}'
        raise RuntimeError(msg)


def _median_s(fn: Callable[[], object], repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def plot_available() -> bool:
    """Hook: ``bag plot`` (helper A2's :mod:`gpc_ros.bag.plot`) is timed when it exists."""
    try:
        import gpc_ros.bag.plot  # noqa: F401
    except ImportError:
        return False
    return True


def report_rows(repeats: int = 3) -> list[Row]:
    work = Path(tempfile.mkdtemp(prefix='gpc_bench_bag_'))
    try:
        started = time.perf_counter()
        bag, count = write_bag(work / 'million')
        written_s = time.perf_counter() - started
        print(f'  wrote {count} messages in {written_s:.1f} s', file=sys.stderr)
        baseline = _median_s(lambda: rosbags_read(bag), repeats)
        report = _median_s(lambda: cli('bag', 'report', str(bag)), repeats)
        rows: list[Row] = []
        what = f'{count / 1e6:.2g}M messages'
        if plot_available():
            plots = work / 'plots'

            def report_and_plot() -> None:
                cli('bag', 'report', str(bag))
                shutil.rmtree(plots, ignore_errors=True)
                cli('bag', 'plot', str(bag), '--out', str(plots))

            both = _median_s(report_and_plot, repeats)
            rows.append(_row(f'bag report + plot, {what} [s]', both, baseline, 's', '< 10 s'))
        rows.append(_row(f'bag report alone, {what} [s]', report, baseline, 's', '-'))
        return rows
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _row(name: str, value: float, baseline: float, unit: str, goal: str) -> Row:
    return {
        'name': name,
        'value': value,
        'baseline': baseline,
        'unit': unit,
        'goal': goal,
        'baseline_name': 'rosbags AnyReader read + deserialize of the same bag',
    }


# -- the recorder's rate --------------------------------------------------------------------
def publisher_main(rate_hz: float, seconds: float, subscribers: int) -> int:
    """Role ``publish``: wait for ``subscribers``, send ``rate_hz * seconds`` numbered
    Float64 messages at ``rate_hz``, print the count and the achieved rate."""
    import rclpy
    from rclpy.utilities import try_shutdown
    from std_msgs.msg import Float64

    from gpc_ros.nodes.qos import lockstep_qos

    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    pub = node.create_publisher(Float64, TOPIC, lockstep_qos())
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < subscribers and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)  # the recorder's discovery of the publisher
    total = int(rate_hz * seconds)
    msg = Float64()
    start = time.perf_counter()
    for i in range(total):
        target = start + i / rate_hz
        while time.perf_counter() < target:
            pass
        msg.data = float(i)
        pub.publish(msg)
    elapsed = time.perf_counter() - start
    time.sleep(1.0)  # let reliable messages drain
    print(f'{total} {total / elapsed:.1f}', flush=True)
    node.destroy_node()
    try_shutdown()
    return 0


def counter_main() -> int:
    """Role ``count``: a plain subscriber (raw bytes, the recorder's executor) that prints
    its count on SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import ok, try_shutdown
    from std_msgs.msg import Float64

    from gpc_ros.nodes.common import make_executor
    from gpc_ros.nodes.qos import lockstep_qos

    rclpy.init()
    node = rclpy.create_node('bench_counter')
    count = [0]

    def receive(_: bytes) -> None:
        count[0] += 1

    node.create_subscription(Float64, TOPIC, receive, lockstep_qos(), raw=True)
    executor = make_executor()
    executor.add_node(node)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        while ok():
            executor.spin_once(timeout_sec=0.1)
    print(count[0], flush=True)
    node.destroy_node()
    try_shutdown()
    return 0


def _env(domain_id: int, log_dir: Path) -> dict[str, str]:
    from gpc_ros.nodes import launch_env

    return launch_env.ros_environment(domain_id, log_dir)


def _one_rate(kind: str, rate_hz: float, domain_id: int, work: Path) -> tuple[int, int, float]:
    """``(sent, received, achieved rate)`` of one publisher run into ``kind`` (recorder or
    counter)."""
    env = _env(domain_id, work / 'roslog')
    me = [sys.executable, str(Path(__file__).resolve())]
    bag = work / f'bag_{int(rate_hz)}'
    if kind == 'recorder':
        receiver_cmd = [
            str(Path(sys.executable).parent / 'recorder'), '--ros-args',
            '-p', f'bag_path:={bag}', '-p', f"topics:=['{TOPIC}:std_msgs/msg/Float64']",
            '-p', 'snapshot_nodes:=[]', '-p', 'snapshot_delay_s:=0.0',
        ]  # fmt: skip
    else:
        receiver_cmd = [*me, 'count']
    with (work / f'{kind}.out').open('w') as out, (work / f'{kind}.err').open('w') as err:
        receiver = subprocess.Popen(receiver_cmd, env=env, stdout=out, stderr=err)
    try:
        publisher = subprocess.run(
            [*me, 'publish', '--rate', str(rate_hz), '--seconds', str(PUBLISH_S)],
            env=env, capture_output=True, text=True, timeout=120, check=True,
        )  # fmt: skip
    finally:
        receiver.send_signal(signal.SIGINT)
        try:
            receiver.wait(timeout=30)
        except subprocess.TimeoutExpired:
            receiver.kill()
            receiver.wait()
    sent_text, rate_text = publisher.stdout.split()[-2:]
    if kind == 'recorder':
        from gpc_ros.bag.io import read_bag

        received = len(read_bag(bag, topics=(TOPIC,)).series(TOPIC)) if bag.exists() else 0
        shutil.rmtree(bag, ignore_errors=True)
    else:
        received = int((work / f'{kind}.out').read_text().split()[-1])
    return int(sent_text), received, float(rate_text)


def lossless_rate(kind: str, domain_id: int, work: Path) -> float:
    """The highest of :data:`RATES_HZ` (achieved) without a lost message; 0 if none."""
    best = 0.0
    for rate in RATES_HZ:
        sent, received, achieved = _one_rate(kind, rate, domain_id, work)
        print(
            f'  {kind}: {rate} msg/s asked, {achieved:.0f} sent/s, {received}/{sent} received',
            file=sys.stderr,
        )
        if received < sent:
            break
        best = achieved
    return best


def recorder_rows() -> list[Row]:
    from gpc_ros.nodes import launch_env

    lease = launch_env.lease_domain(None)  # ROS_DOMAIN_ID when set, else a free one
    work = Path(tempfile.mkdtemp(prefix='gpc_bench_rec_'))
    try:
        counter = lossless_rate('counter', lease.domain_id, work)
        recorder = lossless_rate('recorder', lease.domain_id, work)
    finally:
        lease.release()
        shutil.rmtree(work, ignore_errors=True)
    return [
        {
            'name': f'recorder lossless rate (of {", ".join(map(str, RATES_HZ))}) [msg/s]',
            'value': recorder,
            'baseline': counter,
            'unit': 'msg/s',
            'goal': '>= 5000 msg/s',
            'baseline_name': 'the same publisher into a plain rclpy subscriber that counts',
        }
    ]


def run(*, report: bool = True, recorder: bool = True, repeats: int = 3) -> list[Row]:
    """The suite's rows (``benchmarks/run.py`` calls this with the defaults)."""
    rows: list[Row] = []
    if report:
        rows += report_rows(repeats)
    if recorder:
        rows += recorder_rows()
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='role')
    pub = sub.add_parser('publish', help='(internal) the rate publisher')
    pub.add_argument('--rate', type=float, required=True)
    pub.add_argument('--seconds', type=float, required=True)
    pub.add_argument('--subscribers', type=int, default=1)
    sub.add_parser('count', help='(internal) the counting subscriber')
    parser.add_argument('--skip-report', action='store_true')
    parser.add_argument('--skip-recorder', action='store_true')
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    if args.role == 'publish':
        return publisher_main(args.rate, args.seconds, args.subscribers)
    if args.role == 'count':
        return counter_main()
    rows = run(report=not args.skip_report, recorder=not args.skip_recorder, repeats=args.repeats)
    for r in rows:
        print(f'{r["name"]:58} {r["value"]:10.4g} {r["unit"]}  baseline {r["baseline"]:10.4g}')
    return 0


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.exit(main())

"""Helpers for ROS tests: node processes with a clean environment, an in-process observer node.

Every process gets ``ROS_DOMAIN_ID`` (from the ``ros_domain_id`` fixture),
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a temporary ``ROS_LOG_DIR``; processes are
stopped by pid (SIGINT, then SIGTERM, then SIGKILL), always in ``finally``, and
``fastdds shm clean`` runs when one had to be killed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip('rclpy', reason='rclpy (ROS 2 Jazzy wheels) is not installed')

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import UInt64  # noqa: E402

VENV_BIN = Path(sys.executable).parent


def ros_env(domain_id: int, log_dir: Path | None = None) -> dict[str, str]:
    """The environment of a node process: inherited, plus domain, loopback and a log folder."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(log_dir or tempfile.mkdtemp(prefix='gpc_ros_roslog_'))
    env['PYTHONUNBUFFERED'] = '1'
    env.pop('ROS_STATIC_PEERS', None)
    return env


class NodeProcess:
    """One started node process; output goes to files in ``workdir``."""

    def __init__(self, name: str, args: Sequence[str], env: dict[str, str], workdir: Path) -> None:
        self.name = name
        self.args = list(args)
        self.stdout_path = workdir / f'{name}.stdout'
        self.stderr_path = workdir / f'{name}.stderr'
        with self.stdout_path.open('wb') as out, self.stderr_path.open('wb') as err:
            self.popen = subprocess.Popen(self.args, env=env, stdout=out, stderr=err)
        self.killed = False

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        """stdout and stderr so far, for assertion messages."""
        return (
            f'--- {self.name} stdout ---\n{self.stdout_path.read_text(errors="replace")}'
            f'--- {self.name} stderr ---\n{self.stderr_path.read_text(errors="replace")}'
        )

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL (each after ``timeout_s``); return the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            if sig == signal.SIGKILL:
                self.killed = True
            os.kill(self.popen.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(timeout=timeout_s)
        return self.popen.wait()


def shm_clean() -> None:
    """Remove Fast DDS shared-memory segments left by killed processes."""
    fastdds = VENV_BIN / 'fastdds'
    if fastdds.exists():
        subprocess.run([str(fastdds), 'shm', 'clean'], capture_output=True, check=False)


class ProcessGroup:
    """Node processes of one test, stopped together in ``finally``."""

    def __init__(self, domain_id: int, workdir: Path) -> None:
        self.domain_id = domain_id
        self.workdir = workdir
        self.log_dir = workdir / 'roslog'
        self.log_dir.mkdir(exist_ok=True)
        self.processes: list[NodeProcess] = []

    def env(self) -> dict[str, str]:
        return ros_env(self.domain_id, self.log_dir)

    def start(self, name: str, args: Sequence[str]) -> NodeProcess:
        process = NodeProcess(name, args, self.env(), self.workdir)
        self.processes.append(process)
        return process

    def start_module(self, name: str, module: str, *args: str) -> NodeProcess:
        """``python -m module args...`` with this interpreter."""
        return self.start(name, [sys.executable, '-m', module, *args])

    def stop_all(self) -> None:
        killed = False
        for process in reversed(self.processes):
            process.stop()
            killed = killed or process.killed
        if killed:
            shm_clean()

    def outputs(self) -> str:
        return '\n'.join(p.output() for p in self.processes)


@contextlib.contextmanager
def process_group(domain_id: int, workdir: Path) -> Iterator[ProcessGroup]:
    """Yield a :class:`ProcessGroup`; every process it started is stopped on exit."""
    group = ProcessGroup(domain_id, workdir)
    try:
        yield group
    finally:
        group.stop_all()


class Observer:
    """An rclpy node in the test process, in its own context, spun in a thread."""

    def __init__(self, domain_id: int, name: str = 'test_observer') -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        with contextlib.suppress(Exception):
            self.executor.spin()

    def node_names(self) -> set[str]:
        return {
            (ns.rstrip('/') + '/' + name) for name, ns in self.node.get_node_names_and_namespaces()
        }

    def wait_for_nodes(self, names: Sequence[str], timeout_s: float = 15.0) -> None:
        """Block until every ``/name`` is in the graph."""
        wanted = {n if n.startswith('/') else '/' + n for n in names}
        wait_until(lambda: wanted <= self.node_names(), timeout_s, f'nodes {sorted(wanted)}')

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5.0)
        self.node.destroy_node()


@contextlib.contextmanager
def observer(domain_id: int, name: str = 'test_observer') -> Iterator[Observer]:
    obs = Observer(domain_id, name)
    try:
        yield obs
    finally:
        obs.close()


def stop_all_cleanly(group: ProcessGroup, exclude: Sequence[str] = ()) -> None:
    """SIGINT to every live node; each must exit with 0 (no node crashed).

    A node still there :data:`EARLY_DUMP_S` after the signal has its Python and native stacks
    taken (py-spy) while it is still in its clean-up, before ``run_node``'s faulthandler
    timer (``stop_grace_s`` + 1 s) ends it with code 1 and a Python-only stack; a failure
    prints them.
    """
    from gpc_ros.nodes.processes import native_stacks

    live = [p for p in group.processes if p.popen.poll() is None]
    for process in live:
        os.kill(process.pid, signal.SIGINT)
    deadline = time.monotonic() + EARLY_DUMP_S
    early: dict[str, str] = {}
    for process in live:
        try:
            process.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            early[process.name] = native_stacks(process.pid)
    for process in live:
        seen = early.get(process.name, '')
        if seen:
            seen = f'--- its stacks {EARLY_DUMP_S} s after SIGINT ---\n{seen}\n'
        try:
            code = process.popen.wait(timeout=15)
        except subprocess.TimeoutExpired:
            stacks = native_stacks(process.pid)
            msg = f'{process.name} still running 15 s after SIGINT:\n{stacks}\n{seen}'
            raise AssertionError(msg + process.output()) from None
        if process.name not in exclude:
            assert code == 0, seen + process.output()


EARLY_DUMP_S = 3.0
"""Seconds after SIGINT at which :func:`stop_all_cleanly` takes the stacks of a node still
running (``run_node`` ends a stuck clean-up at ``stop_grace_s`` + 1 = 6 s by default)."""


@contextlib.contextmanager
def paced(obs: Observer, topic: str, first: int, group: ProcessGroup) -> Iterator[list[int]]:
    """Pace a lock-step plant from the observer: ``grant[0]`` (first ``first``) is published on
    the plant's credit ``topic`` every 50 ms from a thread (a timer added while spinning may
    never fire); the caller moves ``grant[0]``. On an error the nodes' outputs are printed."""
    from gpc_ros.nodes.qos import lockstep_qos

    grant = [first]
    credit = obs.node.create_publisher(UInt64, topic, lockstep_qos())
    stop = threading.Event()

    def pace() -> None:
        while not stop.wait(0.05):
            credit.publish(UInt64(data=grant[0]))

    pacer = threading.Thread(target=pace, daemon=True)
    pacer.start()
    try:
        yield grant
    except BaseException:
        print(group.outputs())
        raise
    finally:
        stop.set()
        pacer.join()


@contextlib.contextmanager
def observer_credit(obs: Observer, rec: Recording, topic: str = 'test/credit') -> Iterator[None]:
    """Flow control for an observer that must see every sample: ``topic`` carries the last
    sample ``rec`` holds on all of its topics (every 20 ms, from a thread), for a plant started
    with ``lockstep.credit_topic:=topic``. Without it a fast lock-step plant (thousands of
    samples/s) outruns an observer slowed by load, and the writers' keep-last history
    (``LOCKSTEP_DEPTH``) drops samples it never received."""
    from gpc_ros.nodes.qos import lockstep_qos

    credit = obs.node.create_publisher(UInt64, topic, lockstep_qos())
    stop = threading.Event()

    def pace() -> None:
        while not stop.wait(0.02):
            with rec.lock:
                held = min(len(values) for values in rec.values.values())
            credit.publish(UInt64(data=max(held - 1, 0)))

    pacer = threading.Thread(target=pace, daemon=True)
    pacer.start()
    try:
        yield
    finally:
        stop.set()
        pacer.join()


def wait_until(predicate: Callable[[], Any], timeout_s: float, what: str) -> None:
    """Poll ``predicate`` every 20 ms; fail the test after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout_s} s waiting for {what}')
        time.sleep(0.02)


class Recording:
    """Float64 values per topic and the ``/diagnostics`` statuses, collected by an observer."""

    def __init__(self, obs: Observer, topics: Sequence[str]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]
        from std_msgs.msg import Float64

        from gpc_ros.nodes.qos import diagnostics_qos, lockstep_qos

        self.lock = threading.Lock()
        self.values: dict[str, list[Any]] = {topic: [] for topic in topics}
        self.diagnostics: list[Any] = []
        self.subscriptions = {
            topic: obs.node.create_subscription(
                Float64, topic, self._receiver(topic), lockstep_qos()
            )
            for topic in topics
        }
        obs.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diag, diagnostics_qos()
        )

    def _receiver(self, topic: str) -> Any:
        def receive(msg: Any) -> None:
            with self.lock:
                self.values[topic].append(msg.data)

        return receive

    def _on_diag(self, msg: Any) -> None:
        with self.lock:
            self.diagnostics.extend(msg.status)

    def finished(self) -> dict[str, str] | None:
        """The key/values of the plant's final OK status, or None before it."""
        from diagnostic_msgs.msg import DiagnosticStatus

        with self.lock:
            for status in self.diagnostics:
                if status.level == DiagnosticStatus.OK and status.message.startswith('finished'):
                    return {kv.key: kv.value for kv in status.values}
        return None

    def warnings(self) -> list[Any]:
        from diagnostic_msgs.msg import DiagnosticStatus

        with self.lock:
            return [s for s in self.diagnostics if s.level == DiagnosticStatus.WARN]


class FakeNode:
    """Just enough of a node for :class:`gpc_ros.nodes.collectors.IndexedCollector`: it keeps
    the callbacks (``callbacks[topic](msg, info)`` delivers a message)."""

    def __init__(self) -> None:
        self.callbacks: dict[str, Any] = {}

    def create_subscription(self, _type: type, topic: str, callback: Any, _qos: Any) -> Any:
        from types import SimpleNamespace

        self.callbacks[topic] = callback
        return SimpleNamespace(topic_name=topic, get_publisher_count=lambda: 1)

# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
# ruff: noqa: PLC0415  (rclpy is imported lazily: the in-process path runs without the ROS wheels)
"""Watching and stopping a run: the progress, the monitor node that follows ``/clock`` and
``/diagnostics``, the spinner, and the node processes (started in their own session with a
parent-death signal, stopped by pid with SIGINT, SIGTERM, SIGKILL in turn).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpc_ros.nodes.launch_env import _PR_SET_PDEATHSIG, MONITOR, RECORDER


# -- watching -------------------------------------------------------------------------------
@dataclass
class Progress:
    """What the monitor saw (written by the spin thread, read by the launcher)."""

    first_sample_at: float | None = None
    """``time.monotonic()`` when ``/clock`` of sample 0 arrived."""
    sim_time_s: float = 0.0
    finished: dict[str, str] | None = None
    """The plant's final OK report (``samples``, ``samples_per_s``, ``timeouts``, ...)."""
    errors: list[str] = field(default_factory=list)
    warnings: int = 0


class Monitor:
    """A node following ``plant/sample``, ``/clock`` and ``/diagnostics`` (add ``node`` to an
    executor).

    Sample 0 is seen on ``plant/sample`` (:data:`gpc_ros.nodes.qos.PLANT_SAMPLE_TOPIC`: the
    plant's first sample, transient local, so a reader matched later still gets it), read
    from the start: no handshake counts its readers. The progress (simulated time) is read
    from ``/clock``, subscribed only once the graph has ``clock_readers`` other readers of it:
    the plant starts when its ``/clock`` writer has the readers its handshake names
    (``lockstep.wait_for_subscribers``), and the monitor must not stand in for one of them
    (the recorder subscribes ``/clock`` only after its parameter snapshot, which takes long
    across a network, so the plant would start before the recorder reads ``/clock``). Sample 0
    was taken from ``/clock`` alone before: across a network the monitor could subscribe it
    only after the 60 s first-sample limit and ended a run that had started with "no sample".
    """

    def __init__(self, clock_readers: int = 0) -> None:
        from diagnostic_msgs.msg import (  # type: ignore[import-untyped]
            DiagnosticArray,
            DiagnosticStatus,
        )
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import UInt64

        from gpc_ros.nodes.qos import PLANT_SAMPLE_TOPIC, diagnostics_qos, plant_sample_qos

        self._ok, self._error, self._warn = (
            DiagnosticStatus.OK,
            DiagnosticStatus.ERROR,
            DiagnosticStatus.WARN,
        )
        self.progress = Progress()
        self.lock = threading.Lock()
        self.node = Node(f'{MONITOR}_{os.getpid()}')
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diagnostics, diagnostics_qos()
        )
        self.clock_readers = clock_readers
        self._clock_sub: Any = None
        self._clock_type = Clock
        # Best effort: the monitor never slows the lock-step loop down.
        self._best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._clock_timer = self.node.create_timer(0.02, self._subscribe_clock)
        self._subscribe_clock()
        self.node.create_subscription(
            UInt64, PLANT_SAMPLE_TOPIC, self._on_first_sample, plant_sample_qos()
        )

    def _subscribe_clock(self) -> None:
        if self._clock_sub is not None:
            return
        if self.node.count_subscribers('/clock') < self.clock_readers:
            return
        self._clock_timer.cancel()
        self._clock_sub = self.node.create_subscription(
            self._clock_type, '/clock', self._on_clock, self._best_effort
        )

    def _on_first_sample(self, msg: Any) -> None:
        with self.lock:
            if self.progress.first_sample_at is None:
                self.progress.first_sample_at = time.monotonic()

    def _on_clock(self, msg: Any) -> None:
        with self.lock:
            if self.progress.first_sample_at is None:
                self.progress.first_sample_at = time.monotonic()
            self.progress.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _on_diagnostics(self, msg: Any) -> None:
        with self.lock:
            for status in msg.status:
                if status.level == self._ok and status.message.startswith('finished'):
                    self.progress.finished = {kv.key: kv.value for kv in status.values}
                elif status.level == self._error:
                    self.progress.errors.append(f'{status.name}: {status.message}')
                elif status.level == self._warn:
                    self.progress.warnings += 1

    def snapshot(self) -> Progress:
        with self.lock:
            p = self.progress
            return Progress(
                p.first_sample_at, p.sim_time_s, p.finished, list(p.errors), p.warnings
            )


@contextlib.contextmanager
def ros_context(domain_id: int, args: Sequence[str] = ()) -> Iterator[None]:
    """rclpy's default context initialised on ``domain_id`` (node classes build on it)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import try_shutdown

    # No rclpy signal handlers: SIGINT/SIGTERM reach the launcher as KeyboardInterrupt, which
    # stops the nodes in order (see run_stack) instead of shutting the context down under it.
    rclpy.init(
        domain_id=domain_id,
        args=['gpc-ros', *args],
        signal_handler_options=SignalHandlerOptions.NO,
    )
    previous = signal.getsignal(signal.SIGTERM)
    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)
        try_shutdown()


def _terminate(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


class Spinner:
    """The executor spinning in a thread; join on stop.

    A ``SingleThreadedExecutor`` runs ``spin()`` (its ``spin_once`` in a loop is throttled);
    any other (the ``EventsExecutor`` of :func:`gpc_ros.nodes.common.make_executor`) runs
    ``spin_once`` in a loop until :meth:`stop` (its ``spin()`` does not return on shutdown).
    """

    def __init__(self, executor: Any) -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.executor = executor
        self.error: BaseException | None = None
        self._loop = not isinstance(executor, SingleThreadedExecutor)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, name='gpc-run-spin', daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            if not self._loop:
                self.executor.spin()
                return
            from rclpy.utilities import ok

            while not self._stop.is_set() and ok():
                self.executor.spin_once(0.05)
        except BaseException as exc:  # StopNode, shutdown: reported to the caller
            self.error = exc

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._loop:
            self.thread.join(timeout=timeout_s)
            self.executor.shutdown()
        else:
            self.executor.shutdown(timeout_sec=timeout_s)
        self.thread.join(timeout=timeout_s)


# -- processes ------------------------------------------------------------------------------
def node_child_setup() -> None:
    """In a node's child process, before it execs (``Popen(preexec_fn=...)``).

    SIGINT and SIGTERM at their defaults: a launcher that ignores SIGINT (started in the
    background by a script without job control, ``gpc-ros run ... &``, which also hands every
    child an ignored SIGINT) would otherwise start nodes in which a SIGINT sent during their
    imports is discarded, and such a node ran on until SIGTERM (see
    :mod:`gpc_ros.nodes.stop`). And SIGTERM when the launcher dies (Linux), so no node
    outlives it.
    """
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_DFL)
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class NodeProcess:
    """One node process; stdout and stderr go to ``<log_dir>/<name>.log``."""

    def __init__(self, name: str, argv: Sequence[str], env: Mapping[str, str], log_dir: Path):
        self.name = name
        self.log_path = log_dir / f'{name}.log'
        with self.log_path.open('wb') as log:
            self.popen = subprocess.Popen(
                list(argv),
                env=dict(env),
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # a terminal's Ctrl-C reaches the launcher only
                preexec_fn=node_child_setup,  # noqa: PLW1509  (no threads exist yet)
            )
        self.killed = False

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.popen.pid, sig)
            if sig == signal.SIGKILL:
                self.killed = True

    def append_log(self, text: str) -> None:
        """Add ``text`` to the end of the process's log."""
        with self.log_path.open('a', errors='replace') as log:
            log.write(text if text.endswith('\n') else text + '\n')

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors='replace')
        except OSError:
            return ''
        return '\n'.join(text.splitlines()[-lines:])


STACKS_AFTER_S = 3.0
"""A node still running this long after SIGINT has its stacks added to its log
(:func:`native_stacks`), while it is still in its clean-up: ``run_node`` ends a clean-up stuck
below Python at 6 s with a Python-only stack (``destroy_node``, seen twice, its cause not
named: the Fast DDS threads it waits for run no Python, so only gdb shows them)."""


def native_stacks(pid: int) -> str:
    """Every thread's stacks of process ``pid``: the Python threads with their native frames
    (py-spy, when it is installed beside this Python or on the PATH), then every thread's
    native stack, the middleware's own threads included (gdb, when it is on the PATH: py-spy
    sees only the threads that run Python, not the Fast DDS threads a stuck ``destroy_node``
    may be waiting for); or why there are none."""
    here = str(Path(sys.executable).parent)
    spy = shutil.which('py-spy', path=here) or shutil.which('py-spy')
    gdb = shutil.which('gdb')
    commands = []
    if spy is not None:
        commands.append(('py-spy', [spy, 'dump', '--native', '--pid', str(pid)]))
    if gdb is not None:
        batch = ['-batch', '-nx', '-ex', 'set pagination off', '-ex', 'thread apply all bt 40']
        commands.append(('gdb', [gdb, '-p', str(pid), *batch]))
    if not commands:
        return '(neither py-spy nor gdb installed: no stacks)'
    parts = []
    for name, argv in commands:
        try:
            done = subprocess.run(argv, capture_output=True, text=True, timeout=120, check=False)
        except subprocess.TimeoutExpired:
            parts.append(f'({name} took more than 120 s: no stacks)')
            continue
        parts.append(f'--- {name} ---\n{done.stdout}{done.stderr}')
    return '\n'.join(parts)


def stop_processes(
    processes: Sequence[NodeProcess], *, grace_s: float = 5.0, last: str = RECORDER
) -> None:
    """SIGINT every live process (``last`` after the others have exited), then escalate. A
    process still there :data:`STACKS_AFTER_S` after SIGINT has its stacks appended to its log."""
    first = [p for p in processes if p.name != last]
    final = [p for p in processes if p.name == last]
    for group in (first, final):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            live = [p for p in group if p.poll() is None]
            if not live:
                break
            for p in live:
                p.signal(sig)
            start = time.monotonic()
            dumped = sig != signal.SIGINT
            while time.monotonic() < start + grace_s and any(p.poll() is None for p in live):
                if not dumped and time.monotonic() >= start + STACKS_AFTER_S:
                    dumped = True
                    for p in live:
                        if p.poll() is None:
                            p.append_log(
                                f'--- {p.name}: its stacks {STACKS_AFTER_S} s after SIGINT ---\n'
                                + native_stacks(p.pid)
                            )
                time.sleep(0.02)
    for p in processes:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.popen.wait(timeout=grace_s)
    if any(p.killed for p in processes):
        shm_clean()


def shm_clean() -> None:
    """``fastdds shm clean``: remove shared-memory segments left by killed processes."""
    fastdds = Path(sys.executable).parent / 'fastdds'
    if fastdds.exists():
        subprocess.run([str(fastdds), 'shm', 'clean'], capture_output=True, check=False)

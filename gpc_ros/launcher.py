# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
# ruff: noqa: PLC0415  (rclpy is imported lazily: the in-process path runs without the ROS wheels)
"""Start the node stack of a scenario, watch it to the end, stop it by pid (``gpc-ros run``).

Without ``ros2 launch`` (not on PyPI) this module is the launcher: each node is its own process
(``python -m gpc_ros.nodes.<name>_node --ros-args --params-file SCENARIO --params-file RUN``),
or all nodes are hosted in this process on one executor (``single_process``). ``RUN`` is a
generated params file with what the run adds: the recorder's ``bag_path``, topics and snapshot
nodes, the plant's ``lockstep.wait_for_nodes`` (every node, the recorder too, so nothing of
sample 0 is missed) and ``lockstep.mode``, and overrides such as the scenario duration.

Processes run in their own session, with ``ROS_DOMAIN_ID`` set, DDS on loopback
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the caller set it), ``ROS_LOG_DIR`` in the
run folder unless set, and a parent-death signal so none outlives the launcher. A small monitor
node follows ``/clock`` (progress) and ``/diagnostics`` (the plant's final report). Stopping
sends SIGINT to the nodes (the recorder last, so it receives everything in flight), then
SIGTERM, then SIGKILL, each after a grace period, and runs ``fastdds shm clean`` after a kill.

Across machines (``make_plan(..., nodes=...)``, ``gpc-ros run --nodes``) a launcher starts only
some of the nodes; the generated params are the same on every machine, so the plant still waits
for every node of the stack (``lockstep.wait_for_nodes``) and the recorder still takes its
snapshot of all of them. Each side ends at the plant's final report on ``/diagnostics``; a side
without the plant also ends, with a failure, when the plant leaves the graph without one. The
standard discovery settings pass through to every node: ``ROS_DOMAIN_ID`` (``--domain-id``),
``ROS_AUTOMATIC_DISCOVERY_RANGE`` and ``ROS_STATIC_PEERS``.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import yaml

from gpc_ros.sampling import OPERATOR_TOPIC, REMAPPED_NODES, REMAPS, SAMPLED_PREFIX

NODE_NAMES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario')
"""Nodes of the stack, in start order (the recorder comes first, see :func:`node_commands`)."""

RECORDER = 'recorder'
MONITOR = 'gpc_run_monitor'
"""The monitor node's name; each launcher adds its pid (two machines each run one)."""
DISCOVERY_RANGES = ('OFF', 'LOCALHOST', 'SUBNET', 'SYSTEM_DEFAULT')
"""Values of ``ROS_AUTOMATIC_DISCOVERY_RANGE`` that rcl accepts."""
RUN_SETTLE_S = 0.1
"""``lockstep.settle_s`` of a launched run unless the scenario file sets it."""
DOMAIN_RANGE = (100, 200)
"""``--domain-id free`` picks from this range (inclusive)."""

_LOCK_DIR = Path(tempfile.gettempdir()) / 'gpc_ros_domains'
_PR_SET_PDEATHSIG = 1


class LaunchError(Exception):
    """The stack could not be started or run (a node failed, nothing happened in time)."""


# -- domain ids -----------------------------------------------------------------------------
@dataclass
class DomainLease:
    """A ROS domain id, held through an exclusive ``flock`` on a file under /tmp."""

    domain_id: int
    _file: TextIO | None = None

    def release(self) -> None:
        if self._file is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None


def _try_lock(domain_id: int) -> DomainLease | None:
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    handle = (_LOCK_DIR / f'{domain_id}.lock').open('a')
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return DomainLease(domain_id, handle)


def lease_domain(requested: str | int | None, *, partial: bool = False) -> DomainLease:
    """``'free'``: a random id in :data:`DOMAIN_RANGE` no other ``gpc-ros run`` holds; an int
    (or its text) is used as given (0..232), and locked too when it is free.

    ``None`` (no ``--domain-id``): ``ROS_DOMAIN_ID`` when it is set, else ``'free'``; but a
    ``partial`` run (some nodes run elsewhere) must meet them on a domain both sides know, so
    there it is a :class:`ValueError`.
    """
    setting = '--domain-id'
    if requested is None:
        requested = os.environ.get('ROS_DOMAIN_ID', '').strip() or None
        setting = 'ROS_DOMAIN_ID'
        if requested is None and partial:
            msg = (
                '--domain-id: a run with --nodes meets the other nodes on a domain id every '
                'machine uses: give --domain-id N (or set ROS_DOMAIN_ID) on each'
            )
            raise ValueError(msg)
        requested = requested or 'free'
    if str(requested) != 'free':
        try:
            domain = int(requested)
        except ValueError:
            msg = f"{setting}: expected 0..232 or 'free', got {requested!r}"
            raise ValueError(msg) from None
        if not 0 <= domain <= 232:
            msg = f'{setting}: must be in 0..232, got {domain}'
            raise ValueError(msg)
        return _try_lock(domain) or DomainLease(domain)
    candidates = list(range(DOMAIN_RANGE[0], DOMAIN_RANGE[1] + 1))
    random.shuffle(candidates)
    for domain in candidates:
        lease = _try_lock(domain)
        if lease is not None:
            return lease
    msg = f'no free ROS domain id in {DOMAIN_RANGE[0]}..{DOMAIN_RANGE[1]}'
    raise LaunchError(msg)


def ros_environment(
    domain_id: int, log_dir: Path, base: Mapping[str, str] | None = None
) -> dict[str, str]:
    """The environment of the run: ``base`` (default ``os.environ``) plus the domain id, the
    log dir (unless set) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the caller set
    a range (an empty value counts as unset: rcl would read it as SUBNET, multicast).
    ``ROS_STATIC_PEERS`` passes through. A range rcl does not know is an error (rcl would only
    warn and fall back to LOCALHOST)."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    discovery = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').strip()
    if not discovery:
        discovery = 'LOCALHOST'
    if discovery not in DISCOVERY_RANGES:
        msg = (
            f'ROS_AUTOMATIC_DISCOVERY_RANGE: expected one of {", ".join(DISCOVERY_RANGES)}, '
            f'got {discovery!r}'
        )
        raise ValueError(msg)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery
    if not env.get('ROS_LOG_DIR'):
        env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    return env


PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""Environment variables naming a Fast DDS XML profile: one set by the caller is left alone."""

DISCOVERY_PROFILE = """\
<?xml version="1.0" encoding="UTF-8" ?>
<!-- gpc-ros run: faster participant discovery of the node processes on one host.
     Only the announcement timing; rmw_fastrtps applies ROS_AUTOMATIC_DISCOVERY_RANGE (no
     multicast, 127.0.0.1 as the initial peer for LOCALHOST) on top of this profile. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="gpc_ros_run_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""
"""The Fast DDS profile :func:`discovery_profile` gives a launched run.

Six node processes and the launcher start their DDS participants within about a second of each
other. With Fast DDS's defaults (5 initial announcements 100 ms apart, then one every 3 s) a pair
of participants that misses each other's initial announcements meets only at the next periodic
one: measured, in about half of the runs some pair took 2.9-3.8 s to discover each other, and
the start-up handshake waits for every pair. With 20 initial announcements 50 ms apart and one
every 0.5 s after, no pair took longer than 1.2 s in the same test (15 runs of 7 bare rclpy
processes each). The periodic announcements cost about 14 small loopback datagrams per second
per participant. The lease duration (20 s: when a silent participant counts as gone) stays.
"""


def discovery_profile(env: dict[str, str], work_dir: Path) -> Path | None:
    """Write :data:`DISCOVERY_PROFILE` into ``work_dir`` and name it in ``env``
    (``FASTRTPS_DEFAULT_PROFILES_FILE``); returns its path, or None when it is not used.

    Not used (Fast DDS defaults, or the caller's own settings) when the caller names a profile
    (:data:`PROFILE_VARIABLES`), when ``DEFAULT_FASTRTPS_PROFILES.xml`` in the current directory
    would be loaded instead, when ``RMW_IMPLEMENTATION`` is not Fast DDS, or when the discovery
    range is not ``LOCALHOST`` (on a LAN the defaults stay).
    """
    if any(env.get(name, '').strip() for name in PROFILE_VARIABLES):
        return None
    if (Path.cwd() / 'DEFAULT_FASTRTPS_PROFILES.xml').exists():
        return None
    rmw = env.get('RMW_IMPLEMENTATION', '').strip()
    if rmw not in ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp'):
        return None
    if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        return None
    path = work_dir / 'fastdds_discovery.xml'
    path.write_text(DISCOVERY_PROFILE)
    env[PROFILE_VARIABLES[0]] = str(path)
    return path


def process_uptime_s() -> float:
    """Seconds since this process was started (``/proc``), to time ``gpc-ros run`` itself."""
    try:
        fields = Path('/proc/self/stat').read_text().rsplit(')', 1)[1].split()
        start_ticks = int(fields[19])  # field 22 of proc(5): starttime in clock ticks
        uptime = float(Path('/proc/uptime').read_text().split()[0])
        return uptime - start_ticks / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return time.monotonic() - _IMPORTED_AT


_IMPORTED_AT = time.monotonic()


# -- the run plan ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RunPlan:
    """What to start: nodes, params files, the bag, the expected length."""

    scenario_file: Path
    nodes: tuple[str, ...]
    bag_path: Path
    topics: tuple[str, ...]
    n_samples: int
    sample_time_s: float
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    realtime: bool = False
    local: tuple[str, ...] | None = None
    """The nodes this launcher starts (the recorder is one of them); None: all of them. The
    others run elsewhere (another machine) with the same scenario and run params."""
    external: bool = False
    """An outside plant (``plant: external``): the ``plant`` node is the sampler
    (:mod:`gpc_ros.nodes.sampler_node`), the other nodes read its ``sample/y`` and
    ``sample/u_applied`` as their ``y`` and ``u_applied`` (remapped), and the run is real time,
    until Ctrl-C unless the scenario gives ``duration_s``."""

    @property
    def started(self) -> tuple[str, ...]:
        """The nodes started here, the recorder first."""
        every = (RECORDER, *self.nodes)
        return every if self.local is None else tuple(n for n in every if n in self.local)

    @property
    def records(self) -> bool:
        """True when the recorder runs here: this side has the bag (and the results)."""
        return RECORDER in self.started

    @property
    def partial(self) -> bool:
        """True when some nodes of the stack run elsewhere."""
        return len(self.started) < len(self.nodes) + 1

    def run_params(self, existing: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
        """The generated params document (node-name keys) added after the scenario file."""
        doc: dict[str, dict[str, Any]] = {}

        def put(node: str, name: str, value: Any) -> None:
            doc.setdefault(node, {})[name] = value

        # The plant ends the run: it reports and stops after max_samples steps (0: never).
        put('plant', 'lockstep.max_samples', self.n_samples)
        wait = list(existing.get('plant', {}).get('lockstep.wait_for_nodes', []) or [])
        for name in (*self.nodes, RECORDER):
            if name != 'plant' and name not in wait:
                wait.append(name)
        put('plant', 'lockstep.wait_for_nodes', wait)
        # The handshake already waits until every per-sample writer is matched to its readers;
        # the settle time only delays sample 0 (1.0 s by default).
        settle = existing.get('plant', {}).get('lockstep.settle_s')
        put('plant', 'lockstep.settle_s', RUN_SETTLE_S if settle is None else settle)
        if self.realtime:
            put('plant', 'lockstep.mode', 'realtime')
        if self.external:
            put('scenario', 'setpoint_topic', SAMPLED_PREFIX + 'setpoint')
            put('scenario', 'operator_topic', OPERATOR_TOPIC)
        topics = list(dict.fromkeys(['/clock', *self.topics, '/diagnostics']))
        put(RECORDER, 'bag_path', str(self.bag_path))
        put(RECORDER, 'topics', topics)
        put(RECORDER, 'snapshot_nodes', list(self.nodes))
        put(RECORDER, 'scenario_file', str(self.scenario_file))
        for node, values in self.overrides.items():
            for name, value in values.items():
                put(node, name, value)
        return {node: {'ros__parameters': _nest(values)} for node, values in doc.items()}


def make_plan(
    stack: Any,
    *,
    scenario_file: Path,
    bag_path: Path,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    realtime: bool = False,
    nodes: str | Sequence[str] | None = None,
) -> RunPlan:
    """The :class:`RunPlan` of a stack: its nodes, and the lock-step handshake of
    :func:`gpc_ros.stack.handshake_parameters` (what the plant waits for each sample, when each
    responder may start, the recorder's credit) under the caller's ``overrides``. Without the
    handshake a launched run is not deterministic.

    ``nodes`` (names, or their comma-separated text, ``'plant,recorder'``) starts only those
    (:func:`select_nodes`); the handshake still names every node of the stack, so the plant
    waits for the ones started elsewhere.
    """
    from gpc_ros.stack import handshake_parameters

    every = tuple(
        name
        for name in NODE_NAMES
        if not (name == 'estimator' and stack.estimator is None)
        and not (name == 'supervisor' and stack.supervisor is None)
    )
    local = select_nodes((RECORDER, *every), nodes)
    merged = handshake_parameters(stack, recorder=True)
    external = getattr(stack.plant, 'name', '') == 'external'
    realtime = realtime or external
    n_samples = stack.schedule.n_samples
    if external and 'duration_s' not in stack.params.get('scenario', {}):
        n_samples = 0  # until Ctrl-C
        merged['plant']['lockstep.max_samples'] = 0
    if not realtime:
        check_modes(stack.params, overrides or {})
    if realtime:
        # The controller on its own wall-clock timer, one tick per plant sample.
        plant = {**stack.params.get('plant', {}), **(overrides or {}).get('plant', {})}
        scale = float(str(plant.get('lockstep.realtime_scale', 1.0)))
        merged['controller'] = {
            'timing.mode': 'realtime',
            'timing.period_s': stack.sample_time_s / scale,
        }
    for node, values in (overrides or {}).items():
        merged.setdefault(node, {}).update(values)
    return RunPlan(
        scenario_file=scenario_file,
        nodes=every,
        bag_path=bag_path,
        topics=tuple(stack.topics),
        n_samples=n_samples,
        sample_time_s=stack.sample_time_s,
        overrides=merged,
        realtime=realtime,
        local=local,
        external=external,
    )


def check_modes(
    params: Mapping[str, Mapping[str, Any]], overrides: Mapping[str, Mapping[str, Any]]
) -> None:
    """A ValueError naming both settings unless the plant's ``lockstep.mode`` and the
    controller's ``timing.mode`` agree (a real-time plant with a lock-step controller, or the
    reverse, would run with every sample's u late or never paced)."""
    plant = {**params.get('plant', {}), **overrides.get('plant', {})}
    controller = {**params.get('controller', {}), **overrides.get('controller', {})}
    plant_mode = str(plant.get('lockstep.mode', 'lockstep'))
    controller_mode = str(controller.get('timing.mode', 'lockstep'))
    if plant_mode != controller_mode:
        msg = (
            f'plant lockstep.mode = {plant_mode!r} with controller timing.mode = '
            f'{controller_mode!r}: both real time or neither (gpc-ros run --realtime sets both)'
        )
        raise ValueError(msg)


def select_nodes(
    available: Sequence[str], requested: str | Sequence[str] | None
) -> tuple[str, ...] | None:
    """The nodes to start of ``available`` (None: all).

    ``requested`` is a sequence of node names or their comma-separated text; an empty entry,
    a name that is not a node of the scenario, or nothing at all is a :class:`ValueError`
    naming ``--nodes`` and the value.
    """
    if requested is None:
        return None
    text = requested if isinstance(requested, str) else ','.join(requested)
    names = [part.strip() for part in text.split(',')]
    if not text.strip() or any(not name for name in names):
        msg = f'--nodes: expected comma-separated node names, got {text!r}'
        raise ValueError(msg)
    unknown = [name for name in names if name not in available]
    if unknown:
        msg = (
            f'--nodes: {", ".join(repr(n) for n in unknown)} is not a node of this scenario '
            f'(its nodes: {", ".join(available)})'
        )
        raise ValueError(msg)
    chosen = tuple(name for name in available if name in names)
    return None if len(chosen) == len(available) else chosen


class _QuotedDumper(yaml.SafeDumper):
    """Every string quoted: rcl's YAML parser reads a bare ``y`` (a topic name) as a bool."""


def _quoted(dumper: yaml.SafeDumper, value: str) -> yaml.ScalarNode:
    return dumper.represent_scalar('tag:yaml.org,2002:str', value, style="'")


_QuotedDumper.add_representer(str, _quoted)


def params_yaml(document: Mapping[str, Any]) -> str:
    """A params document as YAML that rcl reads back with the same types."""
    return yaml.dump(dict(document), Dumper=_QuotedDumper, sort_keys=False)


def _nest(values: Mapping[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for name, value in values.items():
        branch = tree
        *parents, leaf = name.split('.')
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = value
    return tree


def node_commands(plan: RunPlan, run_file: Path) -> list[tuple[str, list[str]]]:
    """``(name, argv)`` of every process started here (:attr:`RunPlan.started`), the recorder
    first."""
    files = ['--params-file', str(plan.scenario_file), '--params-file', str(run_file)]
    out = []
    for name in plan.started:
        module, extra = f'{name}_node', []
        if plan.external and name == 'plant':
            module = 'sampler_node'
        elif plan.external and name in REMAPPED_NODES:
            extra = [arg for rule in REMAPS for arg in ('-r', rule)]
        out.append((name, [sys.executable, '-m', f'gpc_ros.nodes.{module}', '--ros-args']))
        out[-1][1].extend([*files, *extra])
    return out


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
    """A node following ``/clock`` and ``/diagnostics`` (add ``node`` to an executor).

    ``clock_readers``: subscribe to ``/clock`` only once the graph has this many other
    readers of it. The plant starts when its ``/clock`` writer has the readers its handshake
    names (``lockstep.wait_for_subscribers``); the monitor must not stand in for one of them
    (the recorder subscribes ``/clock`` only after its parameter snapshot, which takes long
    across a network, so the plant would start before the recorder reads ``/clock``).
    """

    def __init__(self, clock_readers: int = 0) -> None:
        from diagnostic_msgs.msg import (  # type: ignore[import-untyped]
            DiagnosticArray,
            DiagnosticStatus,
        )
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from gpc_ros.nodes.lockstep import diagnostics_qos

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

    def _subscribe_clock(self) -> None:
        if self._clock_sub is not None:
            return
        if self.node.count_subscribers('/clock') < self.clock_readers:
            return
        self._clock_timer.cancel()
        self._clock_sub = self.node.create_subscription(
            self._clock_type, '/clock', self._on_clock, self._best_effort
        )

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
def _parent_death_signal() -> None:
    """In the child: SIGTERM when the launcher dies (Linux), so no node outlives it."""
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
                preexec_fn=_parent_death_signal,  # noqa: PLW1509  (no threads exist yet)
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

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors='replace')
        except OSError:
            return ''
        return '\n'.join(text.splitlines()[-lines:])


def stop_processes(
    processes: Sequence[NodeProcess], *, grace_s: float = 5.0, last: str = RECORDER
) -> None:
    """SIGINT every live process (``last`` after the others have exited), then escalate."""
    first = [p for p in processes if p.name != last]
    final = [p for p in processes if p.name == last]
    for group in (first, final):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            live = [p for p in group if p.poll() is None]
            if not live:
                break
            for p in live:
                p.signal(sig)
            deadline = time.monotonic() + grace_s
            while time.monotonic() < deadline and any(p.poll() is None for p in live):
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


# -- the run --------------------------------------------------------------------------------
@dataclass
class RunResult:
    """How a run ended."""

    ok: bool
    interrupted: bool
    first_sample_s: float | None
    """Seconds from the start of ``gpc-ros run`` to sample 0 on ``/clock``."""
    finished: dict[str, str] | None
    failures: list[str]
    log_dir: Path
    exit_codes: dict[str, int | None]


ProgressCallback = Callable[[float], None]


def _clock_readers(plan: RunPlan) -> int:
    """The ``/clock`` readers the plant's handshake waits for (``'/clock:N'``), 0 if none."""
    entries = plan.overrides.get('plant', {}).get('lockstep.wait_for_subscribers', ())
    for entry in entries or ():
        topic, _, count = str(entry).rpartition(':')
        if topic.rstrip('/') in ('/clock', 'clock') and count.isdigit():
            return int(count)
    return 0


def _node_classes(nodes: Sequence[str]) -> list[type]:
    """The node class of each node module, in the order given."""
    import importlib

    from rclpy.node import Node

    out = []
    for name in nodes:
        module = importlib.import_module(f'gpc_ros.nodes.{name}_node')
        classes = [
            obj
            for obj in vars(module).values()
            if isinstance(obj, type)
            and issubclass(obj, Node)
            and obj is not Node
            and obj.__module__ == module.__name__
        ]
        if len(classes) != 1:
            msg = f'gpc_ros.nodes.{name}_node: expected one Node class, found {len(classes)}'
            raise LaunchError(msg)
        out.append(classes[0])
    return out


def run_stack(
    plan: RunPlan,
    *,
    domain_id: int,
    work_dir: Path,
    single_process: bool = False,
    on_progress: ProgressCallback | None = None,
    startup_timeout_s: float = 60.0,
    linger_s: float = 0.5,
    observe: Callable[[Any], None] | None = None,
) -> RunResult:
    """Run the plan to its end (the plant's final report), a node failure, or Ctrl-C.

    Parameters
    ----------
    plan
        Nodes, params files and bag.
    domain_id
        ``ROS_DOMAIN_ID`` of the run.
    work_dir
        Folder for the generated params file, node logs and ``ROS_LOG_DIR``.
    single_process
        Host every node in this process on one executor instead of one process each.
    on_progress
        Called with the simulated time (s) while the run goes on.
    startup_timeout_s
        Give up when sample 0 has not appeared after this long (the plant side's own limit is
        the plant's ``lockstep.startup_timeout_s``).
    linger_s
        After the plant's final report, let in-flight messages reach the recorder this long;
        at least :data:`REMOTE_LINGER_S` when some nodes run elsewhere.
    observe
        Called with the monitor node before the run starts (to add subscriptions: benchmarks).
    """
    from gpc_ros.stack import load_params_file

    log_dir = work_dir / 'roslog'
    log_dir.mkdir(parents=True, exist_ok=True)
    env = ros_environment(domain_id, log_dir)
    profile = discovery_profile(env, work_dir)
    if plan.partial:
        linger_s = max(linger_s, REMOTE_LINGER_S)
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR'):
        os.environ[key] = env[key]  # the monitor in this process, too
    if profile is not None:
        # Fast DDS reads it once per process, at the first participant (the monitor's).
        os.environ[PROFILE_VARIABLES[0]] = str(profile)
    run_file = work_dir / 'run_params.yaml'
    existing = load_params_file(plan.scenario_file)
    run_file.write_text(params_yaml(plan.run_params(existing)))
    if plan.records:
        plan.bag_path.parent.mkdir(parents=True, exist_ok=True)

    processes: list[NodeProcess] = []
    hosted: list[Any] = []
    failures: list[str] = []
    interrupted = False
    ros_args = ['--ros-args', '--params-file', str(plan.scenario_file), '--params-file']
    ros_args.append(str(run_file))
    if single_process and plan.external:
        msg = '--single-process: not with an outside plant (its nodes read remapped topics)'
        raise LaunchError(msg)
    if not single_process:
        for name, argv in node_commands(plan, run_file):
            processes.append(NodeProcess(name, argv, env, work_dir))
        ros_args = []
    try:
        # rclpy only now: its import (0.1 s) would delay every node's start.
        from gpc_ros.nodes.common import make_executor
    except ImportError:
        stop_processes(processes, grace_s=1.0)
        raise
    with ros_context(domain_id, ros_args):
        executor = make_executor()
        monitor = Monitor(clock_readers=_clock_readers(plan))
        executor.add_node(monitor.node)
        if observe is not None:
            observe(monitor.node)
        if single_process:
            try:
                for cls in _node_classes(plan.started):
                    node = cls()
                    hosted.append(node)
                    executor.add_node(node)
            except Exception as exc:
                failures.append(f'{cls.__name__}: {exc}')
        spinner = Spinner(executor)
        try:
            if not failures:
                _watch(plan, monitor, processes, spinner, failures, on_progress, startup_timeout_s)
                if not failures:
                    time.sleep(linger_s)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if processes:
                stop_processes(processes)
            spinner.stop()
            for node in reversed(hosted):  # the recorder (first) closes its bag last
                with contextlib.suppress(Exception):
                    node.destroy_node()
            monitor.node.destroy_node()
    if profile is not None:
        os.environ.pop(PROFILE_VARIABLES[0], None)  # the work folder may go; the caller's env
    progress = monitor.snapshot()
    exit_codes: dict[str, int | None] = {p.name: p.poll() for p in processes}
    for p in processes:
        code = exit_codes[p.name]
        # A node stopped by our SIGINT exits 0 (or -2 when it had no time to install handlers).
        if code not in (0, -signal.SIGINT) and f'{p.name}:' not in ' '.join(failures):
            failures.append(f'{p.name} exited with code {code}')
    first = None
    started_unix = float((progress.finished or {}).get('started_unix', 0.0))
    if progress.first_sample_at is not None:
        first = process_uptime_s() - (time.monotonic() - progress.first_sample_at)
    elif started_unix > 0.0:
        # A short run can end before the monitor's late /clock reader is matched: the plant's
        # final report says when sample 0 went out (wall clock, the plant on this host).
        first = process_uptime_s() - (time.time() - started_unix)
    return RunResult(
        ok=not failures and not interrupted,
        interrupted=interrupted,
        first_sample_s=first,
        finished=progress.finished,
        failures=failures,
        log_dir=work_dir,
        exit_codes=exit_codes,
    )


def _watch(  # noqa: PLR0917  (a private helper of run_stack)
    plan: RunPlan,
    monitor: Monitor,
    processes: Sequence[NodeProcess],
    spinner: Spinner,
    failures: list[str],
    on_progress: ProgressCallback | None,
    startup_timeout_s: float,
) -> None:
    started = time.monotonic()
    plant = _PlantPresence(monitor.node) if 'plant' not in plan.started else None
    while True:
        progress = monitor.snapshot()
        if on_progress is not None:
            on_progress(progress.sim_time_s)
        if progress.finished is not None:
            return
        for p in processes:
            code = p.poll()
            if code is not None:
                why = 'failed' if code else 'stopped before the end'
                failures.append(f'{p.name}: {why} (exit code {code})\n{p.tail()}')
        if spinner.error is not None or not spinner.thread.is_alive():
            failures.append(f'executor stopped: {spinner.error!r}')
        if progress.errors:
            failures.extend(progress.errors)
        if plant is not None and plant.gone():
            failures.append(
                f'plant: left the ROS graph before its final report (not seen for '
                f'{PLANT_GONE_S:.0f} s: stopped on its machine, or the network between is down)'
            )
        if failures:
            return
        if progress.first_sample_at is None and time.monotonic() - started > startup_timeout_s:
            hint = ''
            if plant is not None:
                hint = (
                    ' from the plant running elsewhere (is it started, on the same '
                    'ROS_DOMAIN_ID, and reachable: ROS_STATIC_PEERS or '
                    'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET?)'
                )
            failures.append(f'no sample after {startup_timeout_s:.0f} s{hint}')
            return
        time.sleep(0.05)


REMOTE_LINGER_S = 3.5
"""Across machines a lost datagram of a reliable topic is sent again only at the writer's next
heartbeat (Fast DDS: every 3 s) and the reader holds every later message until then, so both
sides keep their nodes this long after the plant's final report: the writers to repair, the
recorder to receive."""

PLANT_GONE_S = 3.0
"""A side without the plant fails when the plant, once seen, is out of the graph this long."""


class _PlantPresence:
    """Whether the ``/plant`` node, once seen in the graph, has left it (polled every 0.5 s).

    A link that is down for less than the DDS lease (Fast DDS: 20 s) keeps the plant in the
    graph; a plant that stops (Ctrl-C on its machine) leaves it at once.
    """

    def __init__(self, node: Any) -> None:
        self.node = node
        self.seen_at: float | None = None
        self._next_look = 0.0

    def gone(self) -> bool:
        now = time.monotonic()
        if now < self._next_look:
            return False
        self._next_look = now + 0.5
        names = {
            ns.rstrip('/') + '/' + name for name, ns in self.node.get_node_names_and_namespaces()
        }
        if '/plant' in names:
            self.seen_at = now
            return False
        return self.seen_at is not None and now - self.seen_at > PLANT_GONE_S

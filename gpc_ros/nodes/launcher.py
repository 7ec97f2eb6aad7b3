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
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gpc_ros.nodes.launch_env import (
    PROFILE_VARIABLES,
    LaunchError,
    discovery_profile,
    node_environment,
    process_uptime_s,
    ros_environment,
)
from gpc_ros.nodes.processes import Monitor, NodeProcess, Spinner, ros_context, stop_processes
from gpc_ros.nodes.run_plan import RunPlan, node_commands, params_yaml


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
    from gpc_ros.scenario.params_files import load_params_file

    log_dir = work_dir / 'roslog'
    log_dir.mkdir(parents=True, exist_ok=True)
    env = ros_environment(domain_id, log_dir)
    profile = discovery_profile(env, work_dir)
    node_env = node_environment(env, plan.realtime)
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
            processes.append(NodeProcess(name, argv, node_env, work_dir))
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

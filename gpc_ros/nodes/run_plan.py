# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
# ruff: noqa: PLC0415  (rclpy is imported lazily: the in-process path runs without the ROS wheels)
"""The run plan of ``gpc-ros run`` and the launch file: what is started (the whole stack or
``--nodes``), the generated run params file and the node command lines.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gpc_ros.nodes.launch_env import NODE_NAMES, OUTSIDE_SETTLE_S, RECORDER, RUN_SETTLE_S
from gpc_ros.scenario.outside_plant import (
    OPERATOR_TOPIC,
    OUTSIDE_SIM_NODE,
    REMAPPED_NODES,
    REMAPS,
    SAMPLED_PREFIX,
)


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
        # the settle time only delays sample 0 (1.0 s by default), with an outside plant past
        # the stack's start-up load (OUTSIDE_SETTLE_S).
        settle = existing.get('plant', {}).get('lockstep.settle_s')
        default = OUTSIDE_SETTLE_S if self.external else RUN_SETTLE_S
        put('plant', 'lockstep.settle_s', default if settle is None else settle)
        if self.realtime:
            put('plant', 'lockstep.mode', 'realtime')
        if self.external:
            put('scenario', 'setpoint_topic', SAMPLED_PREFIX + 'setpoint')
            put('scenario', 'operator_topic', OPERATOR_TOPIC)
            # the scenario's plant events go to the outside plant (the outside-sim node takes
            # them as the plant node does in lock step); the plant node here is the sampler
            if not existing.get('scenario', {}).get('plant_node'):
                put('scenario', 'plant_node', OUTSIDE_SIM_NODE)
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
    :func:`gpc_ros.scenario.handshake.handshake_parameters` (what the plant waits for each sample,
    when
    each
    responder may start, the recorder's credit) under the caller's ``overrides``. Without the
    handshake a launched run is not deterministic.

    ``nodes`` (names, or their comma-separated text, ``'plant,recorder'``) starts only those
    (:func:`select_nodes`); the handshake still names every node of the stack, so the plant
    waits for the ones started elsewhere.
    """
    from gpc_ros.scenario.handshake import handshake_parameters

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

"""The node stack as plain objects: one parameter set builds the same cores in-process and in ROS.

A run is described by ROS 2 parameter files (``params/*.yaml``): one section per node
(``plant``, ``estimator``, ``controller``, ``supervisor``, ``scenario``) whose parameter names
are the config field names of the core (:mod:`gpc_ros.core.settings`). :func:`build_stack` turns
the
sections into the core objects and :func:`run_in_process` runs them in
:class:`gpc_ros.sim.simulator.ClosedLoop`; the node files call the same ``build_*`` functions, so a
distributed run can be compared with the in-process run sample by sample.

Node-level parameters (besides the config fields):

``plant``
    ``plant`` (read-only): ``A`` .. ``F``, ``C_time_varying``, ``stirred_tank``, ``tanks``.
    Settings with a setter on the plant (inlet flow, disturbances, ...) are dynamic, all other
    plant settings are read-only. ``fault.*`` and ``screen.*``: injected sensor faults and
    measurement screening (:mod:`gpc_ros.supervision.screen`), applied in-process exactly as by the
    node.
``controller``
    ``controller_type`` (``gpc``, ``pp``, ``pid``), ``adaptive`` (take the estimator's model),
    ``model_A``/``model_B`` (fixed model text when not adaptive), ``model_from_plant`` (the
    plant's exact model of each sample, thesis 5.2.4; in ROS the plant publishes it on
    ``plant/true_model``), ``startup.levels``/``startup.period``/``startup.n_samples`` (open-loop
    start-up, 7.2.3), ``backup.*`` (the operations supervisor's backup PI,
    :class:`gpc_ros.supervision.backup.BackupSettings`; with ``backup.enabled`` the dynamic
    ``active``,
    ``adaptive`` or ``backup``, selects the controller in use). All read-only but ``active``.
``supervisor``
    ``enabled`` plus the :class:`gpc_ros.supervision.config.SupervisorConfig` fields.
``scenario``
    ``duration_s``, ``setpoint_times_s``, ``setpoint_values``, ``events`` (each
    ``'TIME_S NODE PARAM VALUE'``, VALUE read as YAML) and ``sample_time_s``.

``sample_time_s`` may be given in the ``/**`` section; it must equal the plant's sample time
in every node that has it (checked by :func:`build_stack`).

This module does not import rclpy.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, is_dataclass
from typing import Any

from gpc_ros.core.poly import Poly, parse_poly
from gpc_ros.core.settings import apply_values, field_specs, parse_event
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.scenario.layouts import MessageLog, changed_start_values, config_parameters
from gpc_ros.scenario.outside_plant import ExternalPlant
from gpc_ros.scenario.params_files import (
    CONTROLLER_TYPES,
    NODE_NAMES,
    Params,
    _apply,
    _section,
    coerce_event_values,
)
from gpc_ros.scenario.plant import LivePlant, build_external_plant, build_plant, is_external
from gpc_ros.sim.simulator import ClosedLoop, Event, Record, Schedule, StartupSequence
from gpc_ros.supervision.backup import BackupSettings, supervised_controller, supervised_default
from gpc_ros.supervision.config import SupervisorConfig
from gpc_ros.supervision.supervised import SupervisedController
from gpc_ros.supervision.supervisor import Supervisor

__all__ = [
    'ControllerSettings',
    'ScenarioConfig',
    'Stack',
    'StackLoop',
    'SupervisorSettings',
    'build_controller',
    'build_estimator',
    'build_schedule',
    'build_stack',
    'build_supervisor',
    'controller_config',
    'controller_settings',
    'run_in_process',
    'supervisor_model_topic',
]

# ------------------------------------------------------------------------------------------
# Estimator, controller, supervisor


def build_estimator(p: Params) -> RecursiveEstimator:
    """The recursive estimator of the ``estimator`` node's parameters."""
    return RecursiveEstimator(_apply(EstimatorConfig(), p, 'estimator'))


@dataclass(frozen=True, slots=True)
class ControllerSettings:
    """Node-level settings of the controller (all read-only)."""

    controller_type: str = field(
        default='gpc', metadata={'doc': 'gpc, pp or pid', 'read_only': True}
    )
    adaptive: bool = field(
        default=False,
        metadata={
            'doc': "self-tuning: use the estimator's model (topic model)",
            'read_only': True,
        },
    )
    model_A: str = field(
        default='', metadata={'doc': 'fixed model A when not adaptive', 'read_only': True}
    )
    model_B: str = field(
        default='', metadata={'doc': 'fixed model B when not adaptive', 'read_only': True}
    )
    model_from_plant: bool = field(
        default=False,
        metadata={
            'doc': "exact-model run: the plant's true model of each sample (plant/true_model)",
            'read_only': True,
        },
    )
    startup: StartupSequence = field(default_factory=StartupSequence)
    backup: BackupSettings = field(default_factory=BackupSettings)

    def __post_init__(self) -> None:
        if self.backup.enabled and self.controller_type == 'pid':
            msg = "backup.enabled: the backup PI is for gpc or pp, got controller_type 'pid'"
            raise ValueError(msg)
        if self.controller_type not in CONTROLLER_TYPES:
            msg = (
                f'controller_type: must be one of {", ".join(CONTROLLER_TYPES)}, '
                f'got {self.controller_type!r}'
            )
            raise ValueError(msg)
        modes = [self.adaptive, bool(self.model_A or self.model_B), self.model_from_plant]
        if sum(modes) > 1:
            msg = (
                'adaptive, model_A/model_B, model_from_plant: choose one model source, got '
                f'adaptive={self.adaptive}, model_A={self.model_A!r}, model_B={self.model_B!r}, '
                f'model_from_plant={self.model_from_plant}'
            )
            raise ValueError(msg)
        if bool(self.model_A) != bool(self.model_B):
            msg = f'model_A, model_B: give both, got {self.model_A!r}, {self.model_B!r}'
            raise ValueError(msg)
        if self.model_A:
            parse_poly(self.model_A, name='model_A')
            parse_poly(self.model_B, name='model_B')

    def fixed_model(self) -> tuple[Poly, Poly] | None:
        """``(A, B)`` of ``model_A``/``model_B``, or None."""
        if not self.model_A:
            return None
        return parse_poly(self.model_A, name='model_A'), parse_poly(self.model_B, name='model_B')


_SETTINGS_SPECS, _ = field_specs(ControllerSettings())
SETTINGS_NAMES = frozenset(_SETTINGS_SPECS)


def controller_settings(p: Params) -> ControllerSettings:
    """The node-level controller settings from the ``controller`` node's parameters."""
    known = {k: v for k, v in p.items() if k in SETTINGS_NAMES}
    settings: ControllerSettings = apply_values(ControllerSettings(), known, strict=True)
    return settings


def supervisor_model_topic(settings: ControllerSettings) -> str:
    """The topic a supervisor node takes the controller's model from: ``model`` when adaptive,
    ``plant/true_model`` with ``model_from_plant``, '' otherwise (a fixed model is known at
    start; with the backup PI the controller reports it on ``controller/supervised``)."""
    if settings.backup.enabled:
        return ''
    if settings.adaptive:
        return 'model'
    return 'plant/true_model' if settings.model_from_plant else ''


def controller_config(p: Params, *, ignore_unknown: bool = False) -> Any:
    """The controller's core config (GPCConfig, PPConfig or PIDConfig) from its parameters.

    ``ignore_unknown``: skip names that are not controller parameters (a running node's
    parameter list also has rclpy's own, ``timing.*``, ...).
    """
    settings = controller_settings(p)
    default, _ = CONTROLLER_TYPES[settings.controller_type]
    default = supervised_default(default, settings.backup)  # + 'active' with the backup PI
    rest = {k: v for k, v in p.items() if k not in SETTINGS_NAMES}
    if ignore_unknown:
        specs, _ = field_specs(default)
        rest = {k: v for k, v in rest.items() if k in specs}
    return _apply(default, rest, 'controller')


def build_controller(p: Params) -> Any:
    """The controller core of the ``controller`` node's parameters (``u0`` = 0: reset it with
    the first ``u_applied``, ``y`` it sees)."""
    settings = controller_settings(p)
    _, cls = CONTROLLER_TYPES[settings.controller_type]
    return supervised_controller(cls, controller_config(p), settings.backup)


@dataclass(frozen=True, slots=True)
class SupervisorSettings:
    """Node-level supervisor settings."""

    enabled: bool = field(
        default=False, metadata={'doc': 'run the performance supervisor', 'read_only': True}
    )


SUPERVISOR_DEFAULT = SupervisorConfig(servo_objective='none', regulatory_objective='none')
"""The declared defaults (a valid config: the tuner objectives are off until set)."""


def supervisor_config(p: Params) -> SupervisorConfig:
    rest = {k: v for k, v in p.items() if k != 'enabled'}
    config: SupervisorConfig = _apply(SUPERVISOR_DEFAULT, rest, 'supervisor')
    return config


def build_supervisor(p: Params, controller_config: Any) -> Supervisor | None:
    """The supervisor of the ``supervisor`` node's parameters, None when not ``enabled``.

    ``controller_config`` is the controller's config at the start (the knobs start from it).
    """
    enabled = p.get('enabled', False)
    if not isinstance(enabled, bool):
        msg = f'enabled: a bool parameter, got {enabled!r}'
        raise ValueError(msg)
    config = supervisor_config(p)
    if not enabled:
        return None
    if config.backup and not hasattr(controller_config, 'active'):
        msg = (
            'backup: true needs the backup PI on the controller (controller parameters '
            'backup.enabled: true and backup.K_c, backup.tau_i_s, ...)'
        )
        raise ValueError(msg)
    return Supervisor(config, controller_config)


# ------------------------------------------------------------------------------------------
# Scenario


@dataclass(frozen=True, slots=True)
class ScenarioConfig:
    """Setpoints and timed parameter changes of a run."""

    duration_s: float = field(
        default=100.0, metadata={'doc': 'length of the run, s', 'read_only': True}
    )
    setpoint_times_s: tuple[float, ...] = field(
        default=(0.0,), metadata={'doc': 'times of the setpoint steps, s', 'read_only': True}
    )
    setpoint_values: tuple[float, ...] = field(
        default=(0.0,), metadata={'doc': 'setpoint from each time on', 'read_only': True}
    )
    events: tuple[str, ...] = field(
        default=(),
        metadata={'doc': "'TIME_S NODE PARAM VALUE' parameter changes", 'read_only': True},
    )
    sample_time_s: float = field(
        default=1.0, metadata={'doc': "the plant's sample time Ts", 'read_only': True}
    )
    setpoint: float | None = field(
        default=None,
        metadata={
            'doc': "the operator's setpoint, from the next sample on, replacing the schedule "
            '(.nan: the schedule)'
        },
    )
    plant_node: str = field(
        default='',
        metadata={
            'doc': "the node that takes the events of target 'plant' ('': the plant node; "
            "gpc-ros run with an outside plant: 'outside_plant', the outside-sim node)",
            'read_only': True,
        },
    )

    def __post_init__(self) -> None:
        if self.plant_node and not re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*', self.plant_node):
            msg = f'plant_node: must be a ROS node name (or empty), got {self.plant_node!r}'
            raise ValueError(msg)
        if self.setpoint is not None and not math.isfinite(self.setpoint):
            msg = f'setpoint: must be finite (or .nan: the schedule), got {self.setpoint!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.sample_time_s) and self.sample_time_s > 0):
            msg = f'sample_time_s: must be positive and finite, got {self.sample_time_s!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.duration_s) and self.duration_s >= self.sample_time_s):
            msg = f'duration_s: must be at least one sample time, got {self.duration_s!r}'
            raise ValueError(msg)
        if len(self.setpoint_times_s) != len(self.setpoint_values):
            msg = (
                f'setpoint_times_s, setpoint_values: need equal lengths, got '
                f'{len(self.setpoint_times_s)} and {len(self.setpoint_values)}'
            )
            raise ValueError(msg)
        for t in self.setpoint_times_s:
            if not (math.isfinite(t) and t >= 0.0):
                msg = f'setpoint_times_s: must be finite and >= 0, got {t!r}'
                raise ValueError(msg)
        for text in self.events:
            parse_event(text)

    def sample_of(self, time_s: float) -> int:
        """The sample index of a time (rounded to the nearest sample)."""
        return round(time_s / self.sample_time_s)

    @property
    def n_samples(self) -> int:
        return max(1, self.sample_of(self.duration_s))


def scenario_config(p: Params) -> ScenarioConfig:
    config: ScenarioConfig = _apply(ScenarioConfig(), p, 'scenario')
    return config


def build_schedule(p: Params) -> Schedule:
    """The :class:`Schedule` of the ``scenario`` node's parameters."""
    cfg = scenario_config(p)
    setpoints = tuple(
        (cfg.sample_of(t), float(v))
        for t, v in zip(cfg.setpoint_times_s, cfg.setpoint_values, strict=True)
    ) or ((0, 0.0),)
    if cfg.setpoint is not None:  # the operator's from the start
        setpoints = ((0, float(cfg.setpoint)),)
    events = []
    for text in cfg.events:
        time_s, node, param, value = parse_event(text)
        events.append(Event(cfg.sample_of(time_s), node, {param: value}))
    return Schedule(n_samples=cfg.n_samples, setpoints=setpoints, events=tuple(events))


# ------------------------------------------------------------------------------------------
# The stack


@dataclass
class Stack:
    """The cores of one run, built from the parameters of its nodes."""

    plant: Any
    """A :class:`LivePlant`, or an :class:`gpc_ros.scenario.outside_plant.ExternalPlant` (``plant:
    external``: nothing to simulate, the node stack only)."""
    estimator: RecursiveEstimator | None
    controller: Any
    supervisor: Supervisor | None
    startup: StartupSequence
    schedule: Schedule
    sample_time_s: float
    model: tuple[Poly, Poly] | Callable[[int], tuple[Poly, Poly]] | None
    topics: tuple[str, ...]
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    params: dict[str, dict[str, object]] = field(default_factory=dict)


def stack_topics(
    settings: ControllerSettings,
    *,
    estimator: bool,
    supervisor: bool,
    plant: LivePlant | ExternalPlant,
) -> tuple[str, ...]:
    """Every topic the node stack publishes (relative names; ``/clock`` is global).

    With an outside plant the lock-step ``y`` and ``u_applied`` are the sampler's
    ``sample/y`` and ``sample/u_applied``, and the plant's own ``y`` and ``u_applied`` are
    recorded too (each once it has a publisher).
    """
    topics = ['/clock', 'y', 'u_applied', 'u', 'setpoint', 'plant/signals', 'controller/done']
    if isinstance(plant, ExternalPlant):  # the operator's setpoint too
        topics[1:5] = ['sample/y', 'sample/u_applied', 'y', 'u_applied', 'u']
        topics[6:6] = ['sample/setpoint', 'setpoint']
    topics.append('controller/diagnostics')
    if plant.has_true_model:
        topics.append('plant/true_model')
    if 'input_disturbance' in plant.live:
        topics += ['plant/d_u', 'plant/d_y']
    if estimator:
        topics += ['model', 'prediction_error', 'estimator/health', 'estimator/done']
    if supervisor:
        topics += ['supervisor/performance', 'supervisor/decision', 'supervisor/done']
    topics.append('scenario/done')
    return tuple(topics)


def build_stack(params: Mapping[str, Params]) -> Stack:
    """Build every core of a run from ``{node: {parameter: value}}`` (:func:`load_params_file`).

    Raises
    ------
    ValueError
        For an unknown node or parameter, a value of the wrong type or an invalid config (the
        message names the node, the parameter and the value), or inconsistent sample times.
    """
    unknown = sorted(set(params) - {*NODE_NAMES, '/**', 'recorder'})
    if unknown:
        msg = f'params: unknown nodes {unknown}; nodes: {", ".join(NODE_NAMES)}, recorder'
        raise ValueError(msg)
    plant: LivePlant | ExternalPlant = (
        build_external_plant(_section(params, 'plant'))
        if is_external(params)
        else build_plant(_section(params, 'plant'))
    )
    ts = plant.sample_time_s
    settings = controller_settings(_section(params, 'controller'))
    controller = build_controller(_section(params, 'controller'))
    estimator = build_estimator(_section(params, 'estimator')) if settings.adaptive else None
    supervisor = build_supervisor(_section(params, 'supervisor'), controller.config)
    if supervisor is not None and isinstance(controller, SupervisedController):
        controller.supervisor = supervisor  # set_model tells it the model (the return)
    schedule = build_schedule({'sample_time_s': ts, **_section(params, 'scenario')})
    for node, config in (
        ('controller', controller.config),
        ('supervisor', supervisor.config if supervisor else None),
        ('scenario', scenario_config({'sample_time_s': ts, **_section(params, 'scenario')})),
    ):
        value = getattr(config, 'sample_time_s', ts)
        if not math.isclose(value, ts, rel_tol=0, abs_tol=1e-12):
            msg = (
                f'{node}: sample_time_s = {value!r} differs from the plant sample time {ts!r}; '
                "set sample_time_s in the '/**' section"
            )
            raise ValueError(msg)
    blocks = {'plant', 'controller'} | ({'estimator'} if estimator else set())
    blocks |= {'supervisor'} if supervisor else set()
    for event in schedule.events:
        if event.target not in blocks:
            msg = f'events: no node {event.target!r} in this run (nodes: {sorted(blocks)})'
            raise ValueError(msg)
    model: tuple[Poly, Poly] | Callable[[int], tuple[Poly, Poly]] | None = None
    if settings.model_from_plant:
        if not isinstance(plant, LivePlant) or not plant.has_true_model:
            msg = f'model_from_plant: plant {plant.name!r} has no true model'
            raise ValueError(msg)
        model = plant.true_model
    elif settings.model_A:
        model = settings.fixed_model()
    resolved = {node: _section(params, node) for node in NODE_NAMES if node in params}
    return Stack(
        plant=plant,
        estimator=estimator,
        controller=controller,
        supervisor=supervisor,
        startup=settings.startup,
        schedule=schedule,
        sample_time_s=ts,
        model=model,
        topics=stack_topics(
            settings,
            estimator=estimator is not None,
            supervisor=supervisor is not None,
            plant=plant,
        ),
        settings=settings,
        params=resolved,
    )


class StackLoop(ClosedLoop):
    """:class:`ClosedLoop` whose events take parameter values (dotted names, polynomial text),
    converted exactly as the ROS nodes convert a parameter set (:mod:`gpc_ros.core.settings`)."""

    def apply_event(self, event: Event) -> None:
        block = self.blocks.get(event.target)
        if block is None:
            msg = f'target: no block {event.target!r} in this loop (blocks: {sorted(self.blocks)})'
            raise ValueError(msg)
        plant = _live_plant(block)
        if plant is not None:  # plant settings plus fault.* / screen.*
            plant.apply_changes(event.changes)
            return
        config = getattr(block, 'config', None)
        retune = getattr(block, 'retune', None)
        if config is None or retune is None:
            msg = f'target: block {event.target!r} has no settings to change'
            raise ValueError(msg)
        retune(apply_values(config, coerce_event_values(config, event.changes)))


def _live_plant(block: Any) -> LivePlant | None:
    """The :class:`LivePlant` of a loop block, looking through wrappers that keep it as
    ``plant`` (:class:`gpc_ros.supervision.measurement_screen.ScreenedPlant`)."""
    for _ in range(4):
        if isinstance(block, LivePlant):
            return block
        block = getattr(block, 'plant', None)
    return None


def run_in_process(stack: Stack) -> Record:
    """Run the stack in one process (``ClosedLoop.run`` of the schedule).

    The controller is reset at ``(u_applied(-1), y(0))`` first, as the controller node does at
    the first sample it receives. ``Record.messages`` holds what the nodes would publish on
    their diagnostics topics (:class:`gpc_ros.scenario.layouts.MessageLog`). Build a new
    stack for every run (events retune the cores).
    """
    first = stack.plant.reset()
    stack.controller.reset(first.u_applied, first.y)
    plant = stack.plant
    loop = StackLoop(
        plant,
        stack.controller,
        estimator=stack.estimator,
        model=stack.model,
        supervisor=stack.supervisor,
        startup=stack.startup,
    )
    has_true_model = isinstance(plant, LivePlant) and plant.has_true_model
    loop.messages = MessageLog(
        stack.controller,
        estimator_config=stack.estimator.config if stack.estimator is not None else None,
        supervisor=stack.supervisor,
        true_model=plant.true_model if has_true_model else None,
        blocks=loop.blocks,
    )
    configs = {name: getattr(block, 'config', None) for name, block in loop.blocks.items()}
    start = {name: config_parameters(c) for name, c in configs.items() if is_dataclass(c)}
    record = loop.run(stack.schedule)
    record.start_parameters = changed_start_values(start, record.messages)
    return record

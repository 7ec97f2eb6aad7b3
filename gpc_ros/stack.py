"""The node stack as plain objects: one parameter set builds the same cores in-process and in ROS.

A run is described by ROS 2 parameter files (``params/*.yaml``): one section per node
(``plant``, ``estimator``, ``controller``, ``supervisor``, ``scenario``) whose parameter names
are the config field names of the core (:mod:`gpc_ros.settings`). :func:`build_stack` turns the
sections into the core objects and :func:`run_in_process` runs them in
:class:`gpc_ros.simulator.ClosedLoop`; the node files call the same ``build_*`` functions, so a
distributed run can be compared with the in-process run sample by sample.

Node-level parameters (besides the config fields):

``plant``
    ``plant`` (read-only): ``A`` .. ``F``, ``C_time_varying``, ``stirred_tank``, ``tanks``.
    Settings with a setter on the plant (inlet flow, disturbances, ...) are dynamic, all other
    plant settings are read-only. ``fault.*`` and ``screen.*``: injected sensor faults and
    measurement screening (:mod:`gpc_ros.screen`), applied in-process exactly as by the node.
``controller``
    ``controller_type`` (``gpc``, ``pp``, ``pid``), ``adaptive`` (take the estimator's model),
    ``model_A``/``model_B`` (fixed model text when not adaptive), ``model_from_plant`` (the
    plant's exact model of each sample, thesis 5.2.4; in ROS the plant publishes it on
    ``plant/true_model``), ``startup.levels``/``startup.period``/``startup.n_samples`` (open-loop
    start-up, 7.2.3), ``backup.*`` (the operations supervisor's backup PI,
    :class:`gpc_ros.backup.BackupSettings`; with ``backup.enabled`` the dynamic ``active``,
    ``adaptive`` or ``backup``, selects the controller in use). All read-only but ``active``.
``supervisor``
    ``enabled`` plus the :class:`gpc_ros.supervisor.SupervisorConfig` fields.
``scenario``
    ``duration_s``, ``setpoint_times_s``, ``setpoint_values``, ``events`` (each
    ``'TIME_S NODE PARAM VALUE'``, VALUE read as YAML) and ``sample_time_s``.

``sample_time_s`` may be given in the ``/**`` section; it must equal the plant's sample time
in every node that has it (checked by :func:`build_stack`).

This module does not import rclpy.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gpc_ros.backup import BackupSettings, supervised_controller, supervised_default
from gpc_ros.contracts import PlantSample
from gpc_ros.estimation import EstimatorConfig, RecursiveEstimator
from gpc_ros.gpc import GPCConfig, GPCController
from gpc_ros.pid import PIDConfig, PIDController
from gpc_ros.pole_placement import PPConfig, PPController
from gpc_ros.poly import Poly, parse_poly
from gpc_ros.sampling import EXTERNAL, ExternalPlant, SamplerConfig
from gpc_ros.screen import Measurement, MeasurementChain, MeasurementConfig
from gpc_ros.settings import apply_values, field_specs, parse_event
from gpc_ros.simulator import ClosedLoop, Event, Record, Schedule, StartupSequence
from gpc_ros.supervisor import SupervisedController, Supervisor, SupervisorConfig

__all__ = [
    'CONTROLLER_TYPES',
    'NODE_NAMES',
    'PLANT_NAMES',
    'ControllerSettings',
    'JournalState',
    'LivePlant',
    'PlantJournal',
    'Resume',
    'ScenarioConfig',
    'Stack',
    'StackLoop',
    'SupervisorSettings',
    'build_controller',
    'build_estimator',
    'build_plant',
    'build_schedule',
    'build_stack',
    'build_supervisor',
    'controller_config',
    'controller_settings',
    'default_plant',
    'load_params_file',
    'make_live_plant',
    'measurement_config',
    'node_metadata',
    'run_in_process',
    'split_values',
]

PLANT_NAMES = ('A', 'B', 'C', 'D', 'E', 'F', 'C_time_varying', 'stirred_tank', 'tanks')
NODE_NAMES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario')
SHARED_NAMES = frozenset({'sample_time_s', 'use_sim_time'})
"""Names a ``/**`` section may give to every node; nodes without them ignore them."""

CONTROLLER_TYPES: Mapping[str, tuple[Any, type]] = {
    'gpc': (GPCConfig(), GPCController),
    'pp': (PPConfig(), PPController),
    'pid': (PIDConfig(K_c=1.0, tau_i_s=10.0), PIDController),
}
"""``controller_type`` -> (default config, controller class)."""

Params = Mapping[str, object]

_MEASUREMENT_NAMES = frozenset(field_specs(MeasurementConfig())[0])
"""The plant node's ``fault.*`` and ``screen.*`` parameter names."""


# ------------------------------------------------------------------------------------------
# Params files


def _flatten(tree: Mapping[str, Any], prefix: str, out: dict[str, object]) -> None:
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            _flatten(value, name + '.', out)
        else:
            out[name] = value


def load_params_file(path: str | Path) -> dict[str, dict[str, object]]:
    """A ROS 2 params file as ``{node_name: {dotted parameter name: value}}``.

    Keys ``plant``, ``/plant`` and ``/ns/plant`` name a node (the last path element is used);
    ``/**`` applies to every node: its values are merged under each named node's own values and
    kept under ``'/**'`` for nodes the file does not name.

    Raises
    ------
    ValueError
        If the file is not a mapping of nodes to ``ros__parameters`` mappings.
    """
    text = Path(path).read_text(encoding='utf-8')
    document = yaml.safe_load(text) or {}
    if not isinstance(document, Mapping):
        msg = f'{path}: a params file is a mapping of node names, got {type(document).__name__}'
        raise ValueError(msg)
    nodes: dict[str, dict[str, object]] = {}
    shared: dict[str, object] = {}
    for key, section in document.items():
        if not isinstance(section, Mapping) or not isinstance(
            section.get('ros__parameters', {}), Mapping
        ):
            msg = f'{path}: {key}: expected {{ros__parameters: {{...}}}}, got {section!r}'
            raise ValueError(msg)
        flat: dict[str, object] = {}
        _flatten(section.get('ros__parameters') or {}, '', flat)
        name = str(key)
        if name in ('/**', '**'):
            shared.update(flat)
        else:
            nodes.setdefault(name.rstrip('/').rsplit('/', 1)[-1], {}).update(flat)
    result = {name: {**shared, **values} for name, values in nodes.items()}
    if shared:
        result['/**'] = dict(shared)
    return result


def _section(params: Mapping[str, Params], node: str) -> dict[str, object]:
    return {**params.get('/**', {}), **params.get(node, {})}


def split_values(
    values: Params, names: frozenset[str] | set[str], *, node: str
) -> tuple[dict[str, object], dict[str, object]]:
    """``(known, rest)``: the values whose names are in ``names`` and the others."""
    known = {k: v for k, v in values.items() if k in names}
    rest = {k: v for k, v in values.items() if k not in names}
    return known, rest


def _check_unknown(values: Params, specs: Mapping[str, Any], node: str) -> None:
    unknown = sorted(k for k in values if k not in specs and k not in SHARED_NAMES)
    # Node-level run settings (the plant's lock step and restart journal, the controller's
    # timer) are not config fields: the nodes declare them themselves.
    unknown = [k for k in unknown if not k.startswith(('lockstep.', 'timing.', 'restart.'))]
    if unknown:
        msg = f'{node}: unknown parameters {unknown} (parameters: {sorted(specs)})'
        raise ValueError(msg)


def _apply(config: Any, values: Params, node: str) -> Any:
    """``apply_values`` with the rclpy type rules; unknown names are an error."""
    specs, _ = field_specs(config)
    _check_unknown(values, specs, node)
    known = {k: v for k, v in values.items() if k in specs}
    return apply_values(config, known, strict=True)


# ------------------------------------------------------------------------------------------
# Plant


def default_plant(name: str) -> Any:
    """The plant ``name`` with its default (thesis) settings."""
    if name not in PLANT_NAMES:
        msg = f'plant: unknown plant {name!r}; valid: {", ".join(PLANT_NAMES)}'
        raise ValueError(msg)
    from plant_sim import make_plant  # noqa: PLC0415

    return make_plant(name)


def live_fields(plant: Any) -> frozenset[str]:
    """Config fields the plant can change while running (a property with a setter)."""
    names = {f.name for f in dataclasses.fields(plant.config)}
    live = set()
    for name in names:
        attr = getattr(type(plant), name, None)
        if isinstance(attr, property) and attr.fset is not None:
            live.add(name)
    # LinearPlant: the initial disturbances are settable as input/output_disturbance.
    return frozenset(live)


class LivePlant:
    """A plant with ``config``/``retune`` so settings can change while it runs, and its
    measurement chain (``fault.*``, ``screen.*``: :mod:`gpc_ros.screen`).

    ``retune(config)`` applies the fields that differ from the current settings through the
    plant's setters (inlet flow, deflector, disturbances, ...); any other change is a
    ``ValueError`` naming the field (structure cannot change while running).

    Every reading of :meth:`reset` and :meth:`step` passes the :class:`MeasurementChain`: the
    returned ``y`` is the one the loop gets (fault applied, NaN when the screen rejects it) and,
    with the screen on, ``signals`` has ``y_raw``, ``y_rejected`` and ``fault``. The plant node
    publishes exactly this sample; :attr:`last` and :attr:`events` say what happened.
    """

    def __init__(
        self, plant: Any, name: str, measurement: MeasurementConfig | None = None
    ) -> None:
        self.inner = plant
        self.name = name
        self._initial = plant.config
        self._config = plant.config
        self.live = live_fields(plant)
        self._measurement = measurement or MeasurementConfig()
        self.chain = MeasurementChain(self._measurement)
        self.sample = -1
        """The index of the last reading (-1 before :meth:`reset`)."""
        self.last: Measurement | None = None
        """The last reading through the chain."""
        self.events: list[tuple[int, Measurement]] = []
        """``(sample, reading)`` of every corrupted or rejected reading since the reset."""

    @property
    def sample_time_s(self) -> float:
        return float(self.inner.sample_time_s)

    @property
    def config(self) -> Any:
        """The current settings (the live values included)."""
        return self._config

    @property
    def measurement(self) -> MeasurementConfig:
        """The current ``fault.*`` and ``screen.*`` settings."""
        return self.chain.config

    def _measured(self, sample: PlantSample) -> PlantSample:
        self.sample += 1
        m = self.chain.measure(sample.y)
        self.last = m
        if m.event:
            self.events.append((self.sample, m))
        extra = self.chain.signals(m)
        if not extra and m.y == sample.y:
            return sample
        return PlantSample(y=m.y, u_applied=sample.u_applied, signals={**sample.signals, **extra})

    def reset(self) -> PlantSample:
        """Initial conditions, the initial settings and a new measurement chain; y(0)."""
        self._config = self._initial
        self.chain = MeasurementChain(self._measurement)
        self.sample = -1
        self.events = []
        raw: PlantSample = self.inner.reset()
        return self._measured(raw)

    def step(self, u: float) -> PlantSample:
        """Apply ``u`` over one sample; the next reading through the chain."""
        raw: PlantSample = self.inner.step(u)
        return self._measured(raw)

    def retune(self, config: Any) -> None:
        changed = [
            f.name
            for f in dataclasses.fields(config)
            if not _same(getattr(config, f.name), getattr(self._config, f.name))
        ]
        fixed = [name for name in changed if name not in self.live]
        if fixed:
            msg = (
                f'{", ".join(fixed)}: cannot change while the plant runs '
                f'(changeable: {", ".join(sorted(self.live)) or "none"})'
            )
            raise ValueError(msg)
        for name in changed:
            setattr(self.inner, name, getattr(config, name))
        self._config = config

    def apply_changes(self, changes: Mapping[str, object]) -> None:
        """Parameter values (dotted names, YAML values) as the plant node applies a set:
        ``fault.*`` and ``screen.*`` go to the measurement chain, the rest to :meth:`retune`."""
        measured, rest = split_values(changes, _MEASUREMENT_NAMES, node='plant')
        if measured:
            self.chain.apply(coerce_event_values(self.chain.config, measured))
        if rest:
            config = self._config
            self.retune(apply_values(config, coerce_event_values(config, rest)))

    @property
    def has_true_model(self) -> bool:
        return callable(getattr(self.inner, 'true_model', None))

    def true_model(self, sample: int) -> tuple[Poly, Poly]:
        """The exact model used for the step from ``sample`` (linear plants only)."""
        if not self.has_true_model:
            msg = f'model_from_plant: plant {self.name!r} has no true model'
            raise ValueError(msg)
        model: tuple[Poly, Poly] = self.inner.true_model(sample)
        return model


class PlantJournal:
    """What a plant was given, appended as it happens, so that a restarted plant node rebuilds
    its exact state (the simulated process keeps going across a restart of its node).

    One JSON object per line: ``{"set": {name: value}}`` for a settings change (plant fields,
    ``fault.*``, ``screen.*``, parameter values), ``{"u": value}`` for one step, ``{"p": t}`` just
    before the first message of sample ``t`` goes out (so a sample whose publication had begun
    counts as published and is never published twice). :meth:`replay` applies the lines in order to
    a fresh plant: the same resets, changes and steps give the same state bit for bit, noise
    included (the plant's generator is seeded and drawn in the same order). Each line is written
    with one ``write`` call on an ``O_APPEND`` descriptor, so a killed node leaves at most a
    partial last line, which :meth:`replay` ignores.

    Parameters
    ----------
    path
        The journal file; created if missing, appended to otherwise.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    def _write(self, record: Mapping[str, object]) -> None:
        if self._fd is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.write(self._fd, (json.dumps(record, separators=(',', ':')) + '\n').encode())

    def changed(self, values: Mapping[str, object]) -> None:
        """Settings changed (parameter names and values, as the node received them)."""
        self._write({'set': dict(values)})

    def stepped(self, u: float) -> None:
        """The plant stepped with ``u`` held over the sample."""
        self._write({'u': float(u)})

    def published(self, sample: int) -> None:
        """Sample ``sample`` is being published (written before its first message)."""
        self._write({'p': int(sample)})

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def resume(self, plant: LivePlant) -> Resume:
        """Replay the journal into ``plant`` and decide where it continues.

        If the last sample replayed had been published, the dead node may have received its u,
        which is lost: the plant steps that sample with the last u (as a real actuator holds
        its output) and journals the step, so it resumes with a sample nobody has seen (no
        sample is published twice).
        """
        state = self.replay(plant)
        u_held = state.u if state.u is not None else state.last.u_applied
        if not state.resumed:
            return Resume(0, state.last, u_held, 0)
        if state.published < state.steps:
            return Resume(state.steps, state.last, u_held, state.steps)
        sample = plant.step(u_held)
        self.stepped(u_held)
        return Resume(state.steps + 1, sample, u_held, state.steps, held_sample=state.steps)

    def replay(self, plant: LivePlant) -> JournalState:
        """Reset ``plant`` and apply the journal to it; where the plant is now.

        Raises
        ------
        ValueError
            For a line (other than a partial last one) that is not a journal record.
        """
        state = JournalState(last=plant.reset())
        if not self.path.exists():
            return state
        lines = self.path.read_bytes().split(b'\n')
        for number, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except ValueError:
                if number == len(lines):  # the partial last line of a killed node
                    state.partial = True
                    continue
                msg = f'{self.path}:{number}: not a journal record: {line[:80]!r}'
                raise ValueError(msg) from None
            if 'set' in record:
                plant.apply_changes(record['set'])
            elif 'u' in record:
                state.last = plant.step(float(record['u']))
                state.steps += 1
                state.u = float(record['u'])
            elif 'p' in record:
                state.published = int(record['p'])
            state.records += 1
        return state


@dataclass
class Resume:
    """Where a plant restarted from its journal continues (:meth:`PlantJournal.resume`)."""

    first_sample: int
    """The first sample to publish: the first one the dead node had not begun to publish."""
    sample: PlantSample
    """The plant's outputs at ``first_sample``."""
    u_held: float
    """What the actuator holds until the controller answers (the last u applied)."""
    replayed: int
    """Steps replayed from the journal (0: a fresh start)."""
    held_sample: int | None = None
    """The sample stepped with ``u_held`` because its u went to the dead node, or None."""


@dataclass
class JournalState:
    """Where a replayed :class:`PlantJournal` left the plant."""

    last: PlantSample
    """The plant's last sample (its outputs at sample ``steps``)."""
    steps: int = 0
    """Steps replayed: the plant is at sample ``steps``."""
    u: float | None = None
    """The last u applied (what the actuator holds), None before the first step."""
    published: int = -1
    """The last sample published (-1: none)."""
    records: int = 0
    partial: bool = False
    """The last line was partial (the node was killed while writing it)."""

    @property
    def resumed(self) -> bool:
        return self.records > 0


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    return bool(a == b)


def node_metadata(node: str, config: Any, *, live: frozenset[str] = frozenset()) -> dict[str, Any]:
    """Descriptor overrides (read-only structure) for the parameters of a node's config."""
    read_only: set[str] = set()
    if node == 'plant':
        read_only = {f.name for f in dataclasses.fields(config) if f.name not in live}
    elif node == 'estimator':
        read_only = {'na', 'nb', 'method', 'nc'}
    elif node == 'controller':
        read_only = {'sample_time_s'}
    elif node == 'supervisor':
        read_only = {'sample_time_s', 'servo_knob', 'na'}
    return {name: {'read_only': True} for name in read_only}


def measurement_config(p: Params) -> MeasurementConfig:
    """The ``fault.*`` and ``screen.*`` settings among the ``plant`` node's parameters."""
    known, _ = split_values(p, _MEASUREMENT_NAMES, node='plant')
    config: MeasurementConfig = apply_values(MeasurementConfig(), known, strict=True)
    return config


def build_plant(p: Params) -> LivePlant:
    """The plant of the ``plant`` node's parameters: ``plant`` names it, ``fault.*`` and
    ``screen.*`` set its measurement chain, the rest are the plant's settings."""
    name = str(p.get('plant', 'stirred_tank'))
    base = default_plant(name)
    measurement = measurement_config(p)
    values = {k: v for k, v in p.items() if k != 'plant' and k not in _MEASUREMENT_NAMES}
    config = _apply(base.config, values, 'plant')
    plant = type(base)(config) if config is not base.config else base
    return LivePlant(plant, name, measurement)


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


def is_external(params: Mapping[str, Params]) -> bool:
    """True for an outside plant: ``plant: external`` in the ``plant`` section, or no
    ``plant`` section at all."""
    return 'plant' not in params or params['plant'].get('plant') == EXTERNAL


def build_external_plant(p: Params) -> ExternalPlant:
    """The outside plant of the ``plant`` node's parameters (the sampler's: ``sample_time_s``
    (from ``/**`` too), ``max_age_s``, ``fault.*``, ``screen.*``, ``lockstep.*``)."""
    values = {k: v for k, v in p.items() if k != 'plant' and k not in _MEASUREMENT_NAMES}
    config: SamplerConfig = _apply(SamplerConfig(), values, 'plant')
    return ExternalPlant(config, measurement_config(p))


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

    def __post_init__(self) -> None:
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
    """A :class:`LivePlant`, or an :class:`gpc_ros.sampling.ExternalPlant` (``plant:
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
    converted exactly as the ROS nodes convert a parameter set (:mod:`gpc_ros.settings`)."""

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
    ``plant`` (:class:`gpc_ros.supervisor.ScreenedPlant`)."""
    for _ in range(4):
        if isinstance(block, LivePlant):
            return block
        block = getattr(block, 'plant', None)
    return None


def coerce_event_values(config: Any, changes: Mapping[str, object]) -> dict[str, object]:
    """YAML event values to parameter values: an int for a double becomes a float, anything
    for a string parameter becomes its text (what the scenario node sends)."""
    specs, _ = field_specs(config)
    out: dict[str, object] = {}
    for name, value in changes.items():
        spec = specs.get(name)
        out[name] = coerce_value(spec.kind if spec else '', value)
    return out


def coerce_value(kind: str, value: object) -> object:
    """Lossless coercion of a YAML value to a parameter of ``kind`` (see settings.FieldSpec)."""
    if kind == 'float' and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind in ('str', 'enum', 'poly', 'poly_tuple') and not isinstance(value, str):
        return str(value)
    if kind == 'floats' and isinstance(value, list | tuple):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value


def run_in_process(stack: Stack) -> Record:
    """Run the stack in one process (``ClosedLoop.run`` of the schedule).

    The controller is reset at ``(u_applied(-1), y(0))`` first, as the controller node does at
    the first sample it receives. Build a new stack for every run (events retune the cores).
    """
    first = stack.plant.reset()
    stack.controller.reset(first.u_applied, first.y)
    loop = StackLoop(
        stack.plant,
        stack.controller,
        estimator=stack.estimator,
        model=stack.model,
        supervisor=stack.supervisor,
        startup=stack.startup,
    )
    return loop.run(stack.schedule)


# ------------------------------------------------------------------------------------------
# Message layouts (ROS-free: lists of floats with labels; the nodes pack them)

MODEL_LABELS = ('a', 'b', 'c', 'accepted')
"""``model`` (Float64MultiArray): ``data = [a1..a_na, b0..b_nb, c1..c_nc, accepted]`` with one
dimension per part labelled ``a`` (size na), ``b`` (nb + 1), ``c`` (nc; 0 for RLS) and
``accepted`` (1: 1.0 when the estimator supervisor accepted the update)."""

HEALTH_LABELS = ('trace', 'forgetting_factor', 'condition', 'accepted')
"""``estimator/health`` (Float64MultiArray, one dimension per value)."""

DIAGNOSTICS_LABELS = (
    'lambda',
    'lambda_start',
    'n_min',
    'condition',
    'max_pole',
    'design_ok',
    'manual',
)
"""``controller/diagnostics``: λ used, the λ starting value (4.3.10), the minimum horizon N_min
(nan if unknown), the design's condition estimate, the largest |closed-loop pole| of the law in
use on the current model (roots of ``T A Δ + q^-1 B S``; nan without a model), 1.0 when the
last design succeeded, 1.0 in manual (start-up). Fields a controller does not have are nan."""

PERFORMANCE_LABELS = (
    'servo_knob',
    'p1',
    'tau_c_s',
    'c1',
    'variance',
    'u_mean',
    'rise_time_s',
    'overshoot',
    'decay_ratio',
    'prediction_rms',
    'backup',
    'decisions',
)
"""``supervisor/performance``: the knobs (servo knob, p1, τ_c, c1), S_u² and ū (10.3.2-3),
the last servo measurement (63 % rise time, overshoot), the last decay ratio, the model's
prediction RMS, 1.0 on the backup controller, the number of decisions so far."""


def model_parts(est: Any, config: EstimatorConfig) -> list[tuple[str, list[float]]]:
    """The ``model`` message parts of a :class:`gpc_ros.contracts.ModelEstimate`."""
    A = [float(v) for v in est.A]
    B = [float(v) for v in est.B]
    C = [float(v) for v in est.C] if config.method == 'els' else [1.0]
    return [
        ('a', A[1 : 1 + config.na] + [0.0] * (config.na - len(A) + 1)),
        ('b', B[: config.nb + 1] + [0.0] * (config.nb + 1 - len(B))),
        ('c', C[1 : 1 + config.nc] + [0.0] * (config.nc - len(C) + 1)),
        ('accepted', [1.0 if est.accepted else 0.0]),
    ]


def model_from_parts(parts: Mapping[str, list[float]]) -> tuple[Poly, Poly, bool]:
    """``(A, B, accepted)`` of a ``model`` message (or of ``plant/true_model``)."""
    A = np.array([1.0, *parts.get('a', [])])
    B = np.array(parts.get('b', [0.0]), dtype=float)
    accepted = bool(parts.get('accepted', [1.0])[0])
    return A, B, accepted


def true_model_parts(A: Poly, B: Poly) -> list[tuple[str, list[float]]]:
    """``plant/true_model``: the layout of ``model`` with the plant's exact ``(A, B)``."""
    return [
        ('a', [float(v) for v in A[1:]]),
        ('b', [float(v) for v in B]),
        ('c', []),
        ('accepted', [1.0]),
    ]


def health_values(est: Any) -> list[float]:
    return [
        float(est.trace),
        float(est.forgetting_factor),
        float(est.condition),
        1.0 if est.accepted else 0.0,
    ]


def closed_loop_max_pole(law: Any, A: Poly, B: Poly) -> float:
    """Largest |root| of ``T A Δ + q^-1 B S`` (2.3.4): the closed loop of the law on (A, B)."""
    from gpc_ros.poly import max_abs_root  # noqa: PLC0415

    left = np.convolve(np.convolve(np.asarray(law.T, float), A), [1.0, -1.0])
    right = np.concatenate([[0.0], np.convolve(B, np.asarray(law.S, float))])
    char = np.zeros(max(left.size, right.size))
    char[: left.size] += left
    char[: right.size] += right
    try:
        return float(max_abs_root(char))
    except (np.linalg.LinAlgError, ValueError):
        return math.nan


def controller_diagnostics(
    controller: Any, model: tuple[Poly, Poly] | None, *, manual: bool
) -> list[float]:
    """The ``controller/diagnostics`` values (:data:`DIAGNOSTICS_LABELS`)."""
    diag = controller.diagnostics
    nan = math.nan
    lam = float(getattr(diag, 'lam', nan))
    lam_start = float(getattr(diag, 'lam_start', nan))
    n_min = getattr(diag, 'n_min', None)
    condition = float(getattr(diag, 'condition', nan))
    law = controller.runtime.law
    max_pole = closed_loop_max_pole(law, *model) if model is not None and law else nan
    return [
        lam,
        lam_start,
        nan if n_min is None else float(n_min),
        condition,
        max_pole,
        0.0 if getattr(diag, 'design_error', '') else 1.0,
        1.0 if manual else 0.0,
    ]


def performance_values(supervisor: Supervisor) -> list[float]:
    """The ``supervisor/performance`` values (:data:`PERFORMANCE_LABELS`)."""
    st = supervisor.state
    servo = st.last_servo
    return [
        float(st.servo_knob),
        float(st.p1),
        float(st.tau_c_s),
        float(st.c1),
        float(st.variance),
        float(st.u_mean),
        float(servo.rise_time_s) if servo else math.nan,
        float(servo.overshoot) if servo else math.nan,
        float(st.last_decay_ratio),
        float(st.prediction_rms),
        1.0 if st.active == 'backup' else 0.0,
        float(st.n_decisions),
    ]


def make_live_plant(
    name: str, config: Any, measurement: MeasurementConfig | None = None
) -> LivePlant:
    """The plant ``name`` built with ``config`` and ``measurement`` (the plant node's
    parameters)."""
    base = default_plant(name)
    return LivePlant(type(base)(config), name, measurement)


def lockstep_parameters(
    stack: Stack, *, observers: int = 0, recorder: bool = False
) -> dict[str, object]:
    """The plant node's ``lockstep.*`` parameters for this stack: what it waits for.

    ``observers`` counts extra subscribers of ``y``, ``u``, ``u_applied`` and ``model`` (test
    observers); ``recorder`` adds the recorder (to every topic) and its credit topic.
    """
    extra = 1 if recorder else 0
    adaptive = stack.estimator is not None
    sup = stack.supervisor is not None
    subscribers = {
        'y': 1 + adaptive + sup,
        'u_applied': 1 + adaptive,
        '/clock': 1,
        'u': 1 + sup,
        'controller/done': 1 + sup,
        'setpoint': 1 + adaptive + sup,
    }
    if adaptive:
        subscribers['model'] = 1
    if stack.settings.model_from_plant:
        subscribers['plant/true_model'] = 1
    acks = ['scenario/done']
    if adaptive:
        acks.append('estimator/done')
    if sup:
        acks.append('supervisor/done')
    observed = {'y', 'u', 'u_applied', 'model'}
    entries = [
        f'{topic}:{count + extra + (observers if topic in observed else 0)}'
        for topic, count in subscribers.items()
    ]
    entries += [f'{topic}:1' for topic in acks]
    return {
        'lockstep.max_samples': stack.schedule.n_samples,
        'lockstep.input_topics': ['u'],
        'lockstep.input_stamps': ['u:controller/done'],
        'lockstep.ack_topics': acks,
        'lockstep.wait_for_subscribers': entries,
        'lockstep.credit_topic': 'recorder/written' if recorder else '',
    }


def coerce_param_value(current: object, value: object) -> object:
    """A YAML value for a parameter whose current value is ``current`` (its type): an int for
    a double becomes a float, anything for a string parameter becomes its text."""
    if isinstance(current, float):
        return coerce_value('float', value)
    if isinstance(current, str):
        return coerce_value('str', value)
    if isinstance(current, list) and current and isinstance(current[0], float):
        return coerce_value('floats', value)
    return value


def handshake_parameters(
    stack: Stack, *, observers: int = 0, recorder: bool = False
) -> dict[str, dict[str, object]]:
    """Start-up handshake parameters of every node: ``{node: {parameter: value}}``.

    The plant gets :func:`lockstep_parameters`; every responder gets
    ``handshake.subscribers`` (its per-sample writers and how many readers each must be matched
    to before it acknowledges samples: see :class:`gpc_ros.nodes.lockstep.ReadyGate`).
    ``observers`` counts extra readers of ``y``, ``u``, ``u_applied`` and ``model``.
    """
    rec = 1 if recorder else 0
    adaptive = stack.estimator is not None
    sup = stack.supervisor is not None
    nodes: dict[str, dict[str, int]] = {
        'controller': {'u': 1 + sup + observers + rec},
        'scenario': {'setpoint': 1 + adaptive + sup + rec},
    }
    if adaptive:
        nodes['estimator'] = {'model': 1 + observers + rec}
    if sup:
        # the decisions are rare: a reader matched late would miss one for good
        nodes['supervisor'] = {'supervisor/performance': rec, 'supervisor/decision': rec}
    if sup and stack.settings.backup.enabled:
        nodes['controller']['controller/supervised'] = 1  # the supervisor's model report
    out: dict[str, dict[str, object]] = {
        node: {'handshake.subscribers': [f'{t}:{n}' for t, n in counts.items()]}
        for node, counts in nodes.items()
    }
    out['plant'] = lockstep_parameters(stack, observers=observers, recorder=recorder)
    if recorder:
        # The recorder's side of the flow control the plant waits on (lockstep.credit_topic).
        out['recorder'] = {'credit_topic': 'recorder/written'}
    return out

"""The live plant: a plant of :mod:`plant_sim` behind its measurement chain with its dynamic
settings (:class:`LivePlant`), the plant journal that lets a restarted plant node resume
(:class:`PlantJournal`), the node metadata, and the plant built from its params section.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpc_ros.core.contracts import PlantSample
from gpc_ros.core.poly import Poly
from gpc_ros.core.settings import apply_values
from gpc_ros.scenario.outside_plant import EXTERNAL, ExternalPlant, SamplerConfig
from gpc_ros.scenario.params_files import (
    _MEASUREMENT_NAMES,
    PLANT_NAMES,
    Params,
    _apply,
    coerce_event_values,
    split_values,
)
from gpc_ros.supervision.screen import Measurement, MeasurementChain, MeasurementConfig

__all__ = [
    'JournalState',
    'LivePlant',
    'PlantJournal',
    'Resume',
    'build_external_plant',
    'build_plant',
    'default_plant',
    'is_external',
    'make_live_plant',
    'measurement_config',
    'node_metadata',
]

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
    measurement chain (``fault.*``, ``screen.*``: :mod:`gpc_ros.supervision.screen`).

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


def make_live_plant(
    name: str, config: Any, measurement: MeasurementConfig | None = None
) -> LivePlant:
    """The plant ``name`` built with ``config`` and ``measurement`` (the plant node's
    parameters)."""
    base = default_plant(name)
    return LivePlant(type(base)(config), name, measurement)

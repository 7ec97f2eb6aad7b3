"""The in-process closed loop: plant, estimator, controller and supervisor in one process.

It calls the blocks in the order fixed by :mod:`gpc_ros.core.contracts`, so the ROS node stack,
which calls the same objects in the same order, can be checked against it sample by sample.
Deterministic for a seed (the plants own their random generators).

A :class:`Schedule` holds the setpoint changes and timed settings changes ("events") of a run:
an event at sample ``t`` is applied before anything else happens at ``t``; a change requested
by the supervisor at ``t`` is applied from ``t + 1`` on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from gpc_ros.core.contracts import Estimator, ModelEstimate, Plant, PlantSample
from gpc_ros.core.poly import Poly, parse_poly

ModelSource = Callable[[int], tuple[Poly, Poly]]


class Tunable(Protocol):
    """A block whose settings are a frozen dataclass ``config`` changed through ``retune``."""

    @property
    def config(self) -> Any: ...

    def retune(self, config: Any) -> None: ...


class SelfTuningController(Protocol):
    """The controller side of the contract, as the loop uses it."""

    @property
    def config(self) -> Any: ...

    def set_model(self, A: Poly, B: Poly) -> bool: ...

    def retune(self, config: Any) -> None: ...

    def set_mode(self, mode: Any, manual_output: float | None = None) -> None: ...

    def step(self, w: float, y: float, *, u_applied: float | None = None) -> float: ...


class Supervisor(Protocol):
    def observe(self, w: float, y: float, u: float) -> Mapping[str, object] | None: ...


@dataclass(frozen=True, slots=True)
class LoopSample:
    """What the loop knows at the end of sample ``t`` (the controller has stepped, the
    supervisor observed, the plant not yet stepped): what a :data:`MessageSource` reads."""

    t: int
    estimate: ModelEstimate | None
    """The estimator's update of this sample (None without an estimator)."""
    model: tuple[Poly, Poly] | None
    """The model the controller holds: the last accepted (or fixed) one, None before any."""
    manual: bool
    """The controller ran in manual (the start-up sequence)."""
    changes: Mapping[str, object] | None = None
    """The supervisor's settings changes of this sample (applied from ``t + 1``)."""
    events: tuple[Event, ...] = ()
    """The schedule's events applied at the start of this sample."""


MessageSource = Callable[[LoopSample], Sequence[tuple[str, object]]]
"""The messages of one sample as ``(topic, content)`` pairs, in publishing order
(:class:`gpc_ros.scenario.layouts.MessageLog`: what the nodes publish beside ``y`` and ``u``)."""


@dataclass(frozen=True, slots=True)
class Event:
    """Change settings of one block at a sample: ``target`` is a block name of the loop."""

    sample: int
    target: str
    changes: Mapping[str, object]


@dataclass(frozen=True)
class Schedule:
    """Setpoints and events of a run of ``n_samples`` samples.

    ``setpoints`` are ``(sample, value)`` pairs: the setpoint holds from that sample on.
    """

    n_samples: int
    setpoints: Sequence[tuple[int, float]] = ((0, 0.0),)
    events: Sequence[Event] = ()

    def __post_init__(self) -> None:
        if self.n_samples < 1:
            msg = f'n_samples: must be >= 1, got {self.n_samples}'
            raise ValueError(msg)
        for sample, value in self.setpoints:
            if sample < 0 or not math.isfinite(value):
                msg = f'setpoints: need (sample >= 0, finite value), got {(sample, value)!r}'
                raise ValueError(msg)

    def disturbance_samples(self) -> list[int]:
        """The samples of the events on the plant (load changes), in order, each once: where
        the supervisor is told of a disturbance and the results table starts a period."""
        return sorted({ev.sample for ev in self.events if ev.target == 'plant'})

    def setpoint_array(self) -> npt.NDArray[np.float64]:
        """The setpoint at every sample."""
        w = np.full(self.n_samples, self.setpoints[0][1] if self.setpoints else 0.0)
        for sample, value in sorted(self.setpoints):
            w[sample:] = value
        return w


@dataclass(frozen=True, slots=True)
class StartupSequence:
    """Open-loop start-up (thesis 7.2.3): u switched between levels every ``period`` samples.

    For the first ``n_samples`` samples the controller is in manual with these outputs; the
    transfer to automatic is bumpless because the law is incremental.
    """

    levels: tuple[float, ...] = ()
    period: int = 5
    n_samples: int = 0

    def __post_init__(self) -> None:
        if self.n_samples and not self.levels:
            msg = 'levels: a start-up of n_samples > 0 needs at least one level'
            raise ValueError(msg)
        if self.period < 1:
            msg = f'period: must be >= 1, got {self.period}'
            raise ValueError(msg)
        if not all(math.isfinite(v) for v in self.levels):
            msg = f'levels: must be finite, got {self.levels!r}'
            raise ValueError(msg)

    def manual_output(self, sample: int) -> float | None:
        """The manual output at ``sample``, or None once the loop runs in automatic."""
        if sample >= self.n_samples:
            return None
        return self.levels[(sample // self.period) % len(self.levels)]


def apply_changes(config: Any, changes: Mapping[str, object]) -> Any:
    """``dataclasses.replace`` with strings parsed into polynomials for polynomial fields.

    This is the one place where a settings change (from a schedule, a supervisor or a ROS
    parameter) becomes a new validated config.
    """
    if not is_dataclass(config) or isinstance(config, type):
        msg = f'config: expected a dataclass config, got {type(config).__name__}'
        raise TypeError(msg)
    names = {f.name for f in fields(config)}
    coerced: dict[str, object] = {}
    for name, value in changes.items():
        if name not in names:
            msg = f'{name}: not a setting of {type(config).__name__} (settings: {sorted(names)})'
            raise ValueError(msg)
        current = getattr(config, name)
        if isinstance(current, np.ndarray) and isinstance(value, str | list | tuple):
            value = parse_poly(value if isinstance(value, str) else list(value), name=name)
        coerced[name] = value
    return replace(config, **coerced)


@dataclass
class Record:
    """Per-sample record of a run (every array has one entry per sample)."""

    sample_time_s: float
    w: npt.NDArray[np.float64]
    y: npt.NDArray[np.float64]
    u: npt.NDArray[np.float64]
    u_applied: npt.NDArray[np.float64]
    theta: list[tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=list)
    accepted: list[bool] = field(default_factory=list)
    prediction_error: list[float] = field(default_factory=list)
    signals: dict[str, list[float]] = field(default_factory=dict)
    tuning: list[dict[str, object]] = field(default_factory=list)
    diagnostics: dict[str, list[float]] = field(default_factory=dict)
    """The constrained GPC's ``constraints_active`` and ``qp_fallback`` per sample (labels of
    ``controller/diagnostics``), from the sample it is first on (0 before it, nan while another
    controller is active); empty without ``constraints.*``."""
    messages: dict[str, list[tuple[int, object]]] = field(default_factory=dict)
    """Topic -> ``(sample, content)`` of the messages a :data:`MessageSource` gave (empty
    without one): the node stack's diagnostics topics, for the in-process bag."""
    start_parameters: dict[str, dict[str, object]] = field(default_factory=dict)
    """``{block: {parameter: value}}`` before the run, of the parameters changed in it (by the
    events or the supervisor; filled by :func:`gpc_ros.scenario.stack.run_in_process`, for the
    bag's start snapshot)."""

    @property
    def time_s(self) -> npt.NDArray[np.float64]:
        return np.arange(self.y.size, dtype=float) * self.sample_time_s


class ClosedLoop:
    """Plant, optional estimator, controller and optional supervisor in one loop.

    Parameters
    ----------
    plant, controller
        Blocks following :mod:`gpc_ros.core.contracts`.
    estimator
        Self-tuning: its accepted estimates are handed to ``controller.set_model``.
    model
        Without an estimator: a fixed ``(A, B)`` or a function of the sample returning the
        model (exact-model runs, for example the time-varying Process C of 5.2.4).
    supervisor
        Returns settings changes for the controller, applied from the next sample.
    startup
        Open-loop start-up sequence (7.2.3).
    messages
        Called at the end of every sample; what it returns goes to ``Record.messages``.
    """

    def __init__(
        self,
        plant: Plant,
        controller: SelfTuningController,
        *,
        estimator: Estimator | None = None,
        model: tuple[Poly, Poly] | ModelSource | None = None,
        supervisor: Supervisor | None = None,
        startup: StartupSequence | None = None,
        messages: MessageSource | None = None,
    ) -> None:
        if estimator is not None and model is not None:
            msg = 'model: give either an estimator or a fixed model, not both'
            raise ValueError(msg)
        self.plant = plant
        self.controller = controller
        self.estimator = estimator
        self.supervisor = supervisor
        self.startup = startup or StartupSequence()
        self.messages = messages
        self._model_source: ModelSource | None
        if model is None or callable(model):
            self._model_source = model
        else:
            fixed = (np.asarray(model[0], float), np.asarray(model[1], float))
            self._model_source = lambda _t: fixed
        self.blocks: dict[str, object] = {'plant': plant, 'controller': controller}
        if estimator is not None:
            self.blocks['estimator'] = estimator
        if supervisor is not None:
            self.blocks['supervisor'] = supervisor

    def apply_event(self, event: Event) -> None:
        """Apply a settings change to a named block (``retune(apply_changes(...))``)."""
        block = self.blocks.get(event.target)
        if block is None:
            msg = f'target: no block {event.target!r} in this loop (blocks: {sorted(self.blocks)})'
            raise ValueError(msg)
        retune = getattr(block, 'retune', None)
        if retune is None:
            msg = f'target: block {event.target!r} has no settings to change'
            raise ValueError(msg)
        retune(apply_changes(block.config, event.changes))  # type: ignore[attr-defined]

    def run(self, schedule: Schedule) -> Record:
        """Run the schedule; returns the per-sample record."""
        n = schedule.n_samples
        w_all = schedule.setpoint_array()
        events: dict[int, list[Event]] = {}
        for ev in schedule.events:
            events.setdefault(ev.sample, []).append(ev)
        rec = Record(
            sample_time_s=self.plant.sample_time_s,
            w=w_all,
            y=np.zeros(n),
            u=np.zeros(n),
            u_applied=np.zeros(n),
        )
        sample: PlantSample = self.plant.reset()
        u_prev = sample.u_applied
        pending: Mapping[str, object] | None = None
        # the supervisor judges its targets on the model in use (a SupervisedController linked
        # to it tells it from set_model already)
        observe_model = getattr(self.supervisor, 'observe_model', None)
        if getattr(self.controller, 'supervisor', None) is self.supervisor:
            observe_model = None
        note_disturbance = getattr(self.supervisor, 'note_disturbance', None)
        held: tuple[Poly, Poly] | None = None  # the model the controller has
        for t in range(n):
            for ev in events.get(t, ()):
                self.apply_event(ev)
                if ev.target == 'plant' and note_disturbance is not None:
                    note_disturbance()  # a load change: the monitor's trend restarts
            if pending:
                self.controller.retune(apply_changes(self.controller.config, pending))
                rec.tuning.append({'sample': t, **pending})
                pending = None
            w, y = float(w_all[t]), sample.y
            model: tuple[Poly, Poly] | None = None
            est: ModelEstimate | None = None
            if self.estimator is not None:
                est = self.estimator.update(u_prev, y, setpoint=w)
                if est.accepted:
                    model = (est.A, est.B)
                rec.theta.append((tuple(est.A.tolist()), tuple(est.B.tolist())))
                rec.accepted.append(est.accepted)
                rec.prediction_error.append(est.prediction_error)
            elif self._model_source is not None:
                model = self._model_source(t)
            if model is not None:
                held = model
                self.controller.set_model(*model)
                if observe_model is not None:
                    observe_model(*model)
            manual = self.startup.manual_output(t)
            if manual is not None:
                self.controller.set_mode('manual', manual)
            elif t == self.startup.n_samples and t > 0:
                self.controller.set_mode('auto')
            u = self.controller.step(w, y, u_applied=u_prev)
            if self.supervisor is not None:
                pending = self.supervisor.observe(w, y, u)
            rec.y[t], rec.u[t] = y, u
            active = getattr(self.controller, 'constraints_active', None)
            if active is not None or rec.diagnostics:
                failed = getattr(self.controller, 'qp_fallback', None)
                _record_constraints(rec.diagnostics, t, active, failed)
            if self.messages is not None:
                due = tuple(events.get(t, ()))
                now = LoopSample(t, est, held, manual is not None, pending, due)
                for topic, content in self.messages(now):
                    rec.messages.setdefault(topic, []).append((t, content))
            sample = self.plant.step(u)
            rec.u_applied[t] = sample.u_applied
            u_prev = sample.u_applied
            for key, value in sample.signals.items():
                rec.signals.setdefault(key, []).append(value)
        return rec


def _record_constraints(
    diagnostics: dict[str, list[float]], t: int, active: int | None, failed: bool | None
) -> None:
    """Sample t's active-limit count and fallback flag (zeros before the first one)."""
    for key, value in (('constraints_active', active), ('qp_fallback', failed)):
        values = diagnostics.setdefault(key, [])
        values.extend([0.0] * (t - len(values)))
        values.append(math.nan if value is None else float(value))

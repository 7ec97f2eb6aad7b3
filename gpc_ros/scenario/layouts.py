"""Message layouts (ROS-free: lists of floats with labels; the nodes pack them): the ``model``,
``estimator/health``, ``controller/diagnostics`` and ``supervisor/performance`` labels and
the functions that fill and read them, and the ``supervisor/decision`` text.

The one definition of each message's content: the nodes publish these parts
(:func:`gpc_ros.nodes.messages.float_array`) and the in-process run records the same parts per
sample (:class:`MessageLog`), so an in-process bag (:func:`gpc_ros.bag.write.write_record`)
holds what the node stack's does.
"""

from __future__ import annotations

import ast
import functools
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpc_ros.core.poly import Poly
from gpc_ros.core.settings import FieldSpec, field_specs, to_param
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.scenario.params_files import coerce_event_values
from gpc_ros.sim.simulator import LoopSample
from gpc_ros.supervision.supervisor import Supervisor
from gpc_ros.supervision.tuner import Decision

Parts = list[tuple[str, list[float]]]
"""A Float64MultiArray's content: ``(label, values)`` per dimension, in order."""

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
    'constraints_active',
    'qp_fallback',
)
"""``controller/diagnostics``: λ used, the λ starting value (4.3.10), the minimum horizon N_min
(nan if unknown), the design's condition estimate, the largest |closed-loop pole| of the law in
use on the current model (roots of ``T A Δ + q^-1 B S``; nan without a model), 1.0 when the
last design succeeded, 1.0 in manual (start-up), the number of limits in the constrained GPC's
QP active set (0 without ``constraints.*`` or when the plan is inside them), 1.0 when its QP
failed and the clipped unconstrained move was used. Fields a controller does not have are nan."""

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
    """The ``model`` message parts of a :class:`gpc_ros.core.contracts.ModelEstimate`."""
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
    """The ``estimator/health`` values (:data:`HEALTH_LABELS`) of a ``ModelEstimate``."""
    return [
        float(est.trace),
        float(est.forgetting_factor),
        float(est.condition),
        1.0 if est.accepted else 0.0,
    ]


def closed_loop_max_pole(law: Any, A: Poly, B: Poly) -> float:
    """Largest |root| of ``T A Δ + q^-1 B S`` (2.3.4): the closed loop of the law on (A, B)."""
    from gpc_ros.core.poly import max_abs_root  # noqa: PLC0415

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
        float(getattr(diag, 'constraints_active', nan)),
        1.0 if getattr(diag, 'qp_status', '') == 'fallback' else 0.0,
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


def labelled(labels: tuple[str, ...], values: list[float]) -> Parts:
    """One single-value part per label (the layout of the per-sample diagnostics topics)."""
    return [(label, [value]) for label, value in zip(labels, values, strict=True)]


def health_parts(est: Any) -> Parts:
    """The ``estimator/health`` message of a ``ModelEstimate``."""
    return labelled(HEALTH_LABELS, health_values(est))


def diagnostics_parts(controller: Any, model: tuple[Poly, Poly] | None, *, manual: bool) -> Parts:
    """The ``controller/diagnostics`` message (``model``: the one the controller has)."""
    return labelled(DIAGNOSTICS_LABELS, controller_diagnostics(controller, model, manual=manual))


def performance_parts(supervisor: Supervisor) -> Parts:
    """The ``supervisor/performance`` message, after ``observe`` of the sample."""
    return labelled(PERFORMANCE_LABELS, performance_values(supervisor))


def decision_text(decision: Decision) -> str:
    """The ``supervisor/decision`` text: ``'<sample> <kind>: <reason> {changes}'`` (the
    changes as a Python dict of plain values, polynomials as coefficient lists; the sample is
    the one the decision was taken at, its changes apply from the next)."""
    changes = {name: _plain(value) for name, value in decision.changes.items()}
    return f'{decision.sample} {decision.kind}: {decision.reason} {changes}'


NOT_APPLIED = frozenset({'rejected', 'not applied'})
"""The kinds of the supervisor node's decision lines whose changes the controller did not
take (it refused them; its parameter service did not answer)."""

_DECISION_TEXT = re.compile(r'^(\d+) ([^:{]+): (.*?)(?: (\{.*\}))?\s*$', re.DOTALL)


@dataclass(frozen=True, slots=True)
class DecisionParts:
    """A ``supervisor/decision`` text taken apart (:func:`parse_decision`)."""

    sample: int
    kind: str
    reason: str
    changes: Mapping[str, object]
    """The changes the decision made (empty when none, or when they do not read back)."""


def parse_decision(text: str) -> DecisionParts | None:
    """The parts of a :func:`decision_text` (and of the supervisor node's other decision
    lines, ``'<sample> rejected: ...'``, whose reason keeps the rest); None for another text."""
    match = _DECISION_TEXT.match(text.strip())
    if match is None:
        return None
    sample, kind, reason, changes_text = match.groups()
    changes: Mapping[str, object] = {}
    if changes_text:
        try:
            value = ast.literal_eval(changes_text)
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            value = None
        if isinstance(value, dict):
            changes = {str(k): v for k, v in value.items()}
        else:  # not the changes (a '{...}' inside the reason): keep the text whole
            reason = f'{reason} {changes_text}'
    return DecisionParts(int(sample), kind.strip(), reason.strip(), changes)


def _plain(value: object) -> object:
    """numpy arrays and scalars as Python lists and numbers (their repr is what a reader sees)."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    return value


def parameter_values(
    specs: Mapping[str, FieldSpec], changes: Mapping[str, object]
) -> tuple[list[tuple[str, object]], list[str]]:
    """The controller parameters a supervisor's settings changes set: ``(name, parameter
    value)`` pairs (:func:`gpc_ros.core.settings.to_param`: polynomials as text, ...) and the
    names that are not a parameter of ``specs``."""
    values: list[tuple[str, object]] = []
    unknown: list[str] = []
    for name, value in changes.items():
        spec = specs.get(name)
        if spec is None:
            unknown.append(name)
        else:
            values.append((name, to_param(spec, value)))
    return values, unknown


def config_parameters(config: Any) -> dict[str, object]:
    """Every parameter of a block's config with its value, as its node declares it
    (:func:`gpc_ros.core.settings.to_param`: polynomials as text, ...)."""
    specs, _ = field_specs(config)
    return {
        name: to_param(spec, functools.reduce(getattr, spec.path, config))
        for name, spec in specs.items()
    }


def changed_start_values(
    start: Mapping[str, Mapping[str, object]], messages: Mapping[str, Any]
) -> dict[str, dict[str, object]]:
    """``{node: {parameter: value at the start}}`` of every parameter a recorded
    ``/parameter_events`` change sets (``start``: :func:`config_parameters` of each block
    before the run; a name it lacks, such as a plant's ``fault.*``, is left out): what the node
    stack's start snapshot holds for them."""
    out: dict[str, dict[str, object]] = {}
    for _, change in messages.get('/parameter_events', ()):
        if not isinstance(change, ParameterChange):
            continue
        node = change.node.lstrip('/')
        for name, _value in change.changed:
            if name in start.get(node, {}):
                out.setdefault(node, {}).setdefault(name, start[node][name])
    return out


@dataclass(frozen=True, slots=True)
class ParameterChange:
    """A ``/parameter_events`` message of ``node`` with ``changed`` parameters (name, value)."""

    node: str
    changed: tuple[tuple[str, object], ...]


class MessageLog:
    """What the plant, estimator, controller and supervisor nodes publish per sample beside
    ``y``, ``u`` and ``setpoint``, built from the in-process blocks with the functions the
    nodes use: the :data:`gpc_ros.sim.simulator.MessageSource` of the in-process run.

    Per sample, in the nodes' order: the ``/parameter_events`` of the schedule's events (the
    scenario node sets them on the node ``/<target>``; ``blocks``: the loop's blocks by name,
    whose configs give the parameter types), ``plant/true_model`` (with ``true_model``), ``model``
    and ``estimator/health`` (with an estimator), ``controller/diagnostics``, and with a
    supervisor the ``/parameter_events`` change of ``/controller`` its changes make (the
    supervisor node sets them as parameters), ``supervisor/performance`` and one
    ``supervisor/decision`` per new decision.
    """

    def __init__(
        self,
        controller: Any,
        *,
        estimator_config: EstimatorConfig | None = None,
        supervisor: Supervisor | None = None,
        true_model: Callable[[int], tuple[Poly, Poly]] | None = None,
        blocks: Mapping[str, Any] | None = None,
    ) -> None:
        self.blocks = dict(blocks or {})
        self.controller = controller
        self.estimator_config = estimator_config
        self.supervisor = supervisor
        self.true_model = true_model
        self._specs, _ = field_specs(controller.config)
        self._decisions = 0

    def __call__(self, sample: LoopSample) -> list[tuple[str, object]]:
        out: list[tuple[str, object]] = []
        for event in sample.events:  # the scenario node sets them as parameters of the node
            config = getattr(self.blocks.get(event.target), 'config', None)
            values = (
                event.changes if config is None else coerce_event_values(config, event.changes)
            )
            out.append(
                ('/parameter_events', ParameterChange(f'/{event.target}', tuple(values.items())))
            )
        if self.true_model is not None:
            out.append(('plant/true_model', true_model_parts(*self.true_model(sample.t))))
        est = sample.estimate
        if est is not None and self.estimator_config is not None:
            out.append(('model', model_parts(est, self.estimator_config)))
            out.append(('estimator/health', health_parts(est)))
        diag = diagnostics_parts(self.controller, sample.model, manual=sample.manual)
        out.append(('controller/diagnostics', diag))
        if self.supervisor is not None:
            if sample.changes:
                changed, _ = parameter_values(self._specs, sample.changes)
                out.append(('/parameter_events', ParameterChange('/controller', tuple(changed))))
            out.append(('supervisor/performance', performance_parts(self.supervisor)))
            decisions = self.supervisor.decisions
            out += [
                ('supervisor/decision', decision_text(d)) for d in decisions[self._decisions :]
            ]
            self._decisions = len(decisions)
        return out

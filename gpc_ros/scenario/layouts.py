"""Message layouts (ROS-free: lists of floats with labels; the nodes pack them): the ``model``,
``estimator/health``, ``controller/diagnostics`` and ``supervisor/performance`` labels and
the functions that fill and read them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from gpc_ros.core.poly import Poly
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.supervision.supervisor import Supervisor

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

"""Scenario parameters of the soak: self-tuning GPC on every simulated plant.

Each entry is a ``{node: {parameter: value}}`` mapping for
:func:`gpc_ros.scenario.stack.build_stack`,
taken from the project's own scenario files where one exists (``ch5_self_tuning`` for the linear
processes of Table 5.1, ``demo_stirred_tank``, ``tanks_7_5_oh``) with the estimator orders of
each process and a repeating setpoint square wave so that every segment is excited.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.study_plants import LINEAR_ORDERS  # (na, nb), nb with the delay

PARAMS = Path(__file__).resolve().parents[1] / 'params'

U_LIMIT = 20.0
"""|u| limit of the linear processes' controller (a real actuator's range)."""

WIDE = 'C_time_varying_wide'
"""The time-varying Process C with the actuator range of the thesis' simulations (|u| <= 1e4,
in effect unlimited): the same loop, so that divergence under ``U_LIMIT`` can be told apart
from a loop or estimator that diverges by itself."""

WIDE_U_LIMIT = 1e4

PLANTS = (*LINEAR_ORDERS, WIDE, 'stirred_tank', 'tanks')

SEGMENT_CAPS: dict[str, int] = {'C_time_varying': 600, WIDE: 600}
"""Segment lengths: the time-varying Process C runs its Table 5.4 schedule (the unstable process
from sample 450 on) once per segment."""

UNSTABLE_FROM = 450
"""First sample of the unstable segment of Table 5.4."""

Params = dict[str, dict[str, object]]


def _square_wave(
    n_samples: int, ts: float, period: int, low: float, high: float
) -> tuple[list[float], list[float]]:
    times, values = [], []
    for k, start in enumerate(range(0, n_samples, period)):
        times.append(start * ts)
        values.append(high if k % 2 else low)
    return times, values


def soak_params(plant: str, n_samples: int, seed: int) -> Params:
    """The params of one soak segment of ``n_samples`` on ``plant`` with noise seed ``seed``."""
    if plant in LINEAR_ORDERS or plant == WIDE:
        process = 'C_time_varying' if plant == WIDE else plant
        params = copy.deepcopy(load_params_file(PARAMS / 'ch5_self_tuning.yaml'))
        na, nb = LINEAR_ORDERS[process]
        ts = 0.1 if plant == 'F' else 1.0
        params['plant'] = {'plant': process, 'noise_std': 0.01, 'seed': seed}
        for section in params.values():
            if 'sample_time_s' in section:
                section['sample_time_s'] = ts
        params['estimator'].update({'na': na, 'nb': nb, 'gain_sign': 0})
        limit = WIDE_U_LIMIT if plant == WIDE else U_LIMIT
        params['controller'].update({'limits.u_min': -limit, 'limits.u_max': limit})
        low, high, period = 0.0, 1.0, 100
    elif plant == 'stirred_tank':
        params = copy.deepcopy(load_params_file(PARAMS / 'demo_stirred_tank.yaml'))
        params['plant']['seed'] = seed
        ts = 8.0
        low, high, period = 35.0, 40.0, 75
    else:
        params = copy.deepcopy(load_params_file(PARAMS / 'tanks_7_5_oh.yaml'))
        params['plant']['seed'] = seed
        ts = 8.0
        low, high, period = 18.0, 16.0, 75
    times, values = _square_wave(n_samples, ts, period, low, high)
    params['scenario'] = {
        'duration_s': n_samples * ts,
        'setpoint_times_s': times,
        'setpoint_values': values,
        'events': [],
    }
    return params


def escape_sample(y: NDArray[np.float64], u_applied: NDArray[np.float64], u_max: float) -> int:
    """The first sample of the unstable segment of Table 5.4 at which no input with
    ``|u| <= u_max`` can keep the output bounded any more (-1: never), from the measured
    ``y`` and the applied ``u_applied`` (``u_applied[t]`` held over the step t -> t + 1).

    Notes
    -----
    With ``A = (1 - p q^-1) A'`` (``p`` = e^(1/3), the unstable pole) the filtered output
    ``z(t) = A'(q^-1) y(t)`` obeys ``z(t) = p z(t-1) + B(q^-1) u(t-1)``. It stays bounded only if
    ``zeta(t) = z(t) + sum_k p^-k [B u](t+k-1) = 0``; the inputs already applied give a known
    part of the sum and the future ones contribute at most ``|B(1/p)| u_max / (p - 1)``. So
    once ``|z(t) + known part| > |B(1/p)| u_max / (p - 1)`` the output diverges as ``p^t``
    whatever the controller does. The measured y carries the noise (0.01), which is small
    against the margin.
    """
    from plant_sim.linear import time_varying_c_segments  # noqa: PLC0415

    segment = time_varying_c_segments()[-1]
    A, B = np.asarray(segment.A, dtype=float), np.asarray(segment.B, dtype=float)
    poles = np.roots(A)
    p = float(poles[np.argmax(np.abs(poles))].real)
    a_rest = np.polydiv(A, np.array([1.0, -p]))[0]  # A' (same ascending layout as A)
    b_at = abs(float(sum(b * p**-i for i, b in enumerate(B))))
    bound = b_at * u_max / (p - 1.0)
    start = UNSTABLE_FROM + max(a_rest.size, B.size)
    for t in range(start, y.size):
        z = float(np.dot(a_rest, y[t - np.arange(a_rest.size)]))
        known = sum(
            p**-k * b * u_applied[t + k - 1 - i] for i, b in enumerate(B) for k in range(1, i + 1)
        )
        if abs(z + known) > bound:
            return t
    return -1

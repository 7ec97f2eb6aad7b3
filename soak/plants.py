"""Scenario parameters of the soak: self-tuning GPC on every simulated plant.

Each entry is a ``{node: {parameter: value}}`` mapping for :func:`gpc_ros.stack.build_stack`,
taken from the project's own scenario files where one exists (``ch5_self_tuning`` for the linear
processes of Table 5.1, ``demo_stirred_tank``, ``tanks_7_5_oh``) with the estimator orders of
each process and a repeating setpoint square wave so that every segment is excited.
"""

from __future__ import annotations

import copy
from pathlib import Path

from gpc_ros.stack import load_params_file

PARAMS = Path(__file__).resolve().parents[1] / 'params'

LINEAR_ORDERS: dict[str, tuple[int, int]] = {
    'A': (1, 1),
    'B': (2, 1),
    'C': (3, 2),
    'D': (2, 1),
    'E': (2, 2),
    'F': (1, 0),
    'C_time_varying': (3, 4),
}
"""(na, nb) of the estimated model of each linear process (nb includes the delay)."""

PLANTS = (*LINEAR_ORDERS, 'stirred_tank', 'tanks')

SEGMENT_CAPS: dict[str, int] = {'C_time_varying': 600}
"""Segment lengths: the time-varying Process C runs its Table 5.4 schedule (the unstable process
from sample 450 on) once per segment."""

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
    if plant in LINEAR_ORDERS:
        params = copy.deepcopy(load_params_file(PARAMS / 'ch5_self_tuning.yaml'))
        na, nb = LINEAR_ORDERS[plant]
        ts = 0.1 if plant == 'F' else 1.0
        params['plant'] = {'plant': plant, 'noise_std': 0.01, 'seed': seed}
        for section in params.values():
            if 'sample_time_s' in section:
                section['sample_time_s'] = ts
        params['estimator'].update({'na': na, 'nb': nb, 'gain_sign': 0})
        params['controller'].update({'limits.u_min': -20.0, 'limits.u_max': 20.0})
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

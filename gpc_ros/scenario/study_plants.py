"""The plants of the supervisor study (:mod:`gpc_ros.scenario.supervisor_study`): each one's
scenario (params set, run length, actuator range), its open-loop rise time (the study's τ63
target), its true or fitted model and the nominal closed loop of a design on it.

ROS-free; imports control, sim, supervision and scenario modules below the study."""

from __future__ import annotations

import copy
import functools
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gpc_ros.control.control_law import DesignError
from gpc_ros.control.gpc import design_gpc
from gpc_ros.core.poly import Poly, lfilter_ic, shift
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack
from gpc_ros.sim.analysis import closed_loop_poles
from gpc_ros.supervision import reach
from gpc_ros.supervision.reach import first_crossing as _first_crossing

__all__ = [
    'PLANTS',
    'fitted_model',
    'nominal_poles',
    'open_loop_tau63_s',
    'study_params',
    'true_models',
]

FloatArray = npt.NDArray[np.float64]
Scenario = dict[str, dict[str, object]]

PARAMS = Path(__file__).resolve().parents[2] / 'params'

PLANTS: tuple[str, ...] = (
    'A',
    'B',
    'C',
    'D',
    'E',
    'F',
    'C_time_varying',
    'stirred_tank',
    'stirred_tank_deflector',
    'tanks',
)
"""The study's plants: Table 5.1, Table 5.4, the stirred tank without and with the deflector
(7.1) and the interacting tanks (7.4)."""

LINEAR_ORDERS: dict[str, tuple[int, int]] = {
    'A': (1, 1),
    'B': (2, 1),
    'C': (3, 2),
    'D': (2, 1),
    'E': (2, 2),
    'F': (1, 0),
    'C_time_varying': (3, 4),
}
"""(na, nb) of the estimated model of each linear process (the soak's, nb includes the delay;
F's first-order model leaves Rohrs' high-frequency dynamics unmodelled on purpose)."""

UNSTABLE = ('D', 'C_time_varying')
"""Processes that are (or become, Table 5.4 from sample 450) open-loop unstable: their
estimator accepts an unstable A."""

U_LIMIT = 20.0
"""|u| limit of the linear processes (the soak's, a real actuator's range)."""

WIDE_U_LIMIT = 1e4
"""|u| limit of the time-varying Process C: the thesis' simulations' range, in effect none, so
that a divergence on its unstable segment is not the actuator's."""

N_SAMPLES: dict[str, int] = {'linear': 1000, 'stirred_tank': 1200, 'tanks': 1000}
"""Run lengths: 9 setpoint steps (linear, every 100 samples from 150), 19 (the demo's stirred
tank schedule, every 60 samples), 13 (the tanks, every 75 samples from 50)."""

# ------------------------------------------------------------------------------------------
# Scenarios


def _square_wave(
    n_samples: int, ts: float, *, first: int, period: int, low: float, high: float
) -> tuple[list[float], list[float]]:
    """Setpoint ``low`` from 0, then ``high``/``low`` alternately every ``period`` samples
    from ``first``."""
    times, values = [0.0], [low]
    for k, start in enumerate(range(first, n_samples, period)):
        times.append(start * ts)
        values.append(high if k % 2 == 0 else low)
    return times, values


def _linear_params(name: str, seed: int, n_samples: int) -> Scenario:
    base = load_params_file(PARAMS / 'supervisor_10_3.yaml')  # chapter 10's Process C loop
    na, nb = LINEAR_ORDERS[name]
    ts = 0.1 if name == 'F' else 1.0
    params = copy.deepcopy(base)
    params['/**'] = {'sample_time_s': ts}
    params['plant'] = {'plant': name, 'noise_std': 0.05, 'seed': seed}
    u_limit = WIDE_U_LIMIT if name == 'C_time_varying' else U_LIMIT
    params['controller'].update(
        {'sample_time_s': ts, 'limits.u_min': -u_limit, 'limits.u_max': u_limit}
    )
    params['estimator'] = {
        'sample_time_s': ts,
        'na': na,
        'nb': nb,
        'C_e': '(1 - 0.9q^-1)^2',
        'trace': 0.02,
        'gain_sign': 0,
        'require_stable_A': name not in UNSTABLE,
    }
    if name == 'D':
        # open-loop unstable: no open-loop start-up (it leaves |u| <= 20 within 40 samples),
        # and the soak's faster estimator (chapter 5's trace and C_e), which keeps up with it
        params['controller']['startup.n_samples'] = 0
        params['estimator'].update({'trace': 100.0, 'C_e': '(1 - 0.5q^-1)^3'})
    times, values = _square_wave(n_samples, ts, first=150, period=100, low=0.0, high=1.0)
    params['scenario'] = {
        'sample_time_s': ts,
        'duration_s': n_samples * ts,
        'setpoint_times_s': times,
        'setpoint_values': values,
        'events': [],
    }
    return params


def _stirred_tank_params(seed: int, n_samples: int, *, deflector: bool) -> Scenario:
    params = copy.deepcopy(load_params_file(PARAMS / 'demo_stirred_tank.yaml'))
    params['plant'].update({'seed': seed, 'deflector': deflector})
    params['scenario']['duration_s'] = n_samples * 8.0
    return params


def _tanks_params(seed: int, n_samples: int) -> Scenario:
    params = copy.deepcopy(load_params_file(PARAMS / 'tanks_7_5_oh.yaml'))
    params['plant']['seed'] = seed
    # the supervisor's regulatory knob is c1 of a first-order C_c (its default na = 1)
    params['controller']['C_c'] = '1 - 0.8q^-1'
    times, values = _square_wave(n_samples, 8.0, first=50, period=75, low=18.0, high=16.0)
    params['scenario'].update(
        {'duration_s': n_samples * 8.0, 'setpoint_times_s': times, 'setpoint_values': values}
    )
    return params


def study_params(
    plant: str,
    seed: int,
    *,
    n_samples: int | None = None,
    targets: tuple[float, float] | None = None,
) -> Scenario:
    """The scenario of ``plant`` with noise seed ``seed``; supervised with ``targets``
    ``(τ63 in s, variance)`` (every other supervisor setting its default), fixed without.

    Raises
    ------
    ValueError
        For an unknown plant (the message lists the study's plants) or a bad ``n_samples``.
    """
    if plant not in PLANTS:
        msg = f'plant: not in the study: {plant!r}; plants: {", ".join(PLANTS)}'
        raise ValueError(msg)
    if n_samples is not None and n_samples < 200:
        msg = f'n_samples: at least 200 (the tuner starts at 100), got {n_samples!r}'
        raise ValueError(msg)
    if plant in LINEAR_ORDERS:
        params = _linear_params(plant, seed, n_samples or N_SAMPLES['linear'])
    elif plant.startswith('stirred_tank'):
        params = _stirred_tank_params(
            seed,
            n_samples or N_SAMPLES['stirred_tank'],
            deflector=plant == 'stirred_tank_deflector',
        )
    else:
        params = _tanks_params(seed, n_samples or N_SAMPLES['tanks'])
    ts = float(params['/**']['sample_time_s'])  # type: ignore[arg-type]
    supervisor: dict[str, object] = {'enabled': targets is not None, 'sample_time_s': ts}
    if targets is not None:
        supervisor.update(
            {
                'servo_objective': 'rise_time',
                'rise_time_target_s': float(targets[0]),
                'regulatory_objective': 'variance',
                'variance_target': float(targets[1]),
            }
        )
    params['supervisor'] = supervisor
    return params


# ------------------------------------------------------------------------------------------
# What the plant is: its open-loop τ63 and its (true or fitted) model


def _linear_tau63_s(A: Poly, B: Poly, ts: float) -> float:
    roots = np.roots(A) if A.size > 1 else np.array([])
    if roots.size and np.max(np.abs(roots)) >= 1.0:  # open-loop unstable: no 63 % point
        return -ts / math.log(1.0 / float(np.max(np.abs(roots))))
    step = np.asarray(lfilter_ic(shift(B, 1), A, np.ones(reach.RESPONSE_SAMPLES)), dtype=float)
    return _first_crossing(step / step[-1]) * ts


def _scenario_plant(plant: str) -> tuple[Any, float, float]:
    """The noise-free simulated plant of a nonlinear study plant, its u0 and its step size."""
    params = study_params(plant, 0)
    section = dict(params['plant'])
    if plant.startswith('stirred_tank'):
        section.update({'noise_std_deflector_on_degC': 0.0, 'noise_std_deflector_off_degC': 0.0})
        du = 5.0
    else:
        section['noise_std_cm'] = 0.0
        du = 2.0
    shared = {'/**': params['/**'], 'controller': params['controller']}
    stack = build_stack({**shared, 'plant': section})
    first = stack.plant.reset()
    return stack.plant, float(first.u_applied), du


def _simulate(plant: Any, u: FloatArray) -> FloatArray:
    return np.array([plant.step(float(v)).y for v in u])


@functools.cache
def open_loop_tau63_s(plant: str) -> float:
    """The open-loop time constant of a study plant (s): the first 63 % crossing of a
    noise-free open-loop step (see the module docstring)."""
    if plant in LINEAR_ORDERS:
        stack = build_stack(study_params(plant, 0))
        A, B = stack.plant.true_model(0)
        return _linear_tau63_s(np.asarray(A), np.asarray(B), stack.sample_time_s)
    sim, u0, du = _scenario_plant(plant)
    settle, after = 100, 300
    y = _simulate(sim, np.r_[np.full(settle, u0), np.full(after, u0 + du)])
    y0 = float(np.mean(y[settle - 10 : settle]))
    r = (y[settle - 1 :] - y0) / (float(np.mean(y[-10:])) - y0)  # r[0]: y before the step acts
    return _first_crossing(r) * float(sim.sample_time_s)


def fitted_model(plant: str) -> tuple[Poly, Poly]:
    """An ARX(2, 3) model ``A y = B u(t-1)`` of a nonlinear study plant, least squares on a
    noise-free open-loop test (steps of ±du around u0, 40 samples each, after 100 at u0)."""
    sim, u0, du = _scenario_plant(plant)
    pattern = np.array([1, 1, -1, 1, -1, -1, 1, -1, 1, 1, -1, -1], dtype=float)
    u = np.r_[np.full(100, u0), np.repeat(u0 + du * pattern, 40)]
    y = _simulate(sim, u)
    # y(t) = -a1 y(t-1) - a2 y(t-2) + b0 u(t-1) + b1 u(t-2) + b2 u(t-3) + offset, t >= 100
    t = np.arange(100, u.size)
    phi = np.column_stack([-y[t - 1], -y[t - 2], u[t - 1], u[t - 2], u[t - 3], np.ones(t.size)])
    theta, *_ = np.linalg.lstsq(phi, y[t], rcond=None)
    return np.r_[1.0, theta[:2]], np.asarray(theta[2:5], dtype=float)


@functools.cache
def true_models(plant: str) -> list[tuple[Poly, Poly]]:
    """The plant's true model(s): every segment of a linear process, the ARX fit otherwise."""
    if plant not in LINEAR_ORDERS:
        return [fitted_model(plant)]
    stack = build_stack(study_params(plant, 0))
    segments = stack.plant.inner.config.segments
    return [(np.asarray(s.A), np.asarray(s.B)) for s in segments]


def nominal_poles(controller_config: Any, A: Poly, B: Poly) -> FloatArray:
    """|closed-loop poles| of the initial GPC settings designed on ``(A, B)`` and closed on it;
    ``[inf]`` when the design fails."""
    try:
        law = design_gpc(A, B, controller_config).law
    except (DesignError, ValueError, np.linalg.LinAlgError):
        return np.array([math.inf])
    return np.abs(closed_loop_poles(law, A, B))

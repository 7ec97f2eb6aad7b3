"""Issue 17 benchmark: the constrained GPC step (na = 2, nb = 1, N2 = 30, NU = 5).

Every row is one full adaptive step as the loop runs it: a new model from the estimator
(redesign), then the move, on a simulated plant. ``inactive``: limits set but never reached
(the unconstrained plan is checked and the law's own move kept); ``active``: a square-wave
setpoint far beyond what the amplitude and rate limits allow, so the QP is solved at every
sample with several limits active. The baselines run in the same process: the unconstrained
step, and the same constrained step with the QP solved by scipy's general solver (SLSQP).
The three GPC steps are timed in alternating batches (wall clock and this thread's CPU time),
so that the load of a shared machine falls on them alike.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.optimize

from benchmarks.bench_control import _models
from gpc_ros.control import gpc_controller as gpc_module
from gpc_ros.control.constrained_gpc import ConstrainedPlanner, GPCConstraints, PlanResult
from gpc_ros.control.gpc import GPCConfig
from gpc_ros.control.gpc_controller import GPCController

Row = dict[str, object]

CONFIG = GPCConfig(n1=1, n2=30, nu=5, lam=0.1, C_c=np.array([1.0, -0.8]))
INACTIVE = GPCConstraints(u_min=-1e3, u_max=1e3, du_max=1e3)
ACTIVE = GPCConstraints(u_min=-0.5, u_max=0.5, du_max=0.05)


class ScipyPlanner(ConstrainedPlanner):
    """The same planner with its QP solved by SLSQP (the general-solver baseline)."""

    def _solve_qp(  # noqa: PLR0917  (the signature it replaces)
        self,
        grad: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        fy: np.ndarray | None,
        x_unc: np.ndarray,
        first: float,
    ) -> PlanResult:
        nu = self.nu
        H, lower = self.H, np.tril(np.ones((nu, nu)))
        c = self.constraints
        u_lo, u_hi = lo[nu : 2 * nu], hi[nu : 2 * nu]  # the u rows (after the Δu bounds)
        cons = []
        if c.has_amplitude:
            cons = [
                {'type': 'ineq', 'fun': lambda x: lower @ x - u_lo, 'jac': lambda x: lower},
                {'type': 'ineq', 'fun': lambda x: u_hi - lower @ x, 'jac': lambda x: -lower},
            ]
        res = scipy.optimize.minimize(
            lambda x: 0.5 * x @ H @ x + grad @ x,
            np.clip(x_unc, -c.du_max, c.du_max),
            jac=lambda x: H @ x + grad,
            method='SLSQP',
            bounds=[(-c.du_max, c.du_max)] * nu,
            constraints=cons,
            options={'ftol': 1e-12, 'maxiter': 200},
        )
        x = np.asarray(res.x)
        du = self._limits.clip_first(float(x[0]), lo, hi)
        return PlanResult(du, tuple(x.tolist()), 'optimal', 0, predicted_first=first)


def _loop(ctrl: GPCController, *, w_amp: float, period: int) -> tuple[Callable[[], None], Any]:
    """One adaptive step per call on a plant that follows the model list."""
    models = _models(2, 1)
    st: dict[str, Any] = {'i': 0, 't': 0, 'y': [0.0, 0.0], 'u': [0.0, 0.0], 'plans': []}

    def step() -> None:
        i = st['i'] = (st['i'] + 1) % len(models)
        A, B = models[i]
        ctrl.set_model(A, B)
        t = st['t'] = st['t'] + 1
        w = w_amp if (t // period) % 2 else -w_amp
        u = ctrl.step(w, st['y'][0])
        st['plans'].append(ctrl.last_plan)
        st['u'] = [u, st['u'][0]]
        y = -A[1] * st['y'][0] - A[2] * st['y'][1] + B[0] * st['u'][0] + B[1] * st['u'][1]
        st['y'] = [y, st['y'][0]]

    return step, st


def _step(constraints: GPCConstraints | None, *, w_amp: float, period: int) -> Callable[[], None]:
    cfg = CONFIG if constraints is None else dataclasses.replace(CONFIG, constraints=constraints)
    step, _ = _loop(GPCController(cfg), w_amp=w_amp, period=period)
    return step


def _interleaved(
    steps: dict[str, Callable[[], None]], *, batch: int = 100, repeats: int = 31
) -> dict[str, tuple[float, float]]:
    """``(median wall s, median thread CPU s)`` per step: their batches alternate, so a
    change of the machine's load falls on every variant alike (the ratios are what count)."""
    for fn in steps.values():
        for _ in range(50):
            fn()
    wall: dict[str, list[float]] = {name: [] for name in steps}
    cpu: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(repeats):
        for name, fn in steps.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            for _ in range(batch):
                fn()
            cpu[name].append((time.thread_time() - c0) / batch)
            wall[name].append((time.perf_counter() - t0) / batch)
    return {n: (statistics.median(wall[n]), statistics.median(cpu[n])) for n in steps}


def _plans(constraints: GPCConstraints, *, w_amp: float, period: int) -> list[PlanResult]:
    step, st = _loop(
        GPCController(dataclasses.replace(CONFIG, constraints=constraints)),
        w_amp=w_amp,
        period=period,
    )
    for _ in range(400):
        step()
    return [p for p in st['plans'] if p is not None]


def run() -> list[Row]:
    name = '(na=2, nb=1, N2=30, NU=5)'
    times = _interleaved(
        {
            'unconstrained': _step(None, w_amp=1.0, period=40),
            'inactive': _step(INACTIVE, w_amp=1.0, period=40),
            'active': _step(ACTIVE, w_amp=5.0, period=40),
        }
    )
    unconstrained, inactive, active = (
        times[k][0] for k in ('unconstrained', 'inactive', 'active')
    )
    namespace = vars(gpc_module)  # the controller builds its planner by this name
    original = namespace['ConstrainedPlanner']
    namespace['ConstrainedPlanner'] = ScipyPlanner  # (a new design every sample: every step)
    try:
        scipy_step = _step(ACTIVE, w_amp=5.0, period=40)
        scipy_active = _interleaved({'scipy': scipy_step}, repeats=7)['scipy'][0]
    finally:
        namespace['ConstrainedPlanner'] = original
    plans = _plans(ACTIVE, w_amp=5.0, period=40)
    solved = [p for p in plans if p.status != 'unconstrained']
    cpu = {f'cpu us {k}': v[1] * 1e6 for k, v in times.items()}
    cpu['cpu ratio inactive/unconstrained'] = times['inactive'][1] / times['unconstrained'][1]
    detail = {
        **cpu,
        'unconstrained step us': unconstrained * 1e6,
        'share of samples with a QP': len(solved) / max(len(plans), 1),
        'median active limits': statistics.median([p.active for p in solved]) if solved else 0,
        'max active limits': max((p.active for p in solved), default=0),
        'median DAQP iterations': statistics.median([p.iterations for p in solved])
        if solved
        else 0,
        'fallbacks': sum(p.status == 'fallback' for p in plans),
    }
    return [
        {
            'name': f'constrained GPC step, limits inactive {name}',
            'value': inactive * 1e6,
            'unit': 'us',
            'baseline': unconstrained * 1e6,
            'baseline_name': 'the unconstrained GPC step',
            'goal': '<= 1.5x the unconstrained step (ratio >= 0.67)',
            'detail': cpu,
        },
        {
            'name': f'constrained GPC step, limits active {name}',
            'value': active * 1e6,
            'unit': 'us',
            'baseline': scipy_active * 1e6,
            'baseline_name': 'the same step, QP by scipy SLSQP',
            'goal': '< 200 us',
            'detail': detail,
        },
    ]

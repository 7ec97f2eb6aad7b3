"""Issue 3 benchmark: in-process simulator throughput and the cost of one estimator update.

The simulated loop is self-tuning GPC (RLS na = 2, nb = 2, DMF N2 = 10, NU = 3) on Process C.
The baseline is the same loop written the straightforward way: a numpy plant, the reference
GPC design of :mod:`benchmarks.reference_gpc` and a numpy constant-trace RLS update
(:func:`reference_rls_update`).
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt

from benchmarks.reference_gpc import reference_design, reference_move
from benchmarks.timing import median_seconds
from gpc_ros.control.gpc import GPCController, preset
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.sim.simulator import ClosedLoop, Schedule
from plant_sim.linear import make_linear_process, table_5_1_model

Row = dict[str, object]
FloatArray = npt.NDArray[np.float64]

NA, NB = 2, 2
N_SAMPLES = 2000
P_DMF = np.array([1.0, -0.8])
C_C = np.array([1.0, -1.6, 0.64])
TRACE = 1.0


def _setpoints() -> tuple[tuple[int, float], ...]:
    return tuple((k, float(k // 50 % 2)) for k in range(0, N_SAMPLES, 50))


def _ours() -> float:
    """Seconds for one N_SAMPLES run of the in-process simulator."""
    config = preset('dmf', na=NA, nb=NB, n2=10, P=P_DMF, C_c=C_C)
    estimator = RecursiveEstimator(EstimatorConfig(na=NA, nb=NB, trace=TRACE))
    loop = ClosedLoop(make_linear_process('C'), GPCController(config), estimator=estimator)
    schedule = Schedule(N_SAMPLES, _setpoints())
    start = time.perf_counter()
    loop.run(schedule)
    return time.perf_counter() - start


def reference_rls_update(
    theta: FloatArray, P: FloatArray, phi: FloatArray, y: float, trace: float
) -> tuple[FloatArray, FloatArray]:
    """Constant-trace RLS with numpy matrices (digest 1.10)."""
    Pphi = P @ phi  # P(t-1) φ
    denom = 1.0 + phi @ Pphi  # 1 + φᵀPφ
    theta = theta + Pphi * ((y - theta @ phi) / denom)  # θ(t) = θ(t-1) + K ε
    P_bar = P - np.outer(Pphi, Pphi) / denom  # P̄(t)
    mu = min(1.0, max(0.5, float(np.trace(P_bar)) / trace))  # μ = tr P̄ / tr_0
    return theta, P_bar / mu


def _reference() -> float:
    """Seconds for the same run written straightforwardly with numpy."""
    A, B = table_5_1_model('C')
    w_all = Schedule(N_SAMPLES, _setpoints()).setpoint_array()
    n_theta = NA + NB + 1
    theta = np.zeros(n_theta)
    theta[NA] = 1.0
    P = np.eye(n_theta) * (TRACE / n_theta)
    yh, uh = np.zeros(A.size), np.zeros(B.size + 1)  # plant histories, newest first
    dyh, duh = np.zeros(NA), np.zeros(NB + 1)  # Δy(t-1..), Δu(t-1..)
    hist_w, hist_y, hist_du = np.zeros(16), np.zeros(16), np.zeros(16)
    y_prev = u_prev = 0.0
    start = time.perf_counter()
    for t in range(N_SAMPLES):
        y = float(yh[0])
        dy = y - y_prev
        phi = np.concatenate([-dyh, duh])
        theta, P = reference_rls_update(theta, P, phi, dy, TRACE)
        dyh = np.roll(dyh, 1)
        dyh[0] = dy
        y_prev = y
        A_hat = np.concatenate([[1.0], theta[:NA]])
        B_hat = theta[NA:]
        hist_w, hist_y = np.roll(hist_w, 1), np.roll(hist_y, 1)
        hist_w[0], hist_y[0] = w_all[t], y
        try:
            law = reference_design(
                A_hat, B_hat, C=C_C, P=P_DMF / P_DMF.sum(), n1=1, n2=10, nu=NA + 1, lam=0.0
            )
            du = reference_move(law, hist_w, hist_y, hist_du)
        except (np.linalg.LinAlgError, ValueError):
            du = 0.0
        u = u_prev + du
        hist_du = np.roll(hist_du, 1)
        hist_du[0] = du
        duh = np.roll(duh, 1)
        duh[0] = u - u_prev
        u_prev = u
        uh = np.roll(uh, 1)
        uh[0] = u
        y_next = -A[1:] @ yh[: A.size - 1] + B @ uh[: B.size]  # A y(t+1) = B u(t)
        yh = np.roll(yh, 1)
        yh[0] = y_next
    return time.perf_counter() - start


def _estimator_rows() -> list[Row]:
    rng = np.random.default_rng(2)
    u_seq = rng.standard_normal(1024)
    y_seq = np.cumsum(rng.standard_normal(1024)) * 0.1
    estimator = RecursiveEstimator(EstimatorConfig(na=NA, nb=NB, trace=TRACE))
    state = {'i': 0}

    def ours() -> None:
        i = state['i'] = (state['i'] + 1) % u_seq.size
        estimator.update(float(u_seq[i]), float(y_seq[i]))

    n_theta = NA + NB + 1
    ref = {'theta': np.zeros(n_theta), 'P': np.eye(n_theta) * (TRACE / n_theta)}
    phis = rng.standard_normal((1024, n_theta))

    def reference() -> None:
        i = state['i'] = (state['i'] + 1) % u_seq.size
        ref['theta'], ref['P'] = reference_rls_update(
            ref['theta'], ref['P'], phis[i], float(y_seq[i]), TRACE
        )

    return [
        {
            'name': f'estimator update (RLS constant trace, na={NA}, nb={NB})',
            'value': median_seconds(ours) * 1e6,
            'unit': 'us',
            'baseline': median_seconds(reference) * 1e6,
            'baseline_name': 'numpy RLS (matrix products, no filtering, no supervisor)',
            'goal': '-',
        }
    ]


def run() -> list[Row]:
    ours = median_seconds(_ours, batch=1, repeats=5)
    ref = median_seconds(_reference, batch=1, repeats=3)
    rows: list[Row] = [
        {
            'name': f'simulator, self-tuning GPC DMF on Process C (na={NA}, nb={NB})',
            'value': N_SAMPLES / ours,
            'unit': 'samples/s',
            'baseline': N_SAMPLES / ref,
            'baseline_name': 'numpy plant + reference_gpc design + numpy RLS',
            'goal': '>= 10000 samples/s',
        }
    ]
    rows.extend(_estimator_rows())
    return rows


if __name__ == '__main__':
    for row in run():
        print(row)

"""Issue 2 benchmark: one full adaptive control step (redesign from a new model + the move)."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.reference_gpc import reference_design, reference_move
from benchmarks.timing import median_seconds
from gpc_ros.control.gpc import GPCConfig, GPCController
from gpc_ros.control.pole_placement import PPConfig, PPController
from gpc_ros.core.poly import Poly

Row = dict[str, object]


def _models(na: int, nb: int, count: int = 64) -> list[tuple[Poly, Poly]]:
    """Slightly different stable models, as an estimator would deliver them sample by sample."""
    rng = np.random.default_rng(1)
    out = []
    for _ in range(count):
        poles = rng.uniform(0.3, 0.9, na)
        A = np.asarray(np.poly(poles), dtype=np.float64)
        B = rng.uniform(0.05, 0.2, nb + 1)
        out.append((A, B))
    return out


def _adaptive_step(ctrl: GPCController | PPController, models: list[tuple[Poly, Poly]]) -> Any:
    """One full adaptive step per call: a new model from the list (redesign), then the move."""
    state = {'i': 0}

    def step() -> None:
        i = state['i'] = (state['i'] + 1) % len(models)
        ctrl.set_model(*models[i])
        ctrl.step(1.0, 0.5)

    return step


def _gpc_step(config: GPCConfig, na: int, nb: int) -> tuple[float, float]:
    models = _models(na, nb)
    ours = _adaptive_step(GPCController(config), models)
    state = {'i': 0}

    hist = np.zeros(64)

    def reference() -> None:
        i = state['i'] = (state['i'] + 1) % len(models)
        A, B = models[i]
        law = reference_design(
            A,
            B,
            C=config.C_c,
            P=config.P_normalised,
            n1=config.n1,
            n2=config.n2,
            nu=config.nu,
            lam=config.lam,
        )
        reference_move(law, hist + 1.0, hist + 0.5, hist)

    return median_seconds(ours), median_seconds(reference)


def run() -> list[Row]:
    rows: list[Row] = []
    cases = [
        ('GPC OH step (na=1, nb=0, N2=10)', GPCConfig(n2=10), 1, 0),
        (
            'GPC DMF step (na=2, nb=2, N2=10, NU=3)',
            GPCConfig(n2=10, nu=3, P=np.array([1.0, -0.8]), C_c=np.array([1.0, -1.6, 0.64])),
            2,
            2,
        ),
    ]
    for name, cfg, na, nb in cases:
        ours, ref = _gpc_step(cfg, na, nb)
        rows.append(
            {
                'name': name,
                'value': ours * 1e6,
                'unit': 'us',
                'baseline': ref * 1e6,
                'baseline_name': 'numpy, one Diophantine per horizon',
                'goal': '< 50 us',
            }
        )
    # Design cost against N2 (goal: linear).
    n2s = [10, 20, 40, 80, 160]
    times = [_gpc_step(GPCConfig(n2=n), 1, 0)[0] for n in n2s]
    slope = float(np.polyfit(np.log(n2s), np.log(times), 1)[0])
    rows.append(
        {
            'name': 'GPC OH step cost exponent in N2 (10..160)',
            'value': slope,
            'unit': 'log-log slope',
            'baseline': 1.0,
            'baseline_name': 'linear',
            'goal': '<= 1.1 (linear)',
            'detail': {str(n): t * 1e6 for n, t in zip(n2s, times, strict=True)},
        }
    )
    rows.extend(_pp_pid_rows())
    return rows


def _pp_pid_rows() -> list[Row]:
    from benchmarks.reference_pp import reference_pp_design
    from gpc_ros.control.pid import PIDConfig, PIDController

    models = _models(1, 6)
    cfg = PPConfig(P=np.array([1.0, -0.8]), C_c=np.array([1.0, -0.8]))
    ours = _adaptive_step(PPController(cfg), models)
    state = {'i': 0}

    hist = np.zeros(64)

    def reference() -> None:
        i = state['i'] = (state['i'] + 1) % len(models)
        law = reference_pp_design(*models[i], P=cfg.P, C=cfg.C_c)
        reference_move(law, hist + 1.0, hist + 0.5, hist)

    rows: list[Row] = [
        {
            'name': 'PP step (na=1, nb=6)',
            'value': median_seconds(ours) * 1e6,
            'unit': 'us',
            'baseline': median_seconds(reference) * 1e6,
            'baseline_name': 'numpy Sylvester + np.linalg.inv',
            'goal': '< 50 us',
        }
    ]
    pid = PIDController(PIDConfig(K_c=1.0, tau_i_s=10.0, tau_d_s=1.0, sample_time_s=1.0))
    law = pid.law

    def pid_ref() -> None:
        reference_move(law, hist + 1.0, hist + 0.5, hist)

    rows.append(
        {
            'name': 'PID step',
            'value': median_seconds(lambda: pid.step(1.0, 0.5)) * 1e6,
            'unit': 'us',
            'baseline': median_seconds(pid_ref) * 1e6,
            'baseline_name': 'numpy dot products',
            'goal': '-',
        }
    )
    return rows

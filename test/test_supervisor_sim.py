"""Thesis 10.3: the performance tuner on Process C in simulation (Figs 10.3-10.6).

Set-up as in 10.3 (digest 2.8): Process C simulated as ``A y = B u(t-1) + d_u + A v``
(10.3.1), ``σ_v = 0.05``, input steps d_u = 0.02 from 40 to 80 samples after each upward
setpoint change; first-order model (na = 1, nb = 0) by constant-trace RLS, trace 0.02,
``C_e = (1 - 0.9q^-1)^2``; 25-sample open-loop start-up (u switched 1/0 every 5 samples,
7.2.3); tuner from sample 100, 20-sample servo windows, regulatory knob every 30 samples.

Not given by the thesis, chosen here: the setpoints (square wave 0 -> 1 -> 0, one change
every 100 samples, the first at sample 150 so that the regulatory knob has acted twice
before the first setpoint step: with C_c = 1 - 0.8q^-1 and N2 = 5 the adaptive loop diverges
within 20 samples of a step, see test_initial_settings_diverge_without_supervision), the
filter constants λ_um = λ_uv = 0.5 ("< 0.9"), the run length 4000 samples, and judging the
result on the second half of the run.

Tolerances: servo and variance targets are met when the *median* of the measurements of the
second half lies within ±25 % of the target. Single measurements scatter by about ±40 %
(noise σ = 0.05 over 20-sample windows; S_u² over 30 samples), and the tuner with k = 1
follows each of them, so a per-measurement tolerance would test the noise, not the tuner.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.optimize import brentq

from gpc_ros.analysis import closed_loop, transfer_functions
from gpc_ros.contracts import PlantSample
from gpc_ros.estimation import EstimatorConfig, RecursiveEstimator
from gpc_ros.gpc import GPCController, design_gpc, preset
from gpc_ros.pole_placement import PPConfig, PPController, design_pp
from gpc_ros.poly import zoh_discretize
from gpc_ros.simulator import ClosedLoop, Record, Schedule, StartupSequence
from gpc_ros.supervisor import Supervisor, SupervisorConfig

A_C, B_C = zoh_discretize([1.0], [15.0, 23.0, 9.0, 1.0], 1.0)  # Process C (Table 5.1)
N = 4000
STARTUP = StartupSequence(levels=(1.0, 0.0), period=5, n_samples=25)


class ProcessC:
    """``A y(t) = B u(t-1) + d_u(t) + A v(t)`` (10.3.1); local stand-in for plant_sim."""

    def __init__(self, d_u: np.ndarray, *, sigma: float = 0.05, seed: int = 0) -> None:
        self.d_u, self.sigma, self.seed = d_u, sigma, seed

    @property
    def sample_time_s(self) -> float:
        return 1.0

    def reset(self) -> PlantSample:
        self.rng = np.random.default_rng(self.seed)
        self.x, self.u, self.t = [0.0] * 4, [0.0] * 4, 0
        return PlantSample(y=self.sigma * self.rng.standard_normal(), u_applied=0.0)

    def step(self, u: float) -> PlantSample:
        self.u = [u, *self.u[:-1]]
        self.t += 1
        d = float(self.d_u[self.t]) if self.t < self.d_u.size else 0.0
        x = sum(b * self.u[i] for i, b in enumerate(B_C)) + d
        x -= sum(A_C[i] * self.x[i - 1] for i in range(1, A_C.size))
        self.x = [x, *self.x[:-1]]
        return PlantSample(y=x + self.sigma * self.rng.standard_normal(), u_applied=u)


def scenario(n: int = N, first: int = 150) -> tuple[Schedule, np.ndarray]:
    setpoints, d_u = [(0, 0.0)], np.zeros(n + 1)
    for i, t in enumerate(range(first, n, 100)):
        up = i % 2 == 0
        setpoints.append((t, 1.0 if up else 0.0))
        if up:
            d_u[t + 40 : t + 80] = 0.02
    return Schedule(n_samples=n, setpoints=setpoints), d_u


def estimator() -> RecursiveEstimator:
    return RecursiveEstimator(EstimatorConfig(na=1, nb=0, C_e=(1.0, -1.8, 0.81), trace=0.02))


def run(
    controller: str,
    *,
    objective: str = 'rise_time',
    seed: int = 0,
    model: tuple[np.ndarray, np.ndarray] | None = None,
    **extra: Any,
) -> tuple[Supervisor, Record]:
    """One 10.3 run; ``model`` fixes the model (no estimator), ``extra`` sets the supervisor."""
    schedule, d_u = scenario()
    cc: Any
    ctrl: Any
    if controller == 'oh':
        cc = preset('oh', na=1, nb=0, n2=5, C_c=np.array([1.0, -0.8]))
        ctrl, knob = GPCController(cc), 'n2'
    else:
        cc = PPConfig(P=np.array([1.0, -0.8]), C_c=np.array([1.0, -0.8]))
        ctrl, knob = PPController(cc), 'tau_p'
    spec: dict[str, Any] = (
        {'rise_time_target_s': 6.0}
        if objective == 'rise_time'
        else {'servo_objective': 'min_rise_time', 'overshoot_limit': 0.2}
    )
    cfg = SupervisorConfig(
        servo_knob=knob,  # type: ignore[arg-type]
        variance_target=0.01,
        monitor_start_sample=25,
        **spec,
        **extra,
    )
    sup = Supervisor(cfg, cc)
    if model is None:
        loop = ClosedLoop(
            ProcessC(d_u, seed=seed), ctrl, estimator=estimator(), supervisor=sup, startup=STARTUP
        )
    else:
        loop = ClosedLoop(
            ProcessC(d_u, seed=seed), ctrl, model=model, supervisor=sup, startup=STARTUP
        )
    return sup, loop.run(schedule)


def second_half(sup: Supervisor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ms = [m for m in sup.servo_measurements if m.sample > N // 2]
    window = sup.config.servo_window * sup.config.sample_time_s
    rise = np.array([min(m.rise_time_s, window) for m in ms])  # not reached: the window
    over = np.array([m.overshoot for m in ms])
    var = np.array([v for t, v in sup.variance_measurements if t > N // 2])
    return rise, over, var


def test_initial_settings_diverge_without_supervision() -> None:
    """Why the first setpoint step comes at 150: N2 = 5, C_c = 1 - 0.8q^-1 diverge here.

    The thesis calls these settings oscillatory (Fig 10.3). With the project's estimator the
    first-order estimate drifts toward an integrator (a1 -> -1) under the oscillation and b0
    collapses, after which the loop diverges; the thesis' estimator evidently did not.
    """
    schedule, d_u = scenario(400, first=100)
    cc = preset('oh', na=1, nb=0, n2=5, C_c=np.array([1.0, -0.8]))
    rec = ClosedLoop(ProcessC(d_u), GPCController(cc), estimator=estimator(), startup=STARTUP).run(
        schedule
    )
    assert np.nanmax(np.abs(rec.y)) > 100.0


def test_gpc_oh_meets_rise_time_and_variance_targets() -> None:
    """Fig 10.3: from N2 = 5, C_c = 1 - 0.8q^-1 to τ63 = 6 samples and S_u² = 0.01.

    Measured (seed 0): median τ63 5.3 samples, median S_u² 0.0098, final N2 17, c1 0.82;
    the instability monitor detuned the loop 3 times (the first right after the first step).
    """
    sup, rec = run('oh')
    rise, _, var = second_half(sup)
    assert np.median(rise) == pytest.approx(6.0, rel=0.25)
    assert np.median(var) == pytest.approx(0.01, rel=0.25)
    assert sup.state.servo_knob > 5  # N2 increased, as in Fig 10.3d
    assert np.abs(rec.y[N // 2 :]).max() < 3.0


def test_pp_detunes_beyond_the_model_free_pole() -> None:
    """Fig 10.5: PP from p1 = c1 = 0.8 with τ63 = 6 samples and S_u² = 0.01.

    The model-free design would use p1 = e^{-1/6} = 0.846; the tuner detunes beyond it
    because of the mismatch, as the thesis reports. Measured (seed 0): median τ63 4.98,
    median S_u² 0.0101, median p1 of the servo adjustments of the second half 0.902 (the
    thesis 0.87, see the next test); 7 detunes by the instability monitor.
    """
    sup, _ = run('pp')
    rise, _, var = second_half(sup)
    assert np.median(rise) == pytest.approx(6.0, rel=0.25)
    assert np.median(var) == pytest.approx(0.01, rel=0.25)
    p1 = np.array([-d.changes['P'][1] for d in sup.decisions if d.kind == 'servo'])
    p1 = p1[len(p1) // 2 :]
    assert np.median(p1) > math.exp(-1 / 6)


def _pp_tau63(p1: float, c1: float, model: tuple[np.ndarray, np.ndarray]) -> float:
    """τ63 (samples from the setpoint step, interpolated) of PP on the true Process C."""
    law = design_pp(*model, PPConfig(P=np.array([1.0, -p1]), C_c=np.array([1.0, -c1]))).law
    y = transfer_functions(law, A_C, B_C).servo.step(200)
    i = int(np.nonzero(y >= 0.63)[0][0])
    return float(i - 1 + (0.63 - y[i - 1]) / (y[i] - y[i - 1]))


def test_pp_pole_needed_for_six_samples_matches_thesis() -> None:
    """The p1 *necessary* for τ63 = 6 (10.3.2) on the converged model is the thesis' 0.87.

    τ63 counts from the setpoint step sample, so that the model-free design e^{-1/6} gives
    exactly 6 (y(k) = 1 - p1^k from k = 1: the q^-1 of the process). On the true plant with
    the converged first-order estimate (second-half means of 4 seeds: a1 -0.980 .. -0.989,
    b0 0.065-0.067) and c1 in 0.8-0.95, bisection gives p1 = 0.878-0.895. Tolerance ±0.03:
    half the gap between 0.87 and e^{-1/6} plus the ±0.02 reading accuracy of the figure.
    """
    p1 = brentq(lambda p: _pp_tau63(p, 0.9, MODEL_C) - 6.0, 0.8, 0.95)
    assert p1 == pytest.approx(0.87, abs=0.03)
    assert p1 > math.exp(-1 / 6) + 0.02


@pytest.mark.xfail(
    strict=True,
    reason='the tuner settles above the necessary pole: median p1 of the second half 0.90-0.92 '
    '(4 seeds) against 0.885-0.89 needed; 9-13 monitor detunes per run reset p1 to 0.98 and '
    'the retightening from there, plus windows whose 63 % is not reached (counted as 20, a '
    'halving of τ_p), weigh the median upward',
)
def test_pp_final_pole_matches_thesis() -> None:
    """±0.03 around 0.87: half the gap between the thesis value and e^{-1/6} = 0.846 plus the
    ±0.02 reading accuracy of the value from the thesis text/figure."""
    sup, _ = run('pp')
    p1 = np.array([-d.changes['P'][1] for d in sup.decisions if d.kind == 'servo'])
    assert np.median(p1[len(p1) // 2 :]) == pytest.approx(0.87, abs=0.03)


# -- the overshoot objective (10.2.1.1 (i), Fig 10.4) ------------------------------------
#
# The first-order estimate converges to about A = 1 - 0.98q^-1, B = 0.066 (second half of the
# runs above). On the true Process C that model gives, by gpc_ros.analysis (poles of
# T A Δ + q^-1 B S, servo step response):
#
#     c1 = 0.8:  N2 = 7: 47 %, |pole| 0.999;  8: 30 %;  9: 21 %, 0.981;  10: 14 %;  12: 6 %
#     c1 = 0.95: N2 = 4: 51 %, |pole| 0.972;  6: 26 %;  7: 18 %, 0.963;  8: 11 %;  10: 0 %
#
# so 20 % is reachable with a stable loop. Two things stop the tuner from getting there:
# (1) the tuner gain: the overshoot changes by ~0.1 per unit of N2 near N2 = 9 (~1 per unit
#     relative change), so (10.2.2) with k = 1 returns 5 times the overshoot error: every
#     adjustment overshoots the fixed point ~4 times over (a zero overshoot halves N2,
#     12 -> 6, straight past the boundary). overshoot_gain = 0.25 converges.
# (2) the adaptive loop: with the estimator running, N2 <= 9 (c1 = 0.95), N2 <= 12 (c1 = 0.9)
#     and every N2 <= 14 for c1 <= 0.85 diverge after a while from a converged start (b0 of
#     the estimate drifts down in regulation, 0.066 -> 0.034, then a setpoint step kicks the
#     loop into a growing oscillation); the fastest adaptive loop that stays stable on all of
#     3 seeds is N2 = 10, c1 = 0.95 with 6-14 % (fitted). The instability monitor catches
#     each divergence correctly, and the tuner restarts from the safe end.

MODEL_C = (np.array([1.0, -0.98]), np.array([0.066]))  # the converged first-order estimate


def _overshoot_of(n2: int, c1: float) -> tuple[float, float]:
    law = design_gpc(*MODEL_C, preset('oh', na=1, nb=0, n2=n2, C_c=np.array([1.0, -c1]))).law
    pole = closed_loop(law, A_C, B_C).max_abs_pole
    y = transfer_functions(law, A_C, B_C).servo.step(200)
    return max(0.0, float(y.max()) - 1.0), pole


def test_twenty_percent_overshoot_is_reachable_stably_with_the_converged_model() -> None:
    """The analysis numbers above: 20 % lies between N2 = 8 and 10 (c1 = 0.8) and between
    6 and 8 (c1 = 0.95), with every pole inside the unit circle."""
    for c1, (lo, hi) in ((0.8, (8, 10)), (0.95, (6, 8))):
        (ov_lo, pole_lo), (ov_hi, _) = _overshoot_of(lo, c1), _overshoot_of(hi, c1)
        assert ov_lo > 0.2 > ov_hi
        assert pole_lo < 0.99


def test_overshoot_objective_meets_its_limit_on_the_converged_model() -> None:
    """With the model fixed at the converged estimate the tuner ends at the limit (EXACT-like).

    overshoot_gain = 0.25: median 0.18-0.21 over 3 seeds, quartiles 0.15-0.25, N2 7 ± 1;
    k = 1: median 0.12-0.18 with quartiles 0.02-0.37 and N2 jumping 4-14 (seed 0 here).
    S_u² ends at 0.015-0.016 with c1 at its bound 0.95: at 20 % overshoot the variance
    target 0.01 is not reachable within c1 <= 0.95, the two targets conflict here.
    """
    tuned, _ = run('oh', objective='overshoot', model=MODEL_C, overshoot_gain=0.25)
    _, over, _ = second_half(tuned)
    assert np.median(over) == pytest.approx(0.2, abs=0.05)
    q25, q75 = np.percentile(over, [25, 75])
    rough, _ = run('oh', objective='overshoot', model=MODEL_C)
    _, over_k1, _ = second_half(rough)
    r25, r75 = np.percentile(over_k1, [25, 75])
    assert q75 - q25 < 0.15 < r75 - r25


@pytest.mark.xfail(
    strict=True,
    reason='adaptive loop unstable before 20 %: with the estimator running, the b0 estimate '
    'drifts down for N2 <= 9 at c1 = 0.95 (all N2 <= 14 at c1 <= 0.85) and the loop diverges; '
    'each divergence is detuned by the monitor, so the median overshoot is 0 (4 seeds)',
)
def test_gpc_oh_overshoot_objective() -> None:
    """Fig 10.4: fastest response with overshoot <= 20 %: the median overshoot of the second
    half within 0.2 ± 0.05 (the fitted overshoot's noise RMS is 0.024, test_supervisor)."""
    sup, _ = run('oh', objective='overshoot', overshoot_gain=0.25)
    _, over, _ = second_half(sup)
    assert np.median(over) == pytest.approx(0.2, abs=0.05)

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
result on the second half of the run. The local supervisor's safety nets, proposed in 10.1.2
and configured here: the estimator's realism checks (positive gain within a decade of 1,
stable A; 10.1.2.2, see :func:`estimator`), incremental detuning by the instability monitor
(``detune_step`` 0.5: N2, τ_p and τ_c x1.5 per detection, 10.1.2.1 L3825) and its
``du_floor`` 0.3 (|Δu| of about three times the mean |Δu| of u at the variance target, σ_u =
0.1, is noise, not a growing oscillation; with the default 0.1 the monitor detuned a steady
loop on its noise); ``settle_before_level`` as in test_supervisor_sth (fewer detunes of PP
on slow responses: 2-5 per run instead of 5-15).

Tolerances: servo and variance targets are met when the *median* of the measurements of the
second half lies within ±25 % of the target. Single measurements scatter by about ±40 %
(noise σ = 0.05 over 20-sample windows; S_u² over 30 samples), and the tuner with k = 1
follows each of them, so a per-measurement tolerance would test the noise, not the tuner.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Any

import numpy as np
import pytest
from scipy.optimize import brentq

from gpc_ros.control.gpc import design_gpc
from gpc_ros.control.gpc_controller import GPCController
from gpc_ros.control.gpc_tuning import preset
from gpc_ros.control.pole_placement import PPConfig, PPController, design_pp
from gpc_ros.core.contracts import PlantSample
from gpc_ros.core.poly import zoh_discretize
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.sim.analysis import closed_loop, transfer_functions
from gpc_ros.sim.simulator import ClosedLoop, Record, Schedule, StartupSequence
from gpc_ros.supervision.config import SupervisorConfig
from gpc_ros.supervision.supervisor import Supervisor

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


def estimator(*, checked: bool = True) -> RecursiveEstimator:
    """Constant-trace RLS of 10.3; ``checked``: the parameter-estimation supervisor's checks.

    10.1.2.2 (L3835): "check if the gain and poles of the discrete-time process model are
    realistic". Process C is open-loop stable with a gain of 1, which the pre-tune test of the
    global supervisor establishes (10.1.1, L3777), so an update to ``B(1)/A(1) <= 0``, to a
    static gain more than a decade away from 1 or to ``|a1| >= 1`` is rejected
    (``gain_sign = 1``, ``gain_min = 0.1``, ``gain_max = 10``, ``require_stable_A``). Without
    the checks the first-order estimate drifts through a1 = -1 during the bursts of the
    adaptive loop (a1 -1.02 .. -3.7 in seed 0), after which the controller sees a negative
    gain; without the gain range b0 collapses toward 0 in a burst (OH, seed 4 of 10 diverged).
    """
    extra: dict[str, Any] = (
        {'gain_sign': 1, 'gain_min': 0.1, 'gain_max': 10.0, 'require_stable_A': True}
        if checked
        else {}
    )
    return RecursiveEstimator(
        EstimatorConfig(na=1, nb=0, C_e=(1.0, -1.8, 0.81), trace=0.02, **extra)
    )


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
    settings: dict[str, Any] = {
        'detune_step': 0.5,
        'du_floor': 0.3,
        'settle_before_level': True,
        **spec,
        **extra,
    }
    cfg = SupervisorConfig(
        servo_knob=knob,  # type: ignore[arg-type]
        variance_target=0.01,
        monitor_start_sample=25,
        **settings,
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


@functools.cache
def adaptive(controller: str, objective: str, seed: int) -> tuple[Supervisor, Record]:
    """A self-tuning run of :func:`run` (cached: several tests read the same runs)."""
    extra: dict[str, Any] = {'overshoot_gain': 0.25} if objective == 'overshoot' else {}
    return run(controller, objective=objective, seed=seed, **extra)


SEEDS = (0, 1, 2, 3)


def second_half(sup: Supervisor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ms = [m for m in sup.servo_measurements if m.sample > N // 2]
    window = sup.config.window * sup.config.sample_time_s
    rise = np.array([min(m.rise_time_s, window) for m in ms])  # not reached: the window
    over = np.array([m.overshoot for m in ms])
    var = np.array([v for t, v in sup.variance_measurements if t > N // 2])
    return rise, over, var


@pytest.mark.parametrize('checked', [False, True])
def test_initial_settings_diverge_without_supervision(checked: bool) -> None:
    """Why the first setpoint step comes at 150: N2 = 5, C_c = 1 - 0.8q^-1 diverge here.

    The thesis calls these settings oscillatory (Fig 10.3). With the project's estimator the
    first-order estimate drifts toward an integrator (a1 -> -1) under the oscillation and b0
    collapses, after which the loop diverges, with or without the realism checks (which only
    hold the last good estimate); the thesis' estimator evidently did not.
    """
    schedule, d_u = scenario(400, first=100)
    cc = preset('oh', na=1, nb=0, n2=5, C_c=np.array([1.0, -0.8]))
    loop = ClosedLoop(
        ProcessC(d_u), GPCController(cc), estimator=estimator(checked=checked), startup=STARTUP
    )
    rec = loop.run(schedule)
    assert np.nanmax(np.abs(rec.y)) > 100.0


def test_gpc_oh_meets_rise_time_and_variance_targets() -> None:
    """Fig 10.3: from N2 = 5, C_c = 1 - 0.8q^-1 to τ63 = 6 samples and S_u² = 0.01.

    Measured (seed 0): median τ63 5.54 samples, median S_u² 0.0094, median N2 of the servo
    adjustments of the second half 31, c1 0.95 at the end; the instability monitor detuned
    the loop twice (in the oscillation of the initial settings). Seeds 1-9 end alike (median
    τ63 5.1-5.7, S_u² 0.0086-0.0109, all bounded).
    """
    sup, rec = adaptive('oh', 'rise_time', 0)
    rise, _, var = second_half(sup)
    assert np.median(rise) == pytest.approx(6.0, rel=0.25)
    assert np.median(var) == pytest.approx(0.01, rel=0.25)
    assert sup.state.servo_knob > 5  # N2 increased, as in Fig 10.3d
    assert np.abs(rec.y[N // 2 :]).max() < 3.0


def _servo_p1(sup: Supervisor) -> np.ndarray:
    """p1 of the tuner's servo adjustments of the second half of the run."""
    polys = [d.changes['P'] for d in sup.decisions if d.kind == 'servo']
    assert all(isinstance(P, np.ndarray) for P in polys)
    p1 = np.array([-P[1] for P in polys if isinstance(P, np.ndarray)])
    return p1[len(p1) // 2 :]


def test_pp_detunes_beyond_the_model_free_pole() -> None:
    """Fig 10.5: PP from p1 = c1 = 0.8 with τ63 = 6 samples and S_u² = 0.01.

    The model-free design would use p1 = e^{-1/6} = 0.846; the tuner detunes beyond it
    because of the mismatch, as the thesis reports. Measured (seed 0): median τ63 5.56,
    median S_u² 0.0092, median p1 of the servo adjustments of the second half 0.927 (the
    thesis 0.87, see below); 7 detunes by the instability monitor. Not every realisation
    survives the start, see test_pp_initial_settings_survive_the_first_step.
    """
    sup, _ = adaptive('pp', 'rise_time', 0)
    rise, _, var = second_half(sup)
    assert np.median(rise) == pytest.approx(6.0, rel=0.25)
    assert np.median(var) == pytest.approx(0.01, rel=0.25)
    assert np.median(_servo_p1(sup)) > math.exp(-1 / 6)


def _pp_tau63(p1: float, c1: float, model: tuple[np.ndarray, np.ndarray]) -> float:
    """τ63 (samples from the setpoint step, interpolated) of PP on the true Process C."""
    law = design_pp(*model, PPConfig(P=np.array([1.0, -p1]), C_c=np.array([1.0, -c1]))).law
    y = transfer_functions(law, A_C, B_C).servo.step(200)
    i = int(np.nonzero(y >= 0.63)[0][0])
    return float(i - 1 + (0.63 - y[i - 1]) / (y[i] - y[i - 1]))


def test_pp_pole_needed_for_six_samples_matches_thesis() -> None:
    """The p1 *necessary* for τ63 = 6 (10.3.2) on one plausible estimate is the thesis' 0.87.

    τ63 counts from the setpoint step sample, so that the model-free design e^{-1/6} gives
    exactly 6 (y(k) = 1 - p1^k from k = 1: the q^-1 of the process). On the true plant with
    MODEL_C, the estimate this estimator converges to *without* its realism checks
    (second-half means of 4 seeds: a1 -0.980 .. -0.989, b0 0.065-0.067) and c1 in 0.8-0.95,
    bisection gives p1 = 0.878-0.895. Tolerance ±0.03: half the gap between 0.87 and e^{-1/6}
    plus the ±0.02 reading accuracy of the figure. With the checks (the runs here) the
    estimate is a1 -0.957 .. -0.962, b0 0.050-0.054, which needs 0.908-0.913.
    """
    p1 = brentq(lambda p: _pp_tau63(p, 0.9, MODEL_C) - 6.0, 0.8, 0.95)
    assert p1 == pytest.approx(0.87, abs=0.03)
    assert p1 > math.exp(-1 / 6) + 0.02


def test_pp_tuner_finds_the_pole_its_model_needs() -> None:
    """10.3.2: "the performance tuner finds that as a result of modelling errors a value of
    p1 = 0.87 is necessary": the tuner's p1 is the one its own converged model needs.

    Per seed: the model is the mean estimate of the second half, c1 the median of the
    regulatory adjustments of the second half, the needed p1 makes τ63 = 6 on the true
    plant (bisection). Measured (seeds 0-3): tuner 0.927, 0.924, 0.928, 0.933 against
    needed 0.908, 0.909, 0.913, 0.912. Tolerance: half the gap between the needed pole and
    the model-free e^{-1/6} = 0.846 (about 0.03), so a pass means the tuner lands closer to
    what the mismatch requires than to the naive design. (The tuner sits 0.015-0.021 above:
    (10.2.2) is linear in τ63, so it settles where the *mean* τ63 meets the target; the
    windows that miss 63 % count as 20 samples and skew the mean above the median.)
    """
    for seed in SEEDS:
        sup, rec = adaptive('pp', 'rise_time', seed)
        half = rec.theta[N // 2 :]
        model = (
            np.array([1.0, np.mean([th[0][1] for th in half])]),
            np.array([np.mean([th[1][0] for th in half])]),
        )
        c1s = [-float(d.changes['C_c'][1]) for d in sup.decisions if d.kind == 'regulatory']  # type: ignore[index]
        c1 = float(np.median(c1s[len(c1s) // 2 :]))
        needed = brentq(lambda p, c=c1, m=model: _pp_tau63(p, c, m) - 6.0, 0.8, 0.97)
        tolerance = (needed - math.exp(-1 / 6)) / 2.0
        assert np.median(_servo_p1(sup)) == pytest.approx(needed, abs=tolerance), seed


# the thesis' own first-order estimate of Process C, open loop, C_e = (1 - .9q^-1)^2 (Table 5.6)
MODEL_TABLE_5_6 = (np.array([1.0, -0.94]), np.array([0.080]))


def test_pp_tuner_reaches_the_thesis_pole_on_the_thesis_estimate() -> None:
    """10.3.2 with the model fixed at the thesis' own first-order estimate of Process C
    (Table 5.6: a1 -0.94, b0 0.080, RLS with the C_e of 10.3): the tuner ends at the thesis'
    p1 = 0.87 (±0.03 as in the next test) and meets both targets. On the true plant this model
    needs p1 0.860-0.878 for τ63 = 6 (c1 0.95-0.8). Measured (seeds 0-3): median p1 of the
    servo adjustments of the second half 0.882-0.884, τ63 5.85-6.05, S_u² 0.0087-0.0104, no
    monitor detune. The tuner and the PP settings (first-order P and C_c, the τ_p knob,
    H = P(1)C_c/B(1)) thus reproduce the thesis; what moves p1 to 0.93 in the adaptive runs is
    the closed-loop estimate (next test)."""
    for seed in SEEDS:
        sup, _ = run('pp', seed=seed, model=MODEL_TABLE_5_6)
        rise, _, var = second_half(sup)
        assert np.median(_servo_p1(sup)) == pytest.approx(0.87, abs=0.03), seed
        assert np.median(rise) == pytest.approx(6.0, rel=0.25), seed
        assert np.median(var) == pytest.approx(0.01, rel=0.25), seed


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason='estimate, not tuner: pooled median p1 of the second halves 0.93 (seeds 0-3: '
    '0.924-0.933) because the closed-loop estimate here (a1 -0.957 .. -0.962, b0 0.050-0.054) '
    "needs 0.908-0.913 for τ63 = 6 on the true plant; with the thesis' open-loop estimate "
    '(Table 5.6) fixed the tuner ends at 0.883 (previous test). Checked as the thesis states '
    'them, no PP setting differs: first-order P and C_c = (1 - c1 q^-1)^na with na = 1, their '
    'continuous-time roots as knobs, H = P(1)C_c/B(1), T_s = 1, na = 1 and nb = 0, C_e = (1 - '
    '.9q^-1)^2. Alternatives tried (seeds 0-9, median p1): nb = 1 0.83 (below e^{-1/6}); raw '
    'first-crossing rise time 0.92-0.93; no covariance inflation after setpoint changes (7.2.3 '
    'states it for the experimental runs only) 0.91-0.92; none at start-up 0.92-0.93. The one '
    'lever is the estimator memory: trace 0.005 gives 0.89-0.90, 0.002 gives 0.883-0.894 (20 '
    'seeds, 18 bounded; estimate a1 -0.98, b0 0.07); 0.02 here means a memory of about 90 '
    'samples, but the thesis prints no RLS equations (digest 1.10, [RECON]) and so not the '
    'scaling of its trace 0.02, which therefore stays as the text gives it',
)
def test_pp_final_pole_matches_thesis() -> None:
    """Final p1 near 0.87, the pooled median of seeds 0-3 (the thesis figure is one noisy
    realisation). ±0.03: half the gap between the thesis value and e^{-1/6} = 0.846 plus the
    ±0.02 reading accuracy of the value from the thesis text/figure."""
    p1 = np.concatenate([_servo_p1(adaptive('pp', 'rise_time', s)[0]) for s in SEEDS])
    assert np.median(p1) == pytest.approx(0.87, abs=0.03)


# -- the overshoot objective (10.2.1.1 (i), Fig 10.4) ------------------------------------
#
# Without its realism checks the first-order estimate converges to about A = 1 - 0.98q^-1,
# B = 0.066 (second halves of 4 seeds; with them 1 - 0.955q^-1, 0.053). On the true
# Process C that model gives, by gpc_ros.sim.analysis (poles of
# T A Δ + q^-1 B S, servo step response):
#
#     c1 = 0.8:  N2 = 7: 47 %, |pole| 0.999;  8: 30 %;  9: 21 %, 0.981;  10: 14 %;  12: 6 %
#     c1 = 0.95: N2 = 4: 51 %, |pole| 0.972;  6: 26 %;  7: 18 %, 0.963;  8: 11 %;  10: 0 %
#
# so 20 % is reachable with a stable loop. Two things kept the tuner from getting there:
# (1) the tuner gain: the overshoot changes by ~0.1 per unit of N2 near N2 = 9 (~1 per unit
#     relative change), so (10.2.2) with k = 1 returns 5 times the overshoot error: every
#     adjustment overshoots the fixed point ~4 times over (a zero overshoot halves N2,
#     12 -> 6, straight past the boundary). overshoot_gain = 0.25 converges.
# (2) the adaptive loop: without the estimator's realism checks and with the monitor detuning
#     straight to the safe end (N2 = 50), N2 <= 9 (c1 = 0.95) and every N2 <= 14 for
#     c1 <= 0.85 diverged after a while (b0 drifting down in regulation, 0.066 -> 0.034, a1
#     through -1), and each detune restarted the tuner from N2 = 50: median overshoot 0 on 4
#     seeds. With the checks (gain sign, stable A, 10.1.2.2) and incremental detuning
#     (x1.5 per detection, 10.1.2.1) the loop stays bounded and the tuner resumes near the
#     limit: the test at the end of this file.

# the first-order estimate converged without the estimator's realism checks (see above)
MODEL_C = (np.array([1.0, -0.98]), np.array([0.066]))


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


def test_gpc_oh_overshoot_objective() -> None:
    """Fig 10.4: fastest response with overshoot <= 20 %; "both the overshoot and control
    signal variance approach the desired target values".

    Pooled over seeds 0-3 (the thesis figure is one noisy realisation): the median fitted
    overshoot of the second halves within 0.2 ± 0.05 (the fitted overshoot's noise RMS is
    0.024, test_supervisor: twice that) and the median S_u² within ±25 % of 0.01 (module
    docstring). Measured: overshoot 0.196 pooled (per seed 0.17-0.27, quartiles 0.04-0.32),
    S_u² per seed 0.0091-0.0116, median N2 17-19, τ63 4.3-4.4 samples (faster than the 6 of
    Fig 10.3, as it should be); 2-5 monitor detunes per run, max |y| of the second halves
    1.31-1.53. Seeds 4-9: per seed 0.12-0.24, pooled 0.18, all bounded.
    """
    over = np.concatenate([second_half(adaptive('oh', 'overshoot', s)[0])[1] for s in SEEDS])
    var = np.concatenate([second_half(adaptive('oh', 'overshoot', s)[0])[2] for s in SEEDS])
    assert np.median(over) == pytest.approx(0.2, abs=0.05)
    assert np.median(var) == pytest.approx(0.01, rel=0.25)
    for s in SEEDS:
        assert np.abs(adaptive('oh', 'overshoot', s)[1].y[N // 2 :]).max() < 3.0


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason='at the first setpoint step (sample 150) the oscillatory p1 = c1 = 0.8 burst past '
    '|y| = 10 in seeds 4, 5, 6, 7 and 9 of 0-9 (samples 181-206); 4, 7 and 9 recover under the '
    'x1.5 detunes, 5 and 6 diverge: b0 of the estimate falls to 0.005 (gain 0.25, inside the '
    'realism range) and PP with that model destabilises the loop faster than the detunes '
    'slow it. Checked: without the start-up covariance inflation more runs burst; with a '
    'slower estimator (trace 0.002, see test_pp_final_pole_matches_thesis) 2 of 20 seeds '
    'still do. There is no backup PI in the 10.3 set-up (tried with a PI K_c = 0.5, '
    'τ_I = 8 s: seeds 0-7 all switch to it at samples 190-222 and none returns to adaptive '
    'control within the run)',
)
def test_pp_initial_settings_survive_the_first_step() -> None:
    """The adaptive PP run of Fig 10.5 stays bounded on a realisation outside seeds 0-3."""
    with warnings.catch_warnings():  # the overflow of the diverging loop is the finding here
        warnings.simplefilter('ignore', RuntimeWarning)
        _, rec = run('pp', seed=5)
    assert np.all(np.isfinite(rec.y)) and np.abs(rec.y).max() < 10.0

"""Thesis 10.4: the performance tuner on the stirred tank heater, simulated (Figs 10.7-10.10).

Set-up as in 10.4 (digest 3.6): :mod:`plant_sim.stirred_tank` *without* the deflector (noise
σ = 0.6 degC), T/C 1, T_s = 8 s; first-order model (na = 1, nb = 0) by constant-trace RLS,
trace 0.1, ``C_e = (1 - 0.8q^-1)^2`` (the estimator's thesis start-up and setpoint inflation,
7.2.3); 25-sample open-loop start-up (valve 55/45 % every 5 samples); tuner from 500 s
(sample 63), servo window 100 s (12 samples, 96 s), regulatory knob every 120 s (15 samples);
targets τ63 = 30 s, S_u² = 0.25 (%²), overshoot limit 20 %.

Not given by the thesis, chosen here:

- setpoints 35 degC, then 40 at 600 s (sample 75) and 35/40 alternately every 480 s
  (60 samples); inlet flow 53 -> 66 cm3/s for 200 s once, from 200 s into the second
  40 degC period (samples 220-245); 1500 samples (12000 s); seeds 0-5, measurements pooled;
- estimator ``gain_sign = 1`` (as params/supervisor_10_4.yaml): without it the b0 estimate
  turns negative at setpoint steps (trace x10 with σ = 0.6 degC) and even fixed settings at the
  targets (N2 = 8, c1 = 0.93) reach 40-96 s instead of 30 s;
- estimator ``require_stable_A`` (the tank is open-loop stable, 10.1.2.2 L3835 "check if the
  gain and poles ... are realistic"): without it the estimate passes a1 = -1 in bursts;
- instability monitor scaled to the plant: ``error_floor`` = 1 degC (|e| of noise, 1.7 σ) and
  ``du_floor`` = 5 % (|Δu|); incremental detuning (``detune_step`` 0.5: N2, τ_p and τ_c x1.5
  per detection, 10.1.2.1 L3825) and ``settle_before_level`` (the level test waits until a
  setpoint response has settled; without it the slow responses at the end of the 96 s
  window were read as bursts: OH median τ63 47 s, S_u² 0.17); other monitor settings at
  their defaults; λ_um = λ_uv = 0.5.

Tolerances: a target is met when the median of the pooled measurements of the last third of
the runs lies within ±30 % of it; single 96 s windows at σ = 0.6 degC and 120 s variance periods
scatter by a factor of 2 and more, and the tuner (k = 1) follows each one.

Reference, fixed model a1 = -0.87, b0 = 0.14 (no estimator, no tuner, 2 seeds, medians): GPC-OH
meets 30 s / 0.25 near N2 = 8, c1 = 0.9-0.95 (32.9 s / 0.37 and 33.0 s / 0.22); PP near
p1 = 0.73-0.77, c1 = 0.9 (p1 = 0.77: 37 s / 0.28; 0.7: 28 s / 0.55). The surrogate's mismatch
is thus small: the pole for 30 s is close to the mismatch-free e^{-8/30} = 0.77, not the
thesis's 0.88.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from study_helpers import PlantChange, ScheduledPlant

from gpc_ros.control.control_law import ActuatorLimits
from gpc_ros.control.gpc import GPCController, preset
from gpc_ros.control.pole_placement import PPConfig, PPController
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.sim.simulator import ClosedLoop, Schedule, StartupSequence
from gpc_ros.supervision.config import SupervisorConfig
from gpc_ros.supervision.supervisor import Supervisor
from plant_sim.registry import make_plant

TS = 8.0
N = 1500
START = 63  # first sample at or after 500 s
WINDOW = 12  # 96 s servo window
FIRST_STEP, PERIOD = 75, 60  # 600 s, then every 480 s
SEEDS = tuple(range(6))
LAST_THIRD = 2 * N // 3
VALVE = ActuatorLimits(0.0, 100.0)
C_E = tuple(np.convolve([1.0, -0.8], [1.0, -0.8]))  # (1 - 0.8q^-1)^2
STARTUP = StartupSequence(levels=(55.0, 45.0), period=5, n_samples=25)
RISE_TARGET_S, VARIANCE_TARGET = 30.0, 0.25


def scenario() -> tuple[Schedule, list[PlantChange]]:
    setpoints, flow = [(0, 35.0)], []
    for i, t in enumerate(range(FIRST_STEP, N, PERIOD)):
        setpoints.append((t, 40.0 if i % 2 == 0 else 35.0))
        if i == 2:  # the second 40 degC period: 66 cm3/s for 25 samples (200 s)
            flow = [PlantChange(t + 25, 'inlet_flow_cm3_s', 66.0)]
            flow.append(PlantChange(t + 50, 'inlet_flow_cm3_s', 53.0))
    return Schedule(n_samples=N, setpoints=setpoints), flow


@dataclass(frozen=True)
class Run:
    """What a test needs of one supervised run."""

    knob0: float
    servo_knobs: tuple[tuple[int, float], ...]  # (sample, N2 or p1) of the tuner's adjustments
    c1s: tuple[tuple[int, float], ...]  # (sample, c1) of the regulatory adjustments
    rise_s: tuple[tuple[int, float], ...]  # (sample, τ63) of each window, capped at the window
    overshoot: tuple[tuple[int, float], ...]
    variance: tuple[tuple[int, float], ...]
    detunes: tuple[int, ...]


@functools.cache
def run(controller: str, objective: str, seed: int) -> Run:
    """One 10.4 run; ``objective`` 'rise_time' (30 s) or 'overshoot' (fastest, <= 20 %)."""
    schedule, flow = scenario()
    plant = ScheduledPlant(make_plant('stirred_tank', deflector=False, seed=seed), flow)
    conservative = objective == 'overshoot'
    C_c = np.array([1.0, -0.95]) if conservative else np.array([1.0])
    ctrl: Any
    if controller == 'oh':
        n2 = 20 if conservative else 5
        cc: Any = preset('oh', na=1, nb=0, n2=n2, C_c=C_c, limits=VALVE, sample_time_s=TS)
        ctrl, knob, knob0 = GPCController(cc, u0=50.0), 'n2', float(n2)
    else:
        p1 = 0.9 if conservative else 0.5
        cc = PPConfig(P=np.array([1.0, -p1]), C_c=C_c, limits=VALVE, sample_time_s=TS)
        ctrl, knob, knob0 = PPController(cc, u0=50.0), 'tau_p', p1
    spec: dict[str, Any] = (
        {'servo_objective': 'min_rise_time', 'overshoot_limit': 0.2}
        if conservative
        else {'rise_time_target_s': RISE_TARGET_S}
    )
    cfg = SupervisorConfig(
        sample_time_s=TS,
        servo_knob=knob,  # type: ignore[arg-type]
        variance_target=VARIANCE_TARGET,
        start_sample=START,
        servo_window=WINDOW,
        regulatory_period=15,
        monitor_start_sample=STARTUP.n_samples,
        error_floor=1.0,
        du_floor=5.0,
        detune_step=0.5,
        settle_before_level=True,
        **spec,
    )
    sup = Supervisor(cfg, cc)
    est = RecursiveEstimator(
        EstimatorConfig(na=1, nb=0, C_e=C_E, trace=0.1, gain_sign=1, require_stable_A=True)
    )
    ClosedLoop(plant, ctrl, estimator=est, supervisor=sup, startup=STARTUP).run(schedule)

    def servo_value(changes: Any) -> float:
        return float(changes['n2']) if knob == 'n2' else -float(changes['P'][1])

    cap = WINDOW * TS
    after = [m for m in sup.servo_measurements if m.sample > START]
    return Run(
        knob0=knob0,
        servo_knobs=tuple(
            (d.sample, servo_value(d.changes)) for d in sup.decisions if d.kind == 'servo'
        ),
        c1s=tuple(
            (d.sample, -float(np.asarray(d.changes['C_c'])[1]))
            for d in sup.decisions
            if d.kind == 'regulatory'
        ),
        rise_s=tuple((m.sample, min(m.rise_time_s, cap)) for m in after),
        overshoot=tuple((m.sample, m.overshoot) for m in after),
        variance=tuple(sup.variance_measurements),
        detunes=tuple(d.sample for d in sup.decisions if d.kind == 'detune'),
    )


def pooled(controller: str, objective: str, name: str, *, since: int = LAST_THIRD) -> np.ndarray:
    """The values of one logged series of all seeds from sample ``since`` on."""
    return np.array(
        [v for s in SEEDS for t, v in getattr(run(controller, objective, s), name) if t >= since]
    )


# -- 30 s / 0.25 from poor starts (Figs 10.7, 10.9) --------------------------------------------


def test_gpc_oh_is_detuned_from_its_poor_start() -> None:
    """Fig 10.7: from N2 = 5, C_c = 1 the tuner raises N2 and c1 (digest 4.8).

    Measured (seeds 0-5, last third): median N2 8, median c1 0.92; 7-12 monitor detunes per
    run (x1.5 each). c1 starts at 0 (C_c = 1) and its clamp is 0.5-0.95, so c1 > 0.5 held by
    construction: the bound 0.8 asks for most of the rise to the measured 0.92 (margin 0.12).
    """
    assert np.median(pooled('oh', 'rise_time', 'servo_knobs')) > 5
    assert np.median(pooled('oh', 'rise_time', 'c1s')) >= 0.8


def test_gpc_oh_meets_rise_time_and_variance_targets() -> None:
    """Fig 10.7: both specifications met, medians of the last third within ±30 %.

    Measured: median τ63 34.9 s, median S_u² 0.26 (seeds 0-5 pooled).
    """
    rise = pooled('oh', 'rise_time', 'rise_s')
    var = pooled('oh', 'rise_time', 'variance')
    assert np.median(rise) == pytest.approx(RISE_TARGET_S, rel=0.3)
    assert np.median(var) == pytest.approx(VARIANCE_TARGET, rel=0.3)


def test_pp_is_detuned_from_its_unstable_start() -> None:
    """Fig 10.9: from P = 1 - 0.5q^-1, C_c = 1 (the loop looks unstable) p1 and c1 rise.

    Measured (seeds 0-5, last third): median p1 0.608, median c1 0.95; 7-10 monitor detunes
    per run (x1.5 each); the rise time does not settle, see the next test. p1 starts at 0.5,
    the lower end of its clamp (0.5-0.98), and c1 at 0 with the clamp 0.5-0.95, so > 0.5 held
    by construction: the bounds ask for the rise, p1 >= 0.55 (half the measured rise of 0.108)
    and c1 >= 0.8 (margin 0.15 below the measured 0.95).
    """
    assert np.median(pooled('pp', 'rise_time', 'servo_knobs')) >= 0.55
    assert np.median(pooled('pp', 'rise_time', 'c1s')) >= 0.8


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason='the adaptive PP loop does not settle: median τ63 of the last third 44.6 s against '
    '30 ± 9 s (median S_u² 0.29 is within 0.25 ± 30 %); single windows scatter 2-96 s and 14 '
    'of 47 miss 63 % within the 96 s window, because the first-order estimate wanders (last '
    'third, 5-95 %: b0 0.01-0.46, a1 -0.99 .. -0.20; fixed-model reference 0.14, -0.87) and PP '
    'places the closed-loop pole through it; the tuner (k = 1) follows each window. Checked '
    '(medians, seeds 0-5): the settings are the ones 10.4 and 7.1 state (T/C #1, T_s = 8 s, '
    'first-order model, tr 0.1, C_e = (1 - .8q^-1)^2, first-order P and C_c); a slower '
    'estimator settles the rise time but not both targets (trace 0.03 / 0.01 / 0.003: '
    '31.5 / 27.9 / 26.1 s, S_u² 0.37 / 0.41 / 0.38 with c1 at its bound 0.95), nor do nb = 1 '
    '(33.4 s, 0.38), no setpoint inflation (34.2 s, 0.36) or no start-up inflation (44.2 s, '
    '0.57); the trace 0.1 stays as the text gives it (its scaling is not given, digest 1.10)',
)
def test_pp_meets_rise_time_and_variance_targets() -> None:
    """Fig 10.9: both specifications met, medians of the last third within ±30 %."""
    rise = pooled('pp', 'rise_time', 'rise_s')
    var = pooled('pp', 'rise_time', 'variance')
    assert np.median(rise) == pytest.approx(RISE_TARGET_S, rel=0.3)
    assert np.median(var) == pytest.approx(VARIANCE_TARGET, rel=0.3)


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason='median p1 of the last third 0.61, not 0.88 ± 0.05: the windows that miss 63 % '
    '(previous test) drive p1 down; on this surrogate even a perfect tuner would end near '
    '0.73-0.77 (fixed-model reference in the module docstring): the mismatch behind the '
    'thesis value is not in the model (the unmodelled mixing of the tank without deflector, '
    'whose form the thesis does not give, digest 3.1). Checked: with a slower estimator the '
    'tuner moves toward that reference, not toward 0.88 (trace 0.03 / 0.01 / 0.003: p1 0.67 '
    '/ 0.72 / 0.74); nb = 1: 0.56; no setpoint or start-up inflation: 0.64, 0.66',
)
def test_pp_final_pole_matches_thesis() -> None:
    """Final p1 ≈ 0.88 (thesis, Fig 10.9). ±0.05: half the gap between 0.88 and the
    mismatch-free e^{-8/30} = 0.77, so a pass means closer to the thesis than to the naive pole."""
    p1 = pooled('pp', 'rise_time', 'servo_knobs')
    assert math.exp(-TS / RISE_TARGET_S) == pytest.approx(0.766, abs=1e-3)
    assert np.median(p1) == pytest.approx(0.88, abs=0.05)


# -- fastest response with overshoot <= 20 % from conservative starts (Figs 10.8, 10.10) ----


@pytest.mark.parametrize('controller', ['oh', 'pp'])
def test_overshoot_objective_first_adjustment_tightens(controller: str) -> None:
    """From N2 = 20 / p1 = 0.9, C_c = 1 - 0.95q^-1 the first servo adjustment tightens the loop
    in most runs (at least 4 of 6 seeds; a single noisy first-peak overshoot can point the
    other way, L3969). Measured: OH 5 of 6 (20 -> 10; seed 1 20 -> 50); PP 6 of 6
    (0.9 -> 0.81-0.895)."""
    tightened = 0
    for seed in SEEDS:
        r = run(controller, 'overshoot', seed)
        tightened += r.servo_knobs[0][1] < r.knob0
    assert tightened >= 4


@pytest.mark.parametrize(
    'controller',
    [
        'oh',
        pytest.param(
            'pp',
            marks=pytest.mark.xfail(
                strict=True,
                raises=AssertionError,
                reason='the rise time does not shorten: median τ63 of the last third 54.7 s '
                'against 52.0 s in the first two windows, although the median p1 of all servo '
                'adjustments fell to 0.81 (start 0.9); 7-21 monitor detunes per run and 3 of 6 '
                'runs reach the T/C span (22/54 degC) in the last third',
            ),
        ),
    ],
)
def test_overshoot_objective_tightens_the_loop(controller: str) -> None:
    """Figs 10.8, 10.10: the knob decreases and the rise time shortens: the median knob of the
    tuner's adjustments lies below the start and the median τ63 of the last third below the
    median of the first two windows. Measured OH: median N2 13.5 (start 20), τ63 40.2 s late
    against 43.7 s in the first two windows (S_u² 0.24 in the last third)."""
    knob0 = run(controller, 'overshoot', 0).knob0
    knobs = pooled(controller, 'overshoot', 'servo_knobs', since=0)
    first = [v for s in SEEDS for _, v in run(controller, 'overshoot', s).rise_s[:2]]
    late = pooled(controller, 'overshoot', 'rise_s')
    assert np.median(knobs) < knob0
    assert np.median(late) < np.median(first)

"""Issue 3, "what must be shown": the pilot-plant runs of thesis chapters 7 and 8, simulated.

The plants are the [RECON] surrogates of :mod:`plant_sim.stirred_tank` and
:mod:`plant_sim.tanks` with their default settings (the thesis gives no models, digest 3.1,
3.2). Each test measures something with a threshold; the comment gives the measured value and
why the threshold is where it is. Where the thesis outcome does not come out on the surrogate
the test is marked ``xfail(strict=True)`` with the reason.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from study_helpers import (
    PlantChange,
    ScheduledPlant,
    iae,
    longest_run,
    rise_time_63,
    saturated_fraction,
    theta_array,
)

from gpc_ros.control.control_law import ActuatorLimits
from gpc_ros.control.gpc import GPCController, preset
from gpc_ros.control.pid import PIDConfig, PIDController
from gpc_ros.control.pole_placement import PPConfig, PPController
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.sim.simulator import ClosedLoop, Record, Schedule, StartupSequence
from plant_sim.stirred_tank import StirredTankConfig, StirredTankHeater
from plant_sim.tanks import InteractingTanks, InteractingTanksConfig

VALVE = ActuatorLimits(0.0, 100.0)
C_08 = np.array([1.0, -0.8])
C_E_BANDPASS = tuple(np.convolve([1.0, -0.8], [1.0, -0.8]))  # (1 - 0.8q^-1)^2
STARTUP = 25  # 7.2.3: manual steps every 5 samples for 25 samples, trace x10

# ------------------------------------------------------------------------------------------
# Stirred tank heater without the deflector (Figs 7.6, 7.9, 8.3, 8.4; digest 3.3, 3.5, 4.6).
#
# T/C 1, T_s = 8 s, first-order model (na = 1, nb = 0), trace 0.2 inflated x10 for the 25
# start-up samples and for 10 samples after every setpoint change (L3202). Start-up: valve
# 55 % / 45 % every 5 samples from the 50 % / 35 degC steady state. Setpoints (AMBIG in the
# thesis): 35 -> 40 at 248 s, -> 35 at 448 s, -> 40 at 600 s, -> 35 at 1048 s. Inlet flow
# 53 -> 66 cm3/s at 750 s (sample 94) and back at 900 s (sample 113). 163 samples (1304 s).

STH_SETPOINTS = ((0, 35.0), (31, 40.0), (56, 35.0), (75, 40.0), (131, 35.0))
STH_SAMPLES = 163
SEEDS = (0, 1, 2)  # noise sigma 0.6 degC: three noise sequences


@functools.cache
def run_sth(controller: str, filtered: bool, seed: int) -> Record:
    """OH (N2 = 10) or PP (P = 1 - 0.8q^-1) on the STH without deflector.

    ``filtered``: C_e = (1 - 0.8q^-1)^2, C_c = 1 - 0.8q^-1 (Figs 7.9, 8.4); else
    C_e = C_c = 1 (Figs 7.6, 8.3).
    """
    plant = ScheduledPlant(
        StirredTankHeater(StirredTankConfig(deflector=False, seed=seed)),
        [PlantChange(94, 'inlet_flow_cm3_s', 66.0), PlantChange(113, 'inlet_flow_cm3_s', 53.0)],
    )
    C_c = C_08 if filtered else np.array([1.0])
    ctrl: GPCController | PPController
    if controller == 'oh':
        cfg = preset('oh', na=1, nb=0, n2=10, C_c=C_c, limits=VALVE, sample_time_s=8.0)
        ctrl = GPCController(cfg, u0=50.0)
    else:
        ctrl = PPController(PPConfig(P=C_08, C_c=C_c, limits=VALVE, sample_time_s=8.0), u0=50.0)
    estimator = RecursiveEstimator(
        EstimatorConfig(na=1, nb=0, C_e=C_E_BANDPASS if filtered else (1.0,), trace=0.2)
    )
    startup = StartupSequence(levels=(55.0, 45.0), period=5, n_samples=STARTUP)
    loop = ClosedLoop(plant, ctrl, estimator=estimator, startup=startup)
    return loop.run(Schedule(STH_SAMPLES, STH_SETPOINTS))


def b0_estimates(rec: Record) -> np.ndarray:
    """b̂0 over the closed-loop part of the run."""
    return theta_array(rec)[STARTUP:, 1]


def saturation_run(rec: Record) -> int:
    """Longest stretch (samples) of the valve at 0 % or 100 % in closed loop."""
    u = rec.u_applied[STARTUP:]
    return longest_run((u <= VALVE.u_min) | (u >= VALVE.u_max))


@pytest.mark.parametrize('controller', ['oh', 'pp'])
@pytest.mark.parametrize('seed', SEEDS)
def test_sth_without_filters_fails(controller: str, seed: int) -> None:
    """Figs 7.6 / 8.3: "no usable model, b̂0 turns negative, u saturates permanently"."""
    rec = run_sth(controller, False, seed)
    # Each claim on its own. Measured (3 seeds x OH/PP): b̂0 negative on 92.8-99.3 % of the
    # 138 closed-loop samples, and the valve at a limit for 115-137 consecutive samples
    # (15-18 min). The bounds keep a margin of about 18 samples below the lowest measured:
    # b̂0 < 0 on at least 80 % of the samples, the valve pinned for at least 100 samples.
    assert np.mean(b0_estimates(rec) < 0.0) >= 0.8, 'b̂0 does not turn negative'
    assert saturation_run(rec) >= 100, 'u does not saturate permanently'


@pytest.mark.parametrize('controller', ['oh', 'pp'])
@pytest.mark.parametrize('seed', SEEDS)
def test_sth_with_bandpass_filter_and_cc_controls(controller: str, seed: int) -> None:
    """Figs 7.9 / 8.4: C_e = (1 - 0.8q^-1)^2, C_c = 1 - 0.8q^-1 control well."""
    rec, failed = run_sth(controller, True, seed), run_sth(controller, False, seed)
    # Valve never pinned: at most 5 consecutive samples at a limit (measured at most 3),
    # against 115-137 without the filters.
    assert saturation_run(rec) <= 5
    # IAE under a third of the unfiltered run's (measured 0.16-0.22): most of the remaining
    # IAE is the 5 degC steps, the flow disturbance (-6.5 degC open loop) and the 0.6 degC
    # noise (about 66 of the 340-460).
    assert iae(rec, STARTUP, STH_SAMPLES) < iae(failed, STARTUP, STH_SAMPLES) / 3.0
    # The gain sign is right most of the time: b̂0 > 0 on at least 75 % of the closed-loop
    # samples (measured 88-96 %). The thesis says more (next test).
    assert np.mean(b0_estimates(rec) > 0.0) >= 0.75


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason=(
        'not reproduced, and not for want of a first-order surrogate: without the deflector '
        '(band-pass least squares on a PRBS: a1 -0.90, b0 0.12, as mixed) the closed-loop '
        'medians are b0 0.13-0.15 and a1 -0.96 (Fig 8.4, L3516: 0.14 and -0.85), but b0 <= 0 '
        'on 5-12 closed-loop samples (the x10 covariance inflation after setpoint changes, '
        'and the 750 s flow step) and |a1| >= 1 on 60-65; the noise-free well-mixed tank '
        '(deflector in) already has b0 <= 0 for 6-7 samples after the flow step and '
        '|a1| >= 1 for 30-33, so "throughout" is beyond this estimator and disturbance'
    ),
)
@pytest.mark.parametrize('controller', ['oh', 'pp'])
def test_sth_with_bandpass_filter_b0_stays_positive(controller: str) -> None:
    """Figs 7.9 / 8.4: "the model is not corrupted": b̂0 > 0 and a stable Â throughout."""
    rec = run_sth(controller, True, 0)
    theta = theta_array(rec)[STARTUP:]
    assert np.all(theta[:, 1] > 0.0)
    assert np.all(np.abs(theta[:, 0]) < 1.0)


# ------------------------------------------------------------------------------------------
# Variable dead time (Fig 7.15; digest 3.3): STH with the deflector, T/C 1 -> T/C 2 (4 s ->
# 40 s dead time) at 1152 s (sample 144; the PP run switches at 1150 s, the GPC time is AMBIG),
# B̂ with 7 parameters (b0..b6, d_max = 5 samples), na = 1, DMF with P = 5 - 4q^-1 (p1 = 0.8,
# P(1) = 1), N2 = 10, NU = 2, C_e = (1 - 0.8q^-1)^2, C_c = 1 - 0.8q^-1, trace 0.02 (as Figs
# 7.11-7.13). Flow steps at 750, 900, 1750, 2050 s. Setpoint 40 -> 35 at 1200 s and back at
# 1600 s, so the model is re-identified on the steps after the switch.

DT_SWITCH = 144
DT_SETPOINTS = ((0, 35.0), (38, 40.0), (62, 35.0), (81, 40.0), (150, 35.0), (200, 40.0))
DT_SAMPLES = 290


@functools.cache
def run_dead_time() -> Record:
    flows = [(94, 66.0), (113, 53.0), (219, 66.0), (256, 53.0)]
    changes = [PlantChange(s, 'inlet_flow_cm3_s', v) for s, v in flows]
    changes.append(PlantChange(DT_SWITCH, 'thermocouple', 2))
    plant = ScheduledPlant(StirredTankHeater(StirredTankConfig(deflector=True, seed=0)), changes)
    cfg = preset('dmf', na=1, nb=6, dead_time=5, P=C_08, C_c=C_08, limits=VALVE, sample_time_s=8.0)
    estimator = RecursiveEstimator(EstimatorConfig(na=1, nb=6, C_e=C_E_BANDPASS, trace=0.02))
    startup = StartupSequence(levels=(55.0, 45.0), period=5, n_samples=STARTUP)
    loop = ClosedLoop(plant, GPCController(cfg, u0=50.0), estimator=estimator, startup=startup)
    return loop.run(Schedule(DT_SAMPLES, DT_SETPOINTS))


def test_variable_dead_time_is_learned_within_60_samples() -> None:
    """Fig 7.15: about 40 samples of transient, then the servo is delayed but unchanged."""
    rec = run_dead_time()
    # The up-step 56 samples after the switch (sample 200), measured from 5 samples after the
    # step (the 40 s of new dead time no controller can act within), against the up-step at
    # 81 before the switch: within 50 % of its IAE over 14 samples (two closed-loop time
    # constants of 35 s; measured 22.2 against 28.1).
    before = iae(rec, 81, 81 + 14)
    after = iae(rec, 200 + 5, 200 + 5 + 14)
    assert after < 1.5 * before
    # The estimate has moved the input weight to the long delay: b̂0 + b̂1 + b̂2 (lags of the
    # short delay) carry less than a third of B̂(1) 60 samples after the switch (measured
    # 18 %; b̂5 = 0.099 carries the gain, b̂0 = -0.02: "b̂0 -> 0 at long delay").
    b = theta_array(rec)[DT_SWITCH + 60, 1:]
    assert abs(b[:3].sum()) < abs(b.sum()) / 3.0
    # Valve never at a limit (the flow steps are rejected smoothly).
    assert saturated_fraction(rec, 0.0, 100.0, STARTUP) == 0.0


# ------------------------------------------------------------------------------------------
# Interacting tanks (Figs 7.18-7.21, 8.7, 8.8; digest 3.4, 3.5, 4.7). Level of the conical
# tank, valve air-to-close (negative gain), T_s = 8 s, trace 80, estimates start at 0,
# C_e = (1 - 0.8q^-1)^2, C_c = 1 - 0.8q^-1. Start-up: 54 % / 50 % every 5 samples for 25
# samples. Setpoints 18 -> 12 cm at 480 s, -> 6 cm at 1200 s, -> 12 at 1840 s, -> 18 at
# 2480 s. No resistance disturbance (it is not what these tests measure).

TANK_SETPOINTS = ((0, 18.0), (60, 12.0), (150, 6.0), (230, 12.0), (310, 18.0))
TANK_SAMPLES = 400


@functools.cache
def run_tanks(controller: str, nb: int = 1) -> Record:
    kwargs: dict[str, Any] = {'C_c': C_08, 'limits': VALVE, 'sample_time_s': 8.0}
    ctrl: GPCController | PPController | PIDController
    if controller == 'oh':  # N2 not stated (AMBIG): 10
        ctrl = GPCController(preset('oh', na=2, nb=nb, n2=10, **kwargs), u0=52.0)
    elif controller == 'lw_rel':  # λ = 300 B̂(1)^2 (Fig 7.20)
        ctrl = GPCController(preset('lw', na=2, nb=nb, lam_rel=300.0, **kwargs), u0=52.0)
    elif controller == 'lw_const':  # λ = 1 (Fig 7.19)
        cfg = replace(preset('lw', na=2, nb=nb, **kwargs), lam_rel=None, lam=1.0)
        ctrl = GPCController(cfg, u0=52.0)
    elif controller == 'pp':
        ctrl = PPController(PPConfig(P=C_08, C_c=C_08, limits=VALVE, sample_time_s=8.0), u0=52.0)
    else:
        # Fixed PI tuned for the 12-18 cm range (K_p = -5 cm/%, τ = 200 s): λ-tuning with a
        # 100 s closed-loop time constant, K_c = τ/(K_p τ_CL) = -0.4 %/cm, τ_I = 200 s.
        ctrl = PIDController(
            PIDConfig(K_c=-0.4, tau_i_s=200.0, sample_time_s=8.0, limits=VALVE), u0=52.0
        )
    startup = StartupSequence(levels=(54.0, 50.0), period=5, n_samples=STARTUP)
    plant = InteractingTanks(InteractingTanksConfig())
    if controller == 'pid':
        loop = ClosedLoop(plant, ctrl, startup=startup)
    else:
        n_theta = 2 + nb + 1
        estimator = RecursiveEstimator(
            EstimatorConfig(na=2, nb=nb, C_e=C_E_BANDPASS, trace=80.0, theta0=(0.0,) * n_theta)
        )
        loop = ClosedLoop(plant, ctrl, estimator=estimator, startup=startup)
    return loop.run(Schedule(TANK_SAMPLES, TANK_SETPOINTS))


def down_step_rise_times(rec: Record) -> tuple[float, float]:
    """63 % rise times (samples) of 18 -> 12 cm and 12 -> 6 cm, where K_p falls 10-30x."""
    return rise_time_63(rec, 60, 150), rise_time_63(rec, 150, 230)


def test_tanks_oh_keeps_the_speed_of_response() -> None:
    """Fig 7.18: closed-loop bandwidth roughly constant across 18/12/6 cm."""
    first, second = down_step_rise_times(run_tanks('oh'))
    # Within a factor 1.5 of each other (measured 9 and 10 samples), while the plant's gain
    # falls from -5 to -0.15 cm/% and its time constant from 200 s to 15 s.
    assert max(first, second) < 1.5 * min(first, second)


def test_tanks_fixed_pid_does_not() -> None:
    """Fig 7.21: a fixed PI tuned at 12-18 cm is far too slow at 6-12 cm."""
    first, second = down_step_rise_times(run_tanks('pid'))
    # Measured 15 samples, then the 12 -> 6 cm step never reaches 63 % within 80 samples.
    assert second > 3.0 * first


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason=(
        'not reproduced on the surrogate: with λ = 300 B̂(1)^2 the rise times of the two '
        'down-steps are 13 and 5 samples (ratio 2.6, the same as λ = 1: 21 and 8); '
        'B̂(1) starts at 0 (estimates initialised to 0, L3295) and the self-tuned λ follows the '
        'estimate, not the plant gain of Table 7.5'
    ),
)
def test_tanks_lw_with_relative_lambda_keeps_the_speed_of_response() -> None:
    """Fig 7.20: λ = 300 B̂(1)^2 gives a very consistent output."""
    first, second = down_step_rise_times(run_tanks('lw_rel'))
    assert max(first, second) < 1.5 * min(first, second)


def test_tanks_lw_with_constant_lambda_does_not_keep_it() -> None:
    """Fig 7.19: λ = 1 constant, performance not maintained."""
    first, second = down_step_rise_times(run_tanks('lw_const'))
    # Measured 21 and 8 samples: more than a factor 2 apart.
    assert max(first, second) > 2.0 * min(first, second)


def test_tanks_pp_full_model_suffers_from_the_common_factor() -> None:
    """Figs 8.7 / 8.8: PP with na = 2, nb = 1 degrades (near common factor), nb = 0 does not."""
    full, reduced = run_tanks('pp', nb=1), run_tanks('pp', nb=0)
    # Measured IAE 626 against 317 and the valve at a limit 7 % against 1 % of the time: at
    # least 1.5x the IAE and 3x the saturated time.
    assert iae(full, STARTUP, TANK_SAMPLES) > 1.5 * iae(reduced, STARTUP, TANK_SAMPLES)
    sat_full = saturated_fraction(full, 0.0, 100.0, STARTUP)
    sat_reduced = saturated_fraction(reduced, 0.0, 100.0, STARTUP)
    assert sat_full > 3.0 * max(sat_reduced, 0.01)

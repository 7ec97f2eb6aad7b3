"""Issue 3, "what must be shown": the simulation studies of thesis chapters 5 and 6 as assertions.

Every test runs in-process closed loops (:class:`gpc_ros.sim.simulator.ClosedLoop`) on the true
plants of :mod:`plant_sim.linear` and measures something with a stated threshold. The thesis
tabulates no performance index (digest 4): the thresholds turn its qualitative statements into
numbers, each with the measured value it was set against (noted as "measured") and the reason.

Studies (digest sections in brackets):

1. Figs 5.12-5.16: self-tuning Process C (K_p = 20) under input and output step disturbances
   (2.5, 4.2).
2. Figs 5.6-5.8: maintenance of performance on the time-varying Process C (2.3, 2.4, 4.1).
3. Figs 5.19-5.23, 6.5, 6.6: robustness of reduced-order models through C_c (2.6, 4.4).
4. A non-finite measurement at the loop level.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
from study_helpers import (
    CorruptedMeasurement,
    PlantChange,
    ScheduledPlant,
    iae,
    iae_per_step,
    saturated_fraction,
    theta_array,
)

from gpc_ros.control.control_law import ActuatorLimits
from gpc_ros.control.gpc import GPCController, preset, second_order_reference
from gpc_ros.control.pole_placement import PPConfig, PPController
from gpc_ros.core.contracts import ModelEstimate
from gpc_ros.core.poly import Poly
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.sim.simulator import ClosedLoop, Record, Schedule
from plant_sim.linear import LinearPlant, LinearPlantConfig, make_linear_process, table_5_1_model

# ------------------------------------------------------------------------------------------
# 1. Figs 5.12-5.16: estimation under input and output step disturbances.
#
# Plant: Process C with K_p = 20 (B -> 20 B, so b0 = 0.154 is well away from zero, L2456).
# Disturbances (5.1.1): d_u = 0.1 on at 160, off at 200, on at 240, off at 280 (the literal
# reading of "applied and removed at 160, 200, 240, 280", digest 2.5 AMBIG); d_y = 0.2 over
# 400-520. Setpoint square wave 0/1 (amplitudes AMBIG): three steps to converge (20, 60, 100),
# then a down-up pair after the d_u period (300, 340) and after the d_y period (530, 570), so
# the first step after each disturbance shows what the disturbance did to the model.
#
# Estimator: full order na = 3, nb = 2, b0(0) = 1 and the rest 0, P(0) = 100 I (L2454), so
# tr_0 = 100 n_θ = 600 is held constant by the variable forgetting factor (our reading of the
# AMBIG "100 I": "with constant trace the gain stays large throughout"). No covariance
# inflation: that is the 7.2.3 start-up procedure of the experiments, not of chapter 5.
#
# Controller: DMF (4.4.1a) with N1 = 1, N2 = 10, NU = na + 1 = 4, λ = 0 and
# P = (1 - 0.5q^-1)/0.5 (digest 2.5: "DMF basic parameters AMBIG"). p1 = 0.5 asks for a
# closed-loop time constant of 1.4 samples, a demanding servo target that makes a model
# error visible in the next setpoint response. With p1 = 0.8 the same biases appear in the
# parameters, but the servo IAE only rises by 10 % after d_y (p1 = 0.9: 21 %), too small to
# call "poor". The parameter-error assertions hold for either p1.

A_C, B_C = table_5_1_model('C')
B_C20 = 20.0 * B_C
THETA_C20 = np.array([*A_C[1:], *B_C20])
N_512 = 640
SETPOINTS_512 = (
    *((0, 0.0), (20, 1.0), (60, 0.0), (100, 1.0)),
    *((300, 0.0), (340, 1.0), (530, 0.0), (570, 1.0)),
)
AFTER_DU, AFTER_DY = 299, 529  # last samples before the first step after each disturbance
STEP_AFTER_DU, STEP_AFTER_DY = 300, 530
C_08 = np.array([1.0, -0.8])


def _disturbed_c20() -> ScheduledPlant:
    changes = [
        PlantChange(160, 'input_disturbance', 0.1),
        PlantChange(200, 'input_disturbance', 0.0),
        PlantChange(240, 'input_disturbance', 0.1),
        PlantChange(280, 'input_disturbance', 0.0),
        PlantChange(400, 'output_disturbance', 0.2),
        PlantChange(520, 'output_disturbance', 0.0),
    ]
    return ScheduledPlant(LinearPlant(LinearPlantConfig.fixed(A_C, B_C20)), changes)


def _dmf_c20(C_c: Poly) -> GPCController:
    return GPCController(preset('dmf', na=3, nb=2, n2=10, P=np.array([1.0, -0.5]), C_c=C_c))


class _HatCAsDesignPolynomial:
    """ELS whose Ĉ becomes the controller's C_c at every accepted update (Fig 5.15)."""

    def __init__(self, estimator: RecursiveEstimator, controller: GPCController) -> None:
        self.estimator = estimator
        self.controller = controller
        self.config = estimator.config

    def reset(self) -> None:
        self.estimator.reset()

    def update(self, u: float, y: float, *, setpoint: float | None = None) -> ModelEstimate:
        estimate = self.estimator.update(u, y, setpoint=setpoint)
        if estimate.accepted:
            # C_e = 1, so the published noise model C_e Ĉ is Ĉ itself, already projected
            # inside |z| <= 0.99 (inverse stability, L1962).
            self.controller.retune(replace(self.controller.config, C_c=np.array(estimate.C)))
        return estimate


@functools.cache
def run_512(case: str) -> Record:
    """One run of the Figs 5.12-5.16 study; ``case`` names the figure's setting."""
    C_e, C_c, method = {
        'exact_Cc1': ((1.0,), np.array([1.0]), ''),
        'exact_Cc08': ((1.0,), C_08, ''),
        'rls_C1': ((1.0,), np.array([1.0]), 'rls'),  # Fig 5.12
        'rls_CA': (tuple(A_C), A_C, 'rls'),  # Fig 5.13
        'els_Chat': ((1.0,), np.array([1.0]), 'els'),  # Fig 5.15 (C_c replaced by Ĉ)
        'els_C08': ((1.0,), C_08, 'els'),  # Fig 5.16
    }[case]
    controller = _dmf_c20(C_c)
    schedule = Schedule(N_512, SETPOINTS_512)
    if not method:
        return ClosedLoop(_disturbed_c20(), controller, model=(A_C, B_C20)).run(schedule)
    nc = 3 if method == 'els' else 0
    n_theta = 6 + nc
    config = EstimatorConfig(
        na=3,
        nb=2,
        C_e=C_e,
        method=method,  # type: ignore[arg-type]
        nc=nc,
        trace=100.0 * n_theta,
        P0_diagonal=(100.0,) * n_theta,
        startup_samples=0,
        setpoint_samples=0,
    )
    estimator = RecursiveEstimator(config)
    if case == 'els_Chat':
        loop = ClosedLoop(
            _disturbed_c20(), controller, estimator=_HatCAsDesignPolynomial(estimator, controller)
        )
    else:
        loop = ClosedLoop(_disturbed_c20(), controller, estimator=estimator)
    return loop.run(schedule)


def parameter_error(rec: Record, sample: int) -> float:
    """``|θ̂(t) - θ| / |θ|`` over [a1 a2 a3 b0 b1 b2] (Ĉ of ELS excluded)."""
    theta = theta_array(rec)[sample, :6]
    return float(np.linalg.norm(theta - THETA_C20) / np.linalg.norm(THETA_C20))


def max_move(rec: Record, start: int, stop: int) -> float:
    """Largest |Δu| over samples ``start .. stop - 1``."""
    return float(np.max(np.abs(np.diff(rec.u[start:stop]))))


def test_fig_5_12_rls_c1_is_biased_by_output_disturbances() -> None:
    """C_e = C_c = 1: d_u leaves the model exact, d_y biases it, next servo response poorer."""
    rec, exact = run_512('rls_C1'), run_512('exact_Cc1')
    err_du, err_dy = parameter_error(rec, AFTER_DU), parameter_error(rec, AFTER_DY)
    # d_u enters the incremental model as white noise (true C_0 = 1 = C_e): no bias. 1 % is
    # far below any visible effect (measured 1e-4).
    assert err_du < 0.01
    # d_y has C_0 = A: its transient is coloured and biases the estimates (measured 0.66).
    # 10 % parameter error is well above what the unbiased settings leave (below 2 %).
    assert err_dy > 0.10
    assert err_dy > 10.0 * err_du
    iae_rls, iae_exact = iae_per_step(rec, 40), iae_per_step(exact, 40)
    # The step after d_u is as good as with the exact model (within 5 %, measured 1.00); the
    # step after d_y is poor: at least 25 % more IAE than the exact model (measured 1.43,
    # with 24 % overshoot where the exact model has none).
    assert iae_rls[STEP_AFTER_DU] < 1.05 * iae_exact[STEP_AFTER_DU]
    assert iae_rls[STEP_AFTER_DY] > 1.25 * iae_exact[STEP_AFTER_DY]


def test_fig_5_13_rls_cA_is_biased_by_input_disturbances_instead() -> None:
    """C_e = C_c = A: now d_y is the consistent noise model and d_u biases the estimates."""
    rec, exact = run_512('rls_CA'), run_512('exact_Cc1')
    err_du, err_dy = parameter_error(rec, AFTER_DU), parameter_error(rec, AFTER_DY)
    # Measured 0.85 after d_u and 0.004 after d_y: the roles of Fig 5.12 swapped.
    assert err_du > 0.30
    assert err_dy < 0.05
    iae_rls, iae_exact = iae_per_step(rec, 40), iae_per_step(exact, 40)
    # Servo step after d_u at least twice the exact-model IAE (measured 5.9x); after d_y
    # within 5 % (measured 1.01).
    assert iae_rls[STEP_AFTER_DU] > 2.0 * iae_exact[STEP_AFTER_DU]
    assert iae_rls[STEP_AFTER_DY] < 1.05 * iae_exact[STEP_AFTER_DY]


def test_fig_5_15_els_is_unbiased_but_hat_c_is_a_poor_design_polynomial() -> None:
    """ELS keeps Â, B̂ unbiased through both disturbances; Ĉ as C_c controls poorly."""
    rec, fixed = run_512('els_Chat'), run_512('els_C08')
    # Unbiased: at most 5 % parameter error at the same two probes as the RLS runs, after
    # d_u and after d_y (measured 0.004 and 0.020, against 0.66 after d_y for RLS with
    # C_e = 1 and 0.85 after d_u with C_e = A), and as the median over the d_y period
    # (measured 0.014). The onset of d_y itself moves the estimates for a few samples
    # (peak 0.074 at sample 403) before Ĉ absorbs it; that transient is not a bias.
    assert parameter_error(rec, AFTER_DU) < 0.05
    assert parameter_error(rec, AFTER_DY) < 0.05
    assert float(np.median([parameter_error(rec, t) for t in range(400, 530)])) < 0.05
    # Ĉ stays near 1 while nothing excites it (the thesis: "ĉ1 stays near 0, drifts toward a1
    # during d_y, slowly"), so the law is poor exactly where the design polynomial matters:
    # over the d_y period the IAE is at least 3x that of the same ELS with the fixed
    # C_c = 1 - 0.8q^-1 (measured 8.2x: 10.4 against 1.27; RLS with C_c = 1 gets 3.2), and
    # during the start-up convergence (samples 0-150) the largest move is at least 3x as
    # large (measured 22.6 against 2.5).
    assert iae(rec, 400, 530) > 3.0 * iae(fixed, 400, 530)
    assert max_move(rec, 0, 150) > 3.0 * max_move(fixed, 0, 150)


def test_fig_5_16_els_with_fixed_cc_is_close_to_the_exact_model() -> None:
    """ELS with C_c = 1 - 0.8q^-1: servo and regulation close to the exact-model run."""
    rec, exact = run_512('els_C08'), run_512('exact_Cc08')
    iae_els, iae_exact = iae_per_step(rec, 40), iae_per_step(exact, 40)
    # Every step after the start-up convergence (from sample 60) within 15 % of the exact
    # model's IAE (measured at most 1.085): "nearly indistinguishable from the no-MPM run".
    for step in (60, 100, 300, 340, 530, 570):
        assert iae_els[step] < 1.15 * iae_exact[step], step
    # Regulation: the d_u and d_y periods within 20 % (measured 1.02 and 1.13).
    assert iae(rec, 160, 300) < 1.20 * iae(exact, 160, 300)
    assert iae(rec, 400, 530) < 1.20 * iae(exact, 400, 530)


# ------------------------------------------------------------------------------------------
# 2. Figs 5.6-5.8: the time-varying Process C of Table 5.4 with the exact model per sample.
#
# The plant changes at 150 (t_d = 3), 250 (K_p = 100), 350 (τ_p2 = 30) and 450 (unstable,
# τ_p2 = -3), "just before each upward setpoint change" (L2363). Setpoint (AMBIG): an up-down
# pair 0 -> 1 -> 0 per segment, up at 50, 150, 250, 350, 450 and down 50 samples later.
#
# "Maintained" is measured by the IAE of each step over the 50 samples it is held, per unit
# step, with the delay segment's window started d = 3 samples late (no controller can act
# within the dead time, so the delayed response is compared by shape). The relative change
# of a segment is IAE_segment/IAE_nominal - 1, over both steps of the pair.

TV_SEGMENTS = {'nominal': (50, 0), 'delay': (150, 3), 'gain': (250, 0), 'dynamics': (350, 0)}
TV_SEGMENTS['unstable'] = (450, 0)
TV_SETPOINTS = (
    (0, 0.0),
    *((s + k, v) for s, _ in TV_SEGMENTS.values() for k, v in ((0, 1.0), (50, 0.0))),
)


@functools.cache
def run_time_varying(case: str) -> dict[str, tuple[float, float]]:
    """IAE (up, down) per segment of one configuration on the time-varying Process C."""
    config = {
        # OH: N2 not stated for Fig 5.6 (AMBIG); Clarke's default 10.
        'oh': preset('oh', na=3, nb=2, n2=10),
        # DMF of Fig 5.8: critically damped (ζ = 0.99, τ = 3) P, N2 = 10, NU = 4 (digest 2.4).
        'dmf': preset('dmf', na=3, nb=2, n2=10, P=second_order_reference(3.0, 0.99, 1.0)),
        # LW (N1 = nb + 1 = 3, NU = 4, N2 = 10): λ = 948 B(1)^2 (Fig 5.7b) or λ = 1 (Fig 5.7a).
        'lw_rel': preset('lw', na=3, nb=2, lam_rel=948.0),
        'lw_const': replace(preset('lw', na=3, nb=2), lam_rel=None, lam=1.0),
    }[case]
    plant = make_linear_process('C_time_varying')
    loop = ClosedLoop(plant, GPCController(config), model=plant.true_model)
    rec = loop.run(Schedule(550, TV_SETPOINTS))
    return {
        name: (iae(rec, s + d, s + 50), iae(rec, s + 50 + d, s + 100))
        for name, (s, d) in TV_SEGMENTS.items()
    }


def relative_change(case: str, segments: tuple[str, ...]) -> float:
    """Largest |IAE_segment/IAE_nominal - 1| over the segments and both step directions."""
    measured = run_time_varying(case)
    nominal = measured['nominal']
    return max(
        abs(value / ref - 1.0)
        for name in segments
        for value, ref in zip(measured[name], nominal, strict=True)
    )


def test_fig_5_8_dmf_maintains_performance() -> None:
    """DMF: "almost perfectly unchanged", even on the unstable process."""
    # Within 5 % on every segment including the unstable one (measured 1.4 %).
    assert relative_change('dmf', ('delay', 'gain', 'dynamics', 'unstable')) < 0.05
    # Identical for the gain change: the design is gain invariant (to rounding).
    assert relative_change('dmf', ('gain',)) < 1e-6


def test_fig_5_6_oh_maintains_performance_until_the_plant_is_unstable() -> None:
    """OH: identical after the gain change, very similar after delay and dynamics changes."""
    assert relative_change('oh', ('gain',)) < 1e-6
    # "Very similar": within 35 % (measured 18 % faster with the delay, where the fixed N2
    # covers 3 samples less of the response, and 26 % slower with τ_p2 = 30). The constant-λ
    # LW below changes by 63 % and 180 % on the same segments.
    assert relative_change('oh', ('delay', 'dynamics')) < 0.35
    # "Much more sluggish only once the plant is unstable": at least twice the nominal IAE
    # (measured 2.6x).
    up, down = run_time_varying('oh')['unstable']
    nominal_up, _ = run_time_varying('oh')['nominal']
    assert min(up, down) > 2.0 * nominal_up


def test_fig_5_7b_lw_with_lambda_proportional_to_b1_squared_maintains_performance() -> None:
    """λ = 948 B(1)^2 (0.0134 to 10000): gain invariant and almost invariant to the rest."""
    assert relative_change('lw_rel', ('gain',)) < 0.01  # measured 0.3 %
    # "Almost invariant" to delay and dynamics: within 10 % (measured 5.1 %).
    assert relative_change('lw_rel', ('delay', 'dynamics')) < 0.10


def test_fig_5_7a_lw_with_constant_lambda_does_not() -> None:
    """λ = 1: near-deadbeat at K_p = 100, sluggish at τ_p2 = 30."""
    measured = run_time_varying('lw_const')
    nominal_up = measured['nominal'][0]
    # At K_p = 100, λ = 1 is a 10^-4 relative weighting: IAE falls to under half the nominal
    # (measured 0.37x); at τ_p2 = 30 it at least doubles (measured 2.8x up, 2.3x down). Both
    # are far outside the 10 % of the λ_rel run above.
    assert max(measured['gain']) < 0.5 * nominal_up
    assert min(measured['dynamics']) > 2.0 * nominal_up


# ------------------------------------------------------------------------------------------
# 3. Model-plant mismatch (Table 5.8, Figs 5.19-5.23, 6.5, 6.6): fixed first-order ROMs on the
# true plants, a unit setpoint step at sample 5, u clamped to ±5 (as in Fig 5.19, L2560) in
# the plant and in the law (anti-windup). 300 samples (30 s for F with T_s = 0.1).
#
# Unstable: the output oscillates with a growing envelope until u reaches its limits and a
# limit cycle remains: u at a limit for at least 10 % of the second half and |y - w| above 0.5
# somewhere in the last quarter. Stable: u never at a limit after sample 20, |y - w| < 0.02
# over the last quarter (noise-free plant).

ROMS = {
    'F': (np.array([1.0, -0.93]), np.array([0.145])),  # Table 5.5, C_e = (1 - 0.9q^-1)^2
    'C': (np.array([1.0, -0.94]), np.array([0.080])),  # Table 5.6
}
U_LIMIT = 5.0
N_MPM = 300


@functools.cache
def run_mismatch(process: str, config: str, c1: float) -> Record:
    limits = ActuatorLimits(-U_LIMIT, U_LIMIT)
    C_c = np.array([1.0, -c1]) if c1 else np.array([1.0])
    P = np.array([1.0, -0.8])
    controller: GPCController | PPController
    if config == 'oh':
        controller = GPCController(preset('oh', na=1, nb=0, n2=10, C_c=C_c, limits=limits))
    elif config == 'lw':
        cfg = preset('lw', na=1, nb=0, C_c=C_c, limits=limits)  # N1 = 1, NU = 2, N2 = 10
        controller = GPCController(replace(cfg, lam_rel=None, lam=1.0))
    elif config == 'dmf':
        controller = GPCController(preset('dmf', na=1, nb=0, P=P, C_c=C_c, limits=limits))
    else:
        controller = PPController(PPConfig(P=P, C_c=C_c, limits=limits))
    plant = make_linear_process(process, u_min=-U_LIMIT, u_max=U_LIMIT)
    loop = ClosedLoop(plant, controller, model=ROMS[process])
    return loop.run(Schedule(N_MPM, ((0, 0.0), (5, 1.0))))


def is_unstable(rec: Record) -> bool:
    half, quarter = N_MPM // 2, 3 * N_MPM // 4
    late_error = float(np.max(np.abs(rec.y[quarter:] - rec.w[quarter:])))
    return saturated_fraction(rec, -U_LIMIT, U_LIMIT, half) >= 0.10 and late_error > 0.5


def is_settled(rec: Record) -> bool:
    quarter = 3 * N_MPM // 4
    late_error = float(np.max(np.abs(rec.y[quarter:] - rec.w[quarter:])))
    return saturated_fraction(rec, -U_LIMIT, U_LIMIT, 20) == 0.0 and late_error < 0.02


# (process, configuration) of the digest 4.4 table whose C_c = 1 design is unstable.
MISMATCH_UNSTABLE = [('F', 'oh'), ('F', 'dmf'), ('F', 'pp'), ('C', 'oh'), ('C', 'pp')]


@pytest.mark.parametrize(('process', 'config'), MISMATCH_UNSTABLE)
def test_reduced_model_cc1_is_unstable_and_cc_09_stabilises(process: str, config: str) -> None:
    """Figs 5.19 (F OH N2 = 10), 5.22 (F DMF p1 = 0.8), 6.5 (F PP), 5.23 (C OH), 6.6 (C PP)."""
    # Measured for C_c = 1: u at a limit 25 % (F) to 52 % (C) of the second half, |y - w| up
    # to 0.96 in the last quarter. With C_c = 1 - 0.9q^-1: never at a limit, error 0 at the
    # end (digest: max |pole| 0.92 / 0.93).
    assert is_unstable(run_mismatch(process, config, 0.0))
    assert is_settled(run_mismatch(process, config, 0.9))


def test_fig_5_21_lw_lambda_1_cc_damps_the_oscillations() -> None:
    """F, LW λ = 1: stable with C_c = 1 (λ >= 0.16, Fig 5.20) but ringing; C_c damps it."""
    ringing, damped = run_mismatch('F', 'lw', 0.0), run_mismatch('F', 'lw', 0.9)
    # Both settle (λ = 1 is above the stability boundary 0.16).
    assert is_settled(ringing)
    assert is_settled(damped)

    def total_variation(rec: Record) -> float:
        return float(np.sum(np.abs(np.diff(rec.u))))

    def sign_changes(rec: Record) -> int:
        e = rec.y[6:] - rec.w[6:]
        return int(np.sum(np.diff(np.sign(e)) != 0))

    # C_c = 1 rings at the unmodelled high frequency: the input travels at least twice as far
    # (measured 5.2 against 1.7) and the error changes sign at least 10x more often (measured
    # 64 against 2).
    assert total_variation(ringing) > 2.0 * total_variation(damped)
    assert sign_changes(ringing) > 10 * max(sign_changes(damped), 1)


# ------------------------------------------------------------------------------------------
# 4. A non-finite measurement at the loop level.
#
# Self-tuning OH GPC (na = 3, nb = 2) on Process C (K_p = 20) with a square-wave setpoint;
# y(NAN_SAMPLE) is replaced by NaN on its way to the loop. The estimator contract
# (estimation.RecursiveEstimator): a non-finite y is held at its last finite value, never
# used, and learning pauses for hold_window() samples (the regression rows that contain the
# substituted value). So the estimates are NOT those of a run where that sample is repeated
# (which learns from the repeated value), and the law holds u at the NaN sample rather than
# acting on a repeated y: the test checks that contract, and that the difference from the
# repeated-sample run is small.

NAN_SAMPLE = 90


def _nan_loop(value: float | None) -> tuple[Record, RecursiveEstimator]:
    config = EstimatorConfig(
        na=3, nb=2, trace=6.0, P0_diagonal=(1.0,) * 6, startup_samples=0, setpoint_samples=0
    )
    estimator = RecursiveEstimator(config)
    plant = CorruptedMeasurement(
        LinearPlant(LinearPlantConfig.fixed(A_C, B_C20)), [NAN_SAMPLE], value
    )
    controller = GPCController(preset('oh', na=3, nb=2, n2=10))
    setpoints = tuple((k, float(k // 20 % 2)) for k in range(0, 200, 20))
    rec = ClosedLoop(plant, controller, estimator=estimator).run(Schedule(200, setpoints))
    return rec, estimator


def test_non_finite_measurement_never_reaches_the_estimator() -> None:
    rec, estimator = _nan_loop(math.nan)
    held, _ = _nan_loop(None)
    assert math.isnan(rec.y[NAN_SAMPLE])  # the NaN did reach the loop
    theta = theta_array(rec)
    assert np.all(np.isfinite(theta))
    assert np.all(np.isfinite(rec.u))
    assert np.all(np.isfinite(estimator.state.P))
    assert not rec.accepted[NAN_SAMPLE]
    # Frozen through the hold window: every estimate from the NaN sample on equals the one
    # before it, exactly.
    window = estimator.config.hold_window()
    before = theta[NAN_SAMPLE - 1]
    for t in range(NAN_SAMPLE, NAN_SAMPLE + window + 1):
        assert np.array_equal(theta[t], before), t
    # Up to the NaN both runs are the same run, bit for bit.
    assert np.array_equal(theta[:NAN_SAMPLE], theta_array(held)[:NAN_SAMPLE])
    assert np.array_equal(rec.u[:NAN_SAMPLE], held.u[:NAN_SAMPLE])
    # The paused learning costs nothing visible: the output stays within 0.1 (a tenth of the
    # unit setpoint steps; measured 0.062) of the run with the repeated sample throughout.
    finite = np.isfinite(rec.y)
    assert float(np.max(np.abs(rec.y[finite] - held.y[finite]))) < 0.1

"""Estimation faults in-process: a long spell without excitation followed by a large process
change, a model with near common factors for pole placement, a sign change of the gain.

Each test asserts the designed reaction: no non-finite value anywhere, u within its limits and
y bounded; the parameter-estimation supervisor keeps the last good model and says why
(``gain_sign``), the pole-placement condition guard keeps the last well-conditioned law, and the
operations supervisor detects the instability and acts (detune, backup PI, alarm).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from gpc_ros.control.control_law import ActuatorLimits
from gpc_ros.control.gpc_controller import GPCController
from gpc_ros.control.gpc_tuning import preset
from gpc_ros.control.pid import PIDConfig, PIDController
from gpc_ros.control.pole_placement import PPConfig, PPController
from gpc_ros.core.contracts import ModelEstimate
from gpc_ros.core.poly import zoh_discretize
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.sim.simulator import ClosedLoop, Record, Schedule
from gpc_ros.supervision.config import SupervisorConfig
from gpc_ros.supervision.supervised import SupervisedController
from gpc_ros.supervision.supervisor import Supervisor
from plant_sim.linear import LinearPlant, LinearPlantConfig, ModelSegment

A1, B1 = zoh_discretize([1.0], [10.0, 1.0], 1.0)  # Process A: 1/(1 + 10 s), Ts = 1 s
LIMITS = ActuatorLimits(u_min=-20.0, u_max=20.0)


def _plant(*segments: tuple[int, np.ndarray, np.ndarray], noise: float = 0.0) -> LinearPlant:
    return LinearPlant(
        LinearPlantConfig(
            tuple(ModelSegment(t, A, B) for t, A, B in segments), noise_std=noise, seed=4
        )
    )


def _finite(rec: Record) -> None:
    theta = np.array([(*a, *b) for a, b in rec.theta])
    for name, values in (('y', rec.y), ('u', rec.u), ('theta', theta)):
        assert np.all(np.isfinite(values)), f'non-finite {name}'
    assert np.all(rec.u >= LIMITS.u_min) and np.all(rec.u <= LIMITS.u_max)


def _gain(A: tuple[float, ...], B: tuple[float, ...]) -> float:
    return sum(B) / sum(A)


QUIET = int(os.environ.get('GPC_FAULTS_QUIET_SAMPLES', '10000'))


def test_no_excitation_then_large_process_change() -> None:
    """QUIET samples (10,000; ``GPC_FAULTS_QUIET_SAMPLES`` for more: 1e5 passes too, 26 s) at a
    constant setpoint without noise (no excitation once settled), then the gain x5 and the time
    constant x3 with setpoint steps every 50 samples: theta does not drift while nothing is
    excited (the constant-trace forgetting has nothing to forget), the change gives a bounded
    excursion, the estimated gain moves from about 0.5 to the new gain (measured 4.2 after 500
    samples) and the loop tracks again."""
    quiet, after = QUIET, 600
    A2, B2 = zoh_discretize([5.0], [30.0, 1.0], 1.0)
    plant = _plant((0, A1, B1), (quiet, A2, B2))
    estimator = RecursiveEstimator(EstimatorConfig(na=1, nb=0, trace=1.0))
    controller = GPCController(preset('oh', na=1, nb=0, n2=10, sample_time_s=1.0, limits=LIMITS))
    n = quiet + after
    steps = [(quiet + 100 + k, 2.0 if (k // 50) % 2 == 0 else 1.0) for k in range(0, 500, 50)]
    setpoints = [(0, 0.0), (10, 1.0), *steps]
    rec = ClosedLoop(plant, controller, estimator=estimator).run(
        Schedule(n_samples=n, setpoints=setpoints)
    )
    _finite(rec)
    theta = np.array([(*a, *b) for a, b in rec.theta])
    # settled long before the change: no drift of theta over the quiet spell
    assert np.max(np.abs(theta[quiet - 1] - theta[2000])) < 1e-9
    assert abs(rec.y[quiet - 1] - 1.0) < 1e-6
    # the change: bounded excursion, the new gain (5) found, tracking of the new setpoint
    assert np.max(np.abs(rec.y[quiet:] - rec.w[quiet:])) < 5.0
    assert _gain(*rec.theta[quiet - 1]) < 1.0
    gain = _gain(*rec.theta[-1])
    assert 3.5 < gain < 6.5, gain
    assert np.max(np.abs(rec.y[-20:] - rec.w[-20:])) < 0.02
    P = estimator.state.P
    assert np.all(np.isfinite(P)) and np.all(np.linalg.eigvalsh(P) > 0.0)


def test_pp_near_common_factor_keeps_the_last_law() -> None:
    """A model whose A Δ and B nearly share a factor (a zero at 0.9 + 1e-7 beside the pole at
    0.9): the condition guard does not use it, keeps the last well-conditioned law, says so,
    and the output stays finite."""
    pp = PPController(PPConfig(P=np.array([1.0, -0.7]), limits=LIMITS))
    A = np.convolve([1.0, -0.9], [1.0, -0.5])
    good_B = np.array([0.1, 0.05])
    assert pp.set_model(A, good_B)
    law = pp.diagnostics.R, pp.diagnostics.S
    near = 0.1 * np.array([1.0, -(0.9 + 1e-7)])  # B = 0.1 (1 - 0.9000001 q^-1)
    assert not pp.set_model(A, near)
    diag = pp.diagnostics
    assert diag.held_last_law and 'ill-conditioned' in diag.design_error
    assert law == (diag.R, diag.S)
    u = [pp.step(1.0, 0.1 * k, u_applied=None) for k in range(20)]
    assert all(math.isfinite(v) and LIMITS.u_min <= v <= LIMITS.u_max for v in u)


def test_pp_adaptive_with_overparametrised_model_stays_bounded() -> None:
    """Self-tuning PP with na = 2, nb = 1 on the first-order Process A: the estimated model has
    a near common factor for long stretches; the guard keeps the loop bounded and finite."""
    plant = _plant((0, A1, B1), noise=0.01)
    estimator = RecursiveEstimator(EstimatorConfig(na=2, nb=1, trace=1.0, gain_sign=1))
    pp = PPController(PPConfig(P=np.array([1.0, -0.7]), limits=LIMITS))
    steps = [(0, 0.0), *[(k, float((k // 100) % 2)) for k in range(20, 3000, 100)]]
    rec = ClosedLoop(plant, pp, estimator=estimator).run(Schedule(n_samples=3000, setpoints=steps))
    _finite(rec)
    assert np.max(np.abs(rec.y)) < 25.0
    err = np.abs(rec.y - rec.w)[-200:]
    assert np.median(err) < 0.1, np.median(err)


def _sign_change_run(
    gain_sign: int,
) -> tuple[Record, Supervisor, SupervisedController, list[tuple[int, str]]]:
    flip, n = 300, 1500
    plant = _plant((0, A1, B1), (flip, A1, -B1), noise=0.005)
    estimator = RecursiveEstimator(EstimatorConfig(na=1, nb=0, trace=1.0, gain_sign=gain_sign))
    reasons: list[tuple[int, str]] = []
    base_update = estimator.update

    def update(u: float, y: float, *, setpoint: float | None = None) -> ModelEstimate:
        est = base_update(u, y, setpoint=setpoint)
        if not est.accepted:
            reasons.append((len(reasons), est.reason))
        return est

    estimator.update = update  # type: ignore[method-assign]
    cfg = preset('oh', na=1, nb=0, n2=10, sample_time_s=1.0, limits=LIMITS)
    sup = Supervisor(
        SupervisorConfig(
            sample_time_s=1.0,
            servo_objective='none',
            regulatory_objective='none',
            n2_bounds=(2, 30),
            recovery_samples=30,
            backup=True,
            max_returns=1,
        ),
        cfg,
    )
    pi = PIDController(
        PIDConfig(K_c=1.0, tau_i_s=10.0, sample_time_s=1.0, form='i_on_sp', limits=LIMITS)
    )
    ctrl = SupervisedController(GPCController(cfg), pi, supervisor=sup, start_from='mean')
    steps = [(0, 0.0), *[(k, float((k // 150) % 2)) for k in range(20, n, 150)]]
    rec = ClosedLoop(plant, ctrl, estimator=estimator, supervisor=sup).run(
        Schedule(n_samples=n, setpoints=steps)
    )
    return rec, sup, ctrl, reasons


def test_gain_sign_change_unknown_sign_readapts() -> None:
    """gain_sign 0 (not enforced): the estimator follows the sign change, the loop re-converges;
    the operations supervisor may see the transient but the end tracks the setpoint."""
    rec, _, _, _ = _sign_change_run(0)
    _finite(rec)
    assert _gain(*rec.theta[-1]) < 0.0
    assert np.max(np.abs(rec.y)) < 25.0
    err = np.abs(rec.y - rec.w)[-100:]
    assert np.median(err) < 0.1, np.median(err)


def test_gain_sign_change_against_the_configured_sign() -> None:
    """gain_sign +1 (the operator's statement) and the process gain turns negative: the
    estimation supervisor rejects every update with the wrong sign and says so, the model
    keeps its positive gain, the operations supervisor detects the resulting instability and
    acts (detune, then the backup PI, then an operator alarm: the backup has the wrong sign
    too); u never leaves its limits, y stays bounded by the plant gain times the limits."""
    rec, sup, _, reasons = _sign_change_run(1)
    _finite(rec)
    assert all(_gain(*theta) > 0.0 for theta in rec.theta)
    assert any('gain_sign' in reason for _, reason in reasons), reasons[:3]
    kinds = [d.kind for d in sup.decisions]
    assert any(d.kind == 'instability' and d.sample > 300 for d in sup.decisions), kinds
    assert {'detune', 'backup'} & set(kinds) or 'alarm' in kinds, kinds
    k_plant = abs(_gain(tuple(A1), tuple(B1)))
    assert np.max(np.abs(rec.y)) <= k_plant * LIMITS.u_max * 1.05 + 0.1


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason='open (issue 15 item 2): the level test fires 20 samples after the setpoint step at '
    "170 ('filtered |Δu| 0.1255 above 4 x its slow level 0.01836') on this stable low-noise "
    'loop; the absolute du_floor 0.1, replaced by floors measured on the loop, had hidden it',
)
def test_no_instability_alarm_before_the_gain_flip() -> None:
    _, sup, _, _ = _sign_change_run(1)
    early = [d for d in sup.decisions if d.kind == 'instability' and d.sample <= 300]
    assert early == [], early


def test_time_varying_process_c_diverges_only_after_escaping() -> None:
    """The soak's time-varying Process C (Table 5.4): under |u| <= 20 a segment diverges only
    once its state has left the set an admissible input can hold after the switch to the
    unstable process (``soak.plants.escape_sample``), and then at the open-loop rate e^(1/3);
    the same loop with the wide actuator stays bounded (seed 2 escapes, seed 1 does not)."""
    from soak.plants import WIDE
    from soak.run import DIVERGED, run_segment

    escaped = run_segment(('C_time_varying', 600, 2))
    assert escaped.non_finite == 0 and escaped.max_abs_y > DIVERGED
    assert 450 < escaped.escaped_at < 470, escaped
    assert escaped.growth_rate == pytest.approx(math.exp(1 / 3), rel=1e-9)
    held = run_segment(('C_time_varying', 600, 1))
    assert held.escaped_at == -1 and held.max_abs_y < 1e3
    wide = run_segment((WIDE, 600, 2))
    assert wide.escaped_at == -1 and wide.max_abs_y < DIVERGED and wide.non_finite == 0

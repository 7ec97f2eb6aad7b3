"""Velocity PID (thesis 2.4, 3.3): unit, equivalence and behaviour tests.

Tolerances are stated where they are used, with the reason.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pytest
from numpy.testing import assert_allclose

from gpc_ros.control.control_law import ActuatorLimits
from gpc_ros.control.gpc import GPCConfig, GPCController, design_gpc, pid_equivalent
from gpc_ros.control.pid import PIDConfig, PIDController, pid_law
from gpc_ros.core.poly import Poly, from_roots

A2 = from_roots([0.8, 0.5])  # 1 - 1.3q^-1 + 0.4q^-2
B0 = np.array([0.25])
TS = 2.0
Signal = Sequence[float] | npt.NDArray[np.float64]  # a list or an array of samples


class Plant:
    """``A y(t) = B (u + d_u)(t-1)`` plus an output disturbance ``d_y``, from rest."""

    def __init__(self, A: Poly, B: Poly) -> None:
        self.A, self.B = A, B
        self.y: list[float] = []
        self.u: list[float] = []

    def output(self, d_u_hist: Signal) -> float:
        t = len(self.y)
        acc = 0.0
        for i in range(1, self.A.size):
            if t - i >= 0:
                acc -= self.A[i] * self.y[t - i]
        for j in range(self.B.size):
            if t - 1 - j >= 0:
                acc += self.B[j] * (self.u[t - 1 - j] + d_u_hist[t - 1 - j])
        self.y.append(acc)
        return acc


def simulate(
    ctrl: PIDController | GPCController,
    A: Poly,
    B: Poly,
    w: Signal,
    *,
    d_u: Signal | None = None,
    d_y: Signal | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    n = len(w)
    d_u_arr = np.zeros(n) if d_u is None else np.asarray(d_u, dtype=float)
    d_y_arr = np.zeros(n) if d_y is None else np.asarray(d_y, dtype=float)
    plant = Plant(A, B)
    ys = np.zeros(n)
    for t in range(n):
        y = plant.output(d_u_arr) + d_y_arr[t]
        ys[t] = y
        plant.u.append(ctrl.step(float(w[t]), y))
    return np.array(plant.u), ys


def steps(n: int, levels: Sequence[tuple[int, float]]) -> np.ndarray:
    w = np.zeros(n)
    for start, level in levels:
        w[start:] = level
    return w


# ------------------------------------------------------------------------------------------
# The law


def test_law_coefficients_per_form() -> None:
    k, ts, ti, td = 2.0, 1.0, 4.0, 0.5
    a, b = ts / ti, td / ts
    s = [k * (1 + a + b), -k * (1 + 2 * b), k * b]  # (2.4.1, 2.4.5-2.4.8)
    cfg = PIDConfig(K_c=k, tau_i_s=ti, tau_d_s=td, sample_time_s=ts)
    expected_r = {
        'error': s,  # (2.4.1)
        'pid_on_sp': s,  # (3.3.4, 3.3.7a)
        'pi_on_sp': [k * (1 + a), -k],  # (3.3.5, 3.3.7b)
        'i_on_sp': [k * a],  # (2.4.2, 3.3.7c)
    }
    for form, r in expected_r.items():
        law = pid_law(dataclasses.replace(cfg, form=form))  # type: ignore[arg-type]
        # One multiplication per coefficient: equal to rounding.
        assert_allclose(law.T, [1.0], rtol=0)
        assert_allclose(law.S, s, rtol=1e-15)
        assert_allclose(law.R, r, rtol=1e-15)
        assert sum(law.R) == pytest.approx(sum(law.S), rel=1e-14)  # R(1) = S(1): no offset
        # (2.4.10) gives the constants back.
        gains = pid_equivalent(law, ts)
        assert gains is not None
        assert gains.K_c == pytest.approx(k, rel=1e-14)
        assert gains.tau_i_s == pytest.approx(ti, rel=1e-14)
        assert gains.tau_d_s == pytest.approx(td, rel=1e-14)


def test_pi_has_two_coefficients() -> None:
    law = pid_law(PIDConfig(K_c=1.5, tau_i_s=3.0))
    assert law.S.size == 2  # τ_D = 0: the s2 term is dropped (3.3.13)


@pytest.mark.parametrize(
    ('kwargs', 'pattern'),
    [
        ({'K_c': 0.0}, r'K_c: .*non-zero number, got 0\.0'),
        ({'K_c': math.nan}, r'K_c: .*got nan'),
        ({'K_c': math.inf}, r'K_c: .*got inf'),
        ({'K_c': '1'}, r"K_c: must be a number, got '1'"),
        ({'tau_i_s': 0.0}, r'tau_i_s: .*positive and finite, got 0\.0'),
        ({'tau_i_s': -2.0}, r'tau_i_s: .*got -2\.0'),
        ({'tau_i_s': math.inf}, r'tau_i_s: .*got inf'),
        ({'tau_i_s': math.nan}, r'tau_i_s: .*got nan'),
        ({'tau_d_s': -0.1}, r'tau_d_s: .*>= 0, got -0\.1'),
        ({'tau_d_s': math.nan}, r'tau_d_s: .*got nan'),
        ({'sample_time_s': 0.0}, r'sample_time_s: .*got 0\.0'),
        ({'sample_time_s': -1.0}, r'sample_time_s: .*got -1\.0'),
        ({'form': 'derivative_on_pv'}, r"form: must be one of .*got 'derivative_on_pv'"),
        ({'limits': None}, r'limits: must be an ActuatorLimits, got None'),
    ],
)
def test_config_rejects(kwargs: dict[str, object], pattern: str) -> None:
    base: dict[str, object] = {'K_c': 1.0, 'tau_i_s': 10.0}
    base.update(kwargs)
    with pytest.raises(ValueError, match=pattern):
        PIDConfig(**base)  # type: ignore[arg-type]


def test_negative_gain_is_allowed() -> None:
    # Reverse-acting loops (the interacting tanks, K_p ~ -5 cm/%) need K_c < 0.
    assert pid_law(PIDConfig(K_c=-0.3, tau_i_s=50.0)).S[0] < 0


# ------------------------------------------------------------------------------------------
# Behaviour


def _config(form: str) -> PIDConfig:
    return PIDConfig(K_c=1.2, tau_i_s=6.0, tau_d_s=1.0, form=form, sample_time_s=TS)  # type: ignore[arg-type]


FORMS = ('error', 'pid_on_sp', 'pi_on_sp', 'i_on_sp')


def test_forms_same_load_response_different_setpoint_response() -> None:
    n = 150
    d_u = steps(n, [(10, 0.5), (80, -0.3)])
    d_y = steps(n, [(50, 0.2)])
    runs = {
        f: simulate(PIDController(_config(f)), A2, B0, np.zeros(n), d_u=d_u, d_y=d_y)
        for f in FORMS
    }
    # With a constant setpoint R acts on a constant: R w = R(1) w for all forms, so the laws
    # are identical (up to the order of the additions: 1e-12 on signals of order 1).
    for form in FORMS[1:]:
        assert_allclose(runs[form][0], runs['error'][0], rtol=0, atol=1e-12)
    # Setpoint step: the first move is R(q^-1) acting on the step, r0 * Δw.
    n = 100
    w = steps(n, [(5, 1.0)])
    first: dict[str, float] = {}
    finals: dict[str, float] = {}
    for form in FORMS:
        u, y = simulate(PIDController(_config(form)), A2, B0, w)
        first[form] = u[5]
        finals[form] = y[-1]
    k, a, b = 1.2, TS / 6.0, 1.0 / TS
    assert first['error'] == pytest.approx(k * (1 + a + b), rel=1e-12)  # full kick
    assert first['pid_on_sp'] == first['error']
    assert first['pi_on_sp'] == pytest.approx(k * (1 + a), rel=1e-12)  # no derivative kick
    assert first['i_on_sp'] == pytest.approx(k * a, rel=1e-12)  # no proportional kick
    # All reach the setpoint: the closed loop is stable with these constants, slowest pole
    # well below 0.9, so after 95 samples the error is below 1e-3.
    for form in FORMS:
        assert finals[form] == pytest.approx(1.0, abs=1e-3)


def test_anti_windup_recovers_when_error_changes_sign() -> None:
    # PI in velocity form with saturation: u stays within the limits and leaves the limit on
    # the sample the error changes sign at the latest (the next increment starts from the
    # applied value, 7.2.2). A positional PI without anti-windup stays saturated longer.
    A, B = np.array([1.0, -0.9]), np.array([0.1])
    k, ti = 2.0, 5.0
    lim = ActuatorLimits(u_min=0.0, u_max=1.5)
    cfg = PIDConfig(K_c=k, tau_i_s=ti, form='error', sample_time_s=1.0, limits=lim)
    n = 200
    w = steps(n, [(5, 1.3)])  # needs u = 1.3 at steady state: reachable, little headroom
    u, y = simulate(PIDController(cfg), A, B, w)
    assert np.all((u >= 0.0) & (u <= 1.5))
    assert np.any(u == 1.5)  # saturated at first
    e = w - y
    sign_change = int(np.argmax((e < 0) & (np.arange(n) > 5)))
    assert sign_change > 0
    # The increment K_c (Δe + (T_s/τ_I) e) turns negative as soon as the falling error's
    # proportional part outweighs the integral part, which is at the latest when e < 0.
    release = int(np.argmax((u < 1.5) & (np.arange(n) > 5)))
    assert 5 < release <= sign_change
    # Reference: positional PI u = K_c (e + (T_s/τ_I) Σ e), clamped, integral unbounded.
    plant = {'y': [0.0], 'u': [0.0]}
    integral = 0.0
    u_pos = np.zeros(n)
    for t in range(n):
        yt = 0.9 * plant['y'][-1] + 0.1 * plant['u'][-1] if t else 0.0
        plant['y'].append(yt)
        et = w[t] - yt
        integral += et
        u_pos[t] = lim.clamp(k * (et + integral / ti))
        plant['u'].append(u_pos[t])
    pos_e = w - np.array(plant['y'][1:])
    pos_change = int(np.argmax((pos_e < 0) & (np.arange(n) > 5)))
    pos_release = int(np.argmax((u_pos < 1.5) & (np.arange(n) > pos_change)))
    # Windup: it stays at the limit 31 samples after its error changed sign (computed for
    # this loop), and overshoots by 15 % against 0.6 % for the velocity form.
    assert pos_release > pos_change + 20
    assert np.max(y) < 1.3 * 1.01
    assert np.max(plant['y']) > 1.3 * 1.1


def test_bumpless_manual_to_auto() -> None:
    A, B = np.array([1.0, -0.9]), np.array([0.1])
    ctrl = PIDController(PIDConfig(K_c=2.0, tau_i_s=5.0, tau_d_s=0.5, form='i_on_sp'))
    plant = Plant(A, B)
    zeros = np.zeros(500)
    ctrl.set_mode('manual', 0.7)
    for _ in range(400):  # manual: y settles at K_p u = 0.7 (0.9^400 ~ 5e-19)
        plant.u.append(ctrl.step(0.0, plant.output(zeros)))
    assert plant.u[-1] == 0.7
    y_ss = plant.y[-1]
    assert y_ss == pytest.approx(0.7 * 0.1 / 0.1, rel=1e-8)  # K_p = B(1)/A(1) = 1
    # Setpoint equal to the measurement at the switch: no bump at all.
    ctrl.set_mode('auto')
    u_switch = ctrl.step(y_ss, plant.output(zeros))
    plant.u.append(u_switch)
    assert u_switch == pytest.approx(0.7, abs=1e-12)
    # A new setpoint in automatic: the I-on-SP form moves only by its integral term.
    y_now = plant.output(zeros)
    u_next = ctrl.step(y_ss + 1.0, y_now)
    assert u_next - u_switch == pytest.approx(2.0 * 1.0 / 5.0 * 1.0, abs=1e-9)


def test_retune_keeps_state_and_set_model_is_noop() -> None:
    A, B = np.array([1.0, -0.9]), np.array([0.1])
    ctrl = PIDController(PIDConfig(K_c=2.0, tau_i_s=5.0))
    u, y = simulate(ctrl, A, B, steps(200, [(0, 1.0)]))
    assert ctrl.set_model(np.array([1.0, -0.5]), np.array([3.0])) is True
    assert ctrl.law.S.tolist() == pid_law(PIDConfig(K_c=2.0, tau_i_s=5.0)).S.tolist()
    # At steady state (error 0, constant y) a retune changes nothing: no bump.
    ctrl.retune(PIDConfig(K_c=5.0, tau_i_s=1.0, tau_d_s=2.0))
    assert ctrl.step(1.0, float(y[-1])) == pytest.approx(u[-1], abs=1e-9)
    assert ctrl.diagnostics.K_c == 5.0
    assert tuple(ctrl.law.S.tolist()) == ctrl.diagnostics.S
    ctrl.reset(u=0.0, y=0.0)
    assert ctrl.runtime.u == 0.0


def test_non_finite_measurement_holds() -> None:
    ctrl = PIDController(PIDConfig(K_c=1.0, tau_i_s=2.0), u0=0.3)
    assert ctrl.step(1.0, math.nan) == 0.3


def test_an_accepted_gain_that_overflows_u_holds_the_output() -> None:
    """K_c = 1e307 with T_s/tau_I = 10 is a valid PID (S = [1.1e308, -1e307], finite), yet the
    inputs of test_faults_params' check (w = 1, y = 0.1 k) take u past the float range at the
    second sample (1.1e308 + 0.89e308): the Hypothesis finding ``u = inf after an accepted
    set``. The controller holds the last output instead and says why."""
    config = PIDConfig(K_c=1e307, tau_i_s=0.1, sample_time_s=1.0)
    ctrl = PIDController(config)
    u = [ctrl.step(1.0, 0.1 * k) for k in range(5)]
    assert u[0] == pytest.approx(1.1e308)
    assert all(math.isfinite(v) for v in u), u
    assert u[1] == u[0]  # held: 1.1e308 + 0.89e308 is inf
    assert ctrl.runtime.last_event.startswith('held output: the increment')


def test_a_huge_gain_in_a_closed_loop_never_gives_a_non_finite_u() -> None:
    """K_c = 1e300 is far from the coefficient check, but against a plant its u times the
    measurement overflows within two samples (S y = 1e300 * 1e299): u stays finite."""
    ctrl = PIDController(PIDConfig(K_c=1e300, tau_i_s=10.0, sample_time_s=1.0))
    y = 0.0
    for _ in range(50):
        u = ctrl.step(1.0, y)
        assert math.isfinite(u), u
        y = 0.9 * y + 0.1 * u  # y(t+1) = 0.9 y(t) + 0.1 u(t), finite as long as u is


# ------------------------------------------------------------------------------------------
# Equivalence with GPC (2.4.3-2.4.10)


@pytest.mark.parametrize(
    'config',
    [
        GPCConfig(n2=10),  # OH
        GPCConfig(n2=10, nu=2, lam=0.5),  # LW-like
        GPCConfig(n2=10, nu=3, P=np.array([1.0, -0.7])),  # DMF
    ],
)
def test_gpc_na2_nb0_is_an_i_on_sp_pid(config: GPCConfig) -> None:
    # GPC with na = 2, nb = 0, C = 1 has T = 1, R = Σh_j = S(1): the "I on SP" PID whose
    # constants (2.4.10) reproduce the same control sequence.
    cfg = dataclasses.replace(config, sample_time_s=TS)
    law = design_gpc(A2, B0, cfg).law
    gains = pid_equivalent(law, TS)
    assert gains is not None
    gpc = GPCController(cfg)
    assert gpc.set_model(A2, B0)
    pid = PIDController(PIDConfig.from_gains(gains, form='i_on_sp', sample_time_s=TS))
    n = 120
    w = steps(n, [(5, 1.0), (60, -0.5)])
    d_u = steps(n, [(30, 0.2), (90, 0.0)])
    u_gpc, _ = simulate(gpc, A2, B0, w, d_u=d_u)
    u_pid, _ = simulate(pid, A2, B0, w, d_u=d_u)
    # Same law, coefficients recomputed through (2.4.10) and back: 1e-10 on u of order 1.
    assert_allclose(u_pid, u_gpc, rtol=0, atol=1e-10)


def test_from_gains_rejects_negative_derivative_time() -> None:
    from gpc_ros.control.gpc import PIDGains

    with pytest.raises(ValueError, match=r'tau_d_s: .*got -1\.0'):
        PIDConfig.from_gains(PIDGains(K_c=1.0, tau_i_s=2.0, tau_d_s=-1.0))

"""Unit tests of the GPC controller and the incremental law runtime: behaviour of a real
controller (limits, anti-windup, modes, retuning, bad input). Thesis numbers are in
test_gpc_reference.py, invariants in test_gpc_properties.py."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from gpc_ros.control.control_law import ActuatorLimits, DesignError, IncrementalController, RSTLaw
from gpc_ros.control.gpc import (
    GPCConfig,
    GPCController,
    design_gpc,
    first_order_reference,
    overshoot_from_zeta,
    preset,
    second_order_reference,
    zeta_from_overshoot,
)
from gpc_ros.core.poly import DELTA, add, mul, parse_poly, shift, zoh_discretize

A_C, B_C = zoh_discretize([1.0], [15.0, 23.0, 9.0, 1.0], 1.0)  # Process C of Table 5.1


def simulate(
    controller: GPCController,
    A: np.ndarray,
    B: np.ndarray,
    w: np.ndarray,
    *,
    d_u: np.ndarray | None = None,
    D: np.ndarray | None = None,
    v: np.ndarray | None = None,
    feed_v: bool = False,
    future: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """A y(t) = B u(t-1) + d_u(t-1) + D v(t-1), controller in the loop."""
    n = w.size
    y, u = np.zeros(n), np.zeros(n)
    du = np.zeros(n) if d_u is None else d_u
    vv = np.zeros(n) if v is None else v
    Dp = np.zeros(1) if D is None else D
    for t in range(n):
        acc = 0.0
        for i in range(1, A.size):
            acc -= A[i] * y[t - i] if t - i >= 0 else 0.0
        for i in range(B.size):
            if t - 1 - i >= 0:
                acc += B[i] * u[t - 1 - i]
        for i in range(Dp.size):
            if t - 1 - i >= 0:
                acc += Dp[i] * vv[t - 1 - i]
        if t >= 1:
            acc += du[t - 1]
        y[t] = acc
        kwargs: dict[str, object] = {}
        if feed_v:
            kwargs['v'] = float(vv[t])
        if future:
            kwargs['w_future'] = w[t + 1 : t + 1 + controller.config.n2]
        u[t] = controller.step(float(w[t]), float(y[t]), **kwargs)  # type: ignore[arg-type]
    return y, u


def make(config: GPCConfig, A: np.ndarray = A_C, B: np.ndarray = B_C) -> GPCController:
    c = GPCController(config)
    assert c.set_model(A, B)
    return c


def test_offset_free_servo_on_exact_model() -> None:
    w = np.r_[np.zeros(5), np.ones(80)]
    y, _ = simulate(make(GPCConfig(n2=10)), A_C, B_C, w)
    assert y[-1] == pytest.approx(1.0, abs=1e-9)


def test_input_disturbance_rejected_without_offset() -> None:
    n = 150
    d_u = np.r_[np.zeros(20), 0.1 * np.ones(n - 20)]
    y, _ = simulate(
        make(GPCConfig(n2=10, C_c=parse_poly('1-0.8q^-1'))), A_C, B_C, np.zeros(n), d_u=d_u
    )
    assert abs(y[-1]) < 1e-9
    assert np.max(np.abs(y)) > 0.01  # the disturbance did act


def test_saturation_holds_limits_and_does_not_wind_up() -> None:
    limits = ActuatorLimits(u_min=-2.0, u_max=2.0)
    ctrl = make(GPCConfig(n2=10, limits=limits))
    w = np.r_[np.zeros(5), 5.0 * np.ones(60), np.zeros(60)]  # unreachable target, then back
    y, u = simulate(ctrl, A_C, B_C, w)
    assert np.all(u <= 2.0) and np.all(u >= -2.0)
    # With anti-windup (applied increments in the history) the output leaves the upper
    # limit as soon as the setpoint drops, instead of staying saturated while a wound-up
    # integrator unwinds.
    assert u[65] < 2.0
    assert abs(y[-1]) < 1e-3


def test_rate_limit() -> None:
    ctrl = make(GPCConfig(n2=3, limits=ActuatorLimits(du_max=0.5)))
    _, u = simulate(ctrl, A_C, B_C, np.r_[0.0, np.ones(40)])
    assert np.max(np.abs(np.diff(np.r_[0.0, u]))) <= 0.5 + 1e-12


def test_actuator_report_is_used_for_the_next_increment() -> None:
    rt = IncrementalController(RSTLaw(T=np.ones(1), R=np.ones(1), S=np.ones(1)))
    u1 = rt.step(1.0, 0.0)
    assert u1 == pytest.approx(1.0)
    # The actuator applied only 0.4: the next move builds on 0.4, not on 1.0.
    u2 = rt.step(1.0, 0.0, u_applied=0.4)
    assert u2 == pytest.approx(0.4 + 1.0)


def test_manual_to_automatic_is_bumpless() -> None:
    ctrl = make(GPCConfig(n2=10, C_c=parse_poly('1-0.8q^-1')))
    ctrl.set_mode('manual', 1.5)
    n = 120
    y, u = np.zeros(n), np.zeros(n)
    for t in range(n):
        if t == 80:
            ctrl.set_mode('auto')
        y[t] = sum(-A_C[i] * y[t - i] for i in range(1, A_C.size) if t - i >= 0) + sum(
            B_C[i] * u[t - 1 - i] for i in range(B_C.size) if t - 1 - i >= 0
        )
        # setpoint = current measurement at the switch (operator practice)
        u[t] = ctrl.step(float(y[79]) if t >= 80 else 0.0, float(y[t]))
    assert u[79] == pytest.approx(1.5)
    assert abs(u[80] - u[79]) < 1e-2 * 1.5  # no bump at the transfer
    assert abs(y[-1] - y[79]) < 1e-2


def test_non_finite_measurement_holds_output_and_is_not_stored() -> None:
    ctrl = make(GPCConfig(n2=10))
    w = np.r_[np.zeros(3), np.ones(30)]
    y, u = simulate(ctrl, A_C, B_C, w)
    held = ctrl.step(1.0, math.nan)
    assert held == u[-1]
    assert 'non-finite' in ctrl.runtime.last_event
    nxt = ctrl.step(1.0, float(y[-1]))
    assert math.isfinite(nxt)


def test_retune_keeps_state_and_changes_action_from_next_sample() -> None:
    ctrl = make(GPCConfig(n2=10))
    twin = make(GPCConfig(n2=10))
    w = np.r_[np.zeros(3), np.ones(20)]
    simulate(ctrl, A_C, B_C, w)
    simulate(twin, A_C, B_C, w)
    assert ctrl.step(1.0, 0.9) == twin.step(1.0, 0.9)
    ctrl.retune(replace(ctrl.config, n2=3))
    a, b = ctrl.step(1.0, 0.95), twin.step(1.0, 0.95)
    assert a != b
    # the retuned controller continues from the same u, not from a reset
    assert abs(a - b) < 5.0


def test_design_error_keeps_last_law_and_reports() -> None:
    ctrl = make(GPCConfig(n2=10))
    law = ctrl.runtime.law
    assert not ctrl.set_model(A_C, np.zeros(3))
    assert ctrl.runtime.law is law
    assert 'B = 0' in ctrl.diagnostics.design_error
    with pytest.raises(DesignError, match='B = 0'):
        design_gpc(A_C, np.zeros(2), GPCConfig())


def test_dead_time_beyond_n1_without_lambda_is_a_clear_error() -> None:
    B = np.r_[0.0, 0.0, 0.0, B_C]  # 3 samples of dead time
    with pytest.raises(DesignError, match='singular'):
        design_gpc(A_C, B, GPCConfig(n1=1, n2=3, nu=2))
    design_gpc(A_C, B, GPCConfig(n1=1, n2=3, nu=2, lam=0.1))  # λ > 0 makes it regular


def test_feedforward_reduces_the_effect_of_a_measured_disturbance() -> None:
    n = 120
    D = np.array([0.05, 0.02])
    v = np.r_[np.zeros(30), np.ones(n - 30)]
    cfg = GPCConfig(n2=10, C_c=parse_poly('1-0.8q^-1'))
    y_fb, _ = simulate(make(cfg), A_C, B_C, np.zeros(n), D=D, v=v)
    y_ff, _ = simulate(make(replace(cfg, D=D)), A_C, B_C, np.zeros(n), D=D, v=v, feed_v=True)
    iae_fb, iae_ff = np.sum(np.abs(y_fb)), np.sum(np.abs(y_ff))
    assert iae_ff < 0.5 * iae_fb
    assert abs(y_ff[-1]) < 1e-9


def test_known_future_setpoints_start_the_move_early() -> None:
    w = np.r_[np.zeros(40), np.ones(60)]
    cfg = GPCConfig(n2=10)
    _, u_now = simulate(make(cfg), A_C, B_C, w)
    y_pre, u_pre = simulate(make(cfg), A_C, B_C, w, future=True)
    assert np.all(u_now[:40] == 0.0)
    assert np.any(u_pre[30:40] != 0.0)  # anticipates the step
    assert y_pre[-1] == pytest.approx(1.0, abs=1e-6)


def test_prefilter_shapes_the_setpoint() -> None:
    cfg = GPCConfig(n2=10, fsp_num=parse_poly('0.2'), fsp_den=parse_poly('1-0.8q^-1'))
    ctrl = make(cfg)
    simulate(ctrl, A_C, B_C, np.ones(3))
    # w(t) = 0.8 w(t-1) + 0.2: 0.2, 0.36, 0.488
    assert ctrl.runtime.w == pytest.approx(0.488)


def test_tf_weighting_p_equals_its_polynomial_expansion_for_the_servo_loop() -> None:
    """P = P_n/P_d: the closed loop stays offset-free and stable for a first-order P_d."""
    cfg = GPCConfig(n2=10, nu=4, P=parse_poly('1-0.5q^-1'), P_d=parse_poly('1-0.2q^-1'))
    d = design_gpc(A_C, B_C, cfg)
    char = add(mul(d.law.T, A_C, DELTA), shift(mul(B_C, d.law.S), 1))
    assert np.max(np.abs(np.roots(char))) < 1.0
    assert np.sum(d.law.S) == pytest.approx(np.sum(d.law.R))


def test_lambda_rel_scales_with_b1_squared() -> None:
    d = design_gpc(A_C, B_C, GPCConfig(n1=3, n2=10, nu=4, lam_rel=948.0))
    assert d.lam == pytest.approx(948.0 * float(np.sum(B_C)) ** 2)


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'n2': 0}, 'n2'),
        ({'n1': 3, 'n2': 2}, 'n2'),
        ({'nu': 11}, 'nu'),
        ({'lam': -1.0}, 'lam'),
        ({'lam': math.nan}, 'lam'),
        ({'lam_rel': math.inf}, 'lam_rel'),
        ({'C_c': np.array([2.0, -0.8])}, 'C_c'),
        ({'C_c': np.array([1.0, -1.2])}, 'C_c'),
        ({'P': np.array([1.0, -1.5])}, 'P'),
        ({'P': np.array([2.0, -1.6])}, 'P'),
        ({'n1': 1.5}, 'n1'),
        ({'fsp_num': np.array([0.5])}, 'fsp'),
        ({'sample_time_s': 0.0}, 'sample_time_s'),
    ],
)
def test_invalid_settings_are_rejected_with_name_and_value(
    kwargs: dict[str, object], match: str
) -> None:
    with pytest.raises(ValueError, match=match) as info:
        GPCConfig(**kwargs)  # type: ignore[arg-type]
    value = next(iter(kwargs.values()))
    if isinstance(value, int | float) and not isinstance(value, bool):
        assert str(value) in str(info.value) or repr(value) in str(info.value)


def test_wrong_polynomial_syntax_names_the_setting() -> None:
    with pytest.raises(ValueError, match='C_c'):
        parse_poly('(1-0.8q^-1', name='C_c')
    with pytest.raises(ValueError, match='P'):
        parse_poly('1 - 0.8 x^-1', name='P')


def test_presets_follow_the_configuration_table() -> None:
    oh = preset('oh', na=1, nb=0, n2=7)
    assert (oh.n1, oh.nu, oh.lam, oh.n2) == (1, 1, 0.0, 7)
    lw = preset('lw', na=3, nb=2, lam_rel=948.0)
    assert (lw.n1, lw.nu, lw.n2, lw.lam_rel) == (3, 4, 10, 948.0)
    dmf = preset('dmf', na=1, nb=6, dead_time=5, P=first_order_reference(35.0, 8.0))
    assert (dmf.n1, dmf.nu) == (1, 2) and dmf.n2 > 5 + 2
    with pytest.raises(ValueError, match='configuration'):
        preset('xx', na=1, nb=0)  # type: ignore[arg-type]


def test_reference_models() -> None:
    # Thesis 7.13: p1 = 0.8 is tau_CL = 35 s at T_s = 8 s (printed to 2 digits)
    assert first_order_reference(35.0, 8.0)[1] == pytest.approx(-0.8, abs=0.005)
    p = second_order_reference(3.0, 1.0, 1.0)
    assert p == pytest.approx(np.convolve([1, -math.exp(-1 / 3)], [1, -math.exp(-1 / 3)]))
    zeta = zeta_from_overshoot(0.2)
    assert overshoot_from_zeta(zeta) == pytest.approx(0.2)
    # the second-order reference with that damping overshoots by 20 % in a unit step
    P = second_order_reference(5.0, zeta, 0.05)
    step = signal.lfilter([float(np.sum(P))], P, np.ones(4000))
    assert step.max() - 1.0 == pytest.approx(0.2, abs=0.01)  # ZOH of a fine-sampled model

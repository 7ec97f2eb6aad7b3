"""Unit, property and operations tests of the supervisor (thesis chapter 10).

The chapter 10.3 simulations are in test_supervisor_sim.py.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gpc_ros.control.gpc_controller import GPCController
from gpc_ros.control.gpc_tuning import preset, zeta_from_overshoot
from gpc_ros.control.pid import PIDConfig, PIDController
from gpc_ros.control.pole_placement import PPConfig
from gpc_ros.core.contracts import PlantSample
from gpc_ros.core.poly import zoh_discretize
from gpc_ros.sim.simulator import ClosedLoop, Schedule, apply_changes
from gpc_ros.supervision.config import SupervisorConfig, knobs_from_config
from gpc_ros.supervision.measurement_screen import MeasurementScreen, ScreenedPlant
from gpc_ros.supervision.step_response import (
    decay_ratio,
    first_peak_measures,
    fit_step_response,
    raw_step_measures,
    second_order_step,
)
from gpc_ros.supervision.supervised import SupervisedController
from gpc_ros.supervision.supervisor import Supervisor

OH = preset('oh', na=1, nb=0, n2=10, C_c=np.array([1.0, -0.8]))


def coefficients(change: Mapping[str, object], key: str) -> np.ndarray:
    """The polynomial ``change[key]`` of a supervisor change (``P`` or ``C_c``)."""
    value = change[key]
    assert isinstance(value, np.ndarray), (key, value)
    return value


class LinearPlant:
    """``A y(t) = B u(t-1)`` plus output noise: the local stand-in plant of these tests."""

    def __init__(self, A: np.ndarray, B: np.ndarray, *, ts: float = 1.0, sigma: float = 0.0):
        self.A, self.B, self._ts, self.sigma = A, B, ts, sigma

    @property
    def sample_time_s(self) -> float:
        return self._ts

    def reset(self) -> PlantSample:
        self.rng = np.random.default_rng(0)
        n = max(self.A.size, self.B.size) + 1
        self.x, self.u = [0.0] * n, [0.0] * n
        return PlantSample(y=0.0, u_applied=0.0)

    def step(self, u: float) -> PlantSample:
        self.u.insert(0, u)
        self.u.pop()
        x = sum(b * self.u[i] for i, b in enumerate(self.B))
        x -= sum(self.A[i] * self.x[i - 1] for i in range(1, self.A.size))
        self.x.insert(0, x)
        self.x.pop()
        return PlantSample(y=x + self.sigma * self.rng.standard_normal(), u_applied=u)


# -- configuration -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('changes', 'name'),
    [
        ({'gain': -1.0}, 'gain'),
        ({'lambda_um': 0.95}, 'lambda_um'),
        ({'c1_bounds': (0.9, 0.5)}, 'c1_bounds'),
        ({'n2_bounds': (2.5, 10)}, 'n2_bounds'),
        ({'servo_knob': 'p2'}, 'servo_knob'),
        ({'rise_time_target_s': None}, 'rise_time_target_s'),
        ({'servo_objective': 'min_rise_time'}, 'overshoot_limit'),
        ({'variance_target': math.nan}, 'variance_target'),
        ({'overshoot_limit': 1.5}, 'overshoot_limit'),
        ({'servo_window': 2}, 'servo_window'),
        ({'servo_window': 6}, 'servo_window'),  # 6 s: not longer than the 6 s target
        ({'detune_step': 0.0}, 'detune_step'),
        ({'settle_before_level': 1}, 'settle_before_level'),
    ],
)
def test_config_rejects_bad_values_naming_the_field(changes: dict[str, Any], name: str) -> None:
    base: dict[str, Any] = {'rise_time_target_s': 6.0, 'variance_target': 0.01}
    with pytest.raises(ValueError, match=f'SupervisorConfig.{name}:'):
        SupervisorConfig(**{**base, **changes})


@pytest.mark.parametrize(
    ('changes', 'window'),
    [
        ({}, 20),  # the thesis' 20 samples: 2 x 6 s at T_s = 1 s is shorter
        ({'rise_time_target_s': 180.0, 'sample_time_s': 8.0}, 45),  # the tanks: 2 x 180 s / 8 s
        ({'rise_time_target_s': 30.0, 'sample_time_s': 8.0}, 20),  # Figure 10.7's target
        ({'rise_time_target_s': 180.0, 'sample_time_s': 8.0, 'servo_window': 25}, 25),
        ({'servo_objective': 'none', 'rise_time_target_s': None}, 20),
    ],
)
def test_the_default_servo_window_spans_two_rise_time_targets(
    changes: dict[str, Any], window: int
) -> None:
    """servo_window 0 (the default): 20 samples, or 2 rise-time targets when that is longer,
    so the window can measure a response at its target; an explicit window is kept."""
    base: dict[str, Any] = {'rise_time_target_s': 6.0, 'variance_target': 0.01}
    cfg = SupervisorConfig(**(base | changes))
    assert cfg.window == window
    assert cfg.transient == window
    if cfg.rise_time_target_s is not None:
        assert cfg.window * cfg.sample_time_s > cfg.rise_time_target_s


def test_knobs_read_from_gpc_and_pp_configs() -> None:
    cfg = SupervisorConfig(rise_time_target_s=6.0, variance_target=0.01)
    n2, tau_c = knobs_from_config(OH, cfg)
    assert n2 == 10.0
    assert tau_c == pytest.approx(-1.0 / math.log(0.8))
    pp = PPConfig(P=np.array([1.0, -0.8]), C_c=np.array([1.0, -0.9]))
    tau_p, tau_c = knobs_from_config(pp, replace(cfg, servo_knob='tau_p'))
    assert tau_p == pytest.approx(-1.0 / math.log(0.8))
    assert tau_c == pytest.approx(-1.0 / math.log(0.9))
    with pytest.raises(ValueError, match='lam_rel'):
        knobs_from_config(OH, replace(cfg, servo_knob='lam_rel'))


# -- servo measurement ---------------------------------------------------------------------


def test_fit_removes_the_noise_bias_of_the_first_peak() -> None:
    """σ = 0.05 on a unit step with 20 % overshoot (ζ = 0.456, ω = 0.5/sample, 21 samples).

    Over 100 noise realisations the fitted overshoot has |bias| < 0.01 and RMS error < 0.03,
    while the first-peak value without a moving average is biased upward by more than 0.015
    (measured: fit bias -0.000, RMS 0.024; unfiltered first peak bias +0.025, RMS 0.043; the
    'peak' measure with its 3-sample average -0.013, RMS 0.027, the average lowering this fast
    peak by 0.017). The bias bound 0.01 is 4 standard errors of the mean of 100 fits; the peak
    bias is the expected maximum of the noise near the peak.
    """
    k = np.arange(21.0)
    truth = second_order_step(k, 1.0, zeta_from_overshoot(0.2), 0.5, 0.0)
    rng = np.random.default_rng(1)
    fitted, peak = [], []
    for _ in range(100):
        r = truth + 0.05 * rng.standard_normal(k.size)
        fit = fit_step_response(k, r)
        assert fit.ok
        grid = np.linspace(0, 20, 1001)
        fitted.append(second_order_step(grid, fit.gain, fit.zeta, fit.omega, fit.delay).max() - 1)
        peak.append(first_peak_measures(k, r, smooth=1)[1])
    fitted_a, peak_a = np.array(fitted), np.array(peak)
    assert abs(fitted_a.mean() - 0.2) < 0.01
    assert math.sqrt(((fitted_a - 0.2) ** 2).mean()) < 0.03
    assert peak_a.mean() - 0.2 > 0.015


def test_raw_measures_and_decay_ratio_closed_forms() -> None:
    k = np.arange(41.0)
    r = 1 - np.exp(-k / 6.0)  # first order: τ63 = 6 exactly
    rise, ov = first_peak_measures(k, r, smooth=1)
    assert rise == pytest.approx(6.0, abs=0.05)
    assert ov == 0.0
    # with the 3-sample centred average: 1 - c e^{-k/6}, c = (1 + 2 cosh(1/6))/3, crosses
    # 0.63 at 6 ln(c/0.37) = 6.021 (interpolation error below 0.01)
    rise, ov = raw_step_measures(k, r)
    assert rise == pytest.approx(
        6.0 * math.log((1.0 + 2.0 * math.cosh(1 / 6)) / 3.0 / 0.37), abs=0.01
    )
    assert ov == 0.0
    t = np.arange(80.0)
    e = np.exp(-t * math.log(4) / 12) * np.sin(2 * math.pi * t / 12)  # decay 1/4 per period
    assert decay_ratio(e) == pytest.approx(0.25, abs=0.03)
    assert decay_ratio(np.exp(-t / 5)) == 0.0


# -- adjustment directions and clamps ------------------------------------------------------


def drive_step(sup: Supervisor, response: np.ndarray, *, start: int = 5) -> list[dict[str, Any]]:
    """Hold w = 0, step to 1 at ``start`` with y = response(k); return the changes."""
    out = []
    for t in range(start + response.size + 2):
        k = t - start
        w = 1.0 if k >= 0 else 0.0
        y = float(response[k]) if 0 <= k < response.size else (1.0 if k >= 0 else 0.0)
        ch = sup.observe(w, y, 0.0)
        if ch:
            out.append(dict(ch))
    return out


def servo_cfg(**kw: Any) -> SupervisorConfig:
    base: dict[str, Any] = {
        'rise_time_target_s': 6.0,
        'regulatory_objective': 'none',
        'start_sample': 0,
        'monitor': False,
    }
    return SupervisorConfig(**{**base, **kw})


def first_order(tau: float) -> np.ndarray:
    return 1 - np.exp(-np.arange(21.0) / tau)


@pytest.mark.parametrize(('tau', 'up'), [(3.0, True), (12.0, False)])
def test_rise_time_target_direction(tau: float, up: bool) -> None:
    """τ63 below its target: the loop is too fast, N2 increases; above: N2 decreases."""
    sup = Supervisor(servo_cfg(), OH)
    (ch,) = drive_step(sup, first_order(tau))
    assert (ch['n2'] > 10) if up else (ch['n2'] < 10)
    # (10.2.2): 10 (1 - (3 - 6)/6) = 15; 10 (1 - (12 - 6)/6) = 0 -> bounded to halving: 5
    assert ch['n2'] == (15 if up else 5)


@pytest.mark.parametrize(('knob', 'key'), [('tau_p', 'P'), ('lam_rel', 'lam_rel')])
def test_rise_time_direction_on_other_knobs(knob: str, key: str) -> None:
    ctrl_cfg = (
        PPConfig(P=np.array([1.0, -0.8]), C_c=np.array([1.0, -0.8]))
        if knob == 'tau_p'
        else preset('lw', na=1, nb=0, lam_rel=1.0)
    )
    sup = Supervisor(servo_cfg(servo_knob=knob), ctrl_cfg)
    (ch,) = drive_step(sup, first_order(3.0))
    if key == 'P':
        assert -ch['P'][1] > 0.8  # slower pole: p1 up
    else:
        assert ch['lam_rel'] == pytest.approx(1.5, rel=0.01)  # 1 (1 - (3 - 6)/6)


def test_overshoot_limit_and_fastest_response_directions() -> None:
    k = np.arange(21.0)
    big = second_order_step(k, 1.0, zeta_from_overshoot(0.4), 0.45, 0.0)  # 40 %, fast
    small = second_order_step(k, 1.0, zeta_from_overshoot(0.05), 0.45, 0.0)  # 5 %
    # rise-time target met or too slow, but overshoot 40 % > 20 %: increase
    sup = Supervisor(servo_cfg(rise_time_target_s=2.0, overshoot_limit=0.2), OH)
    (ch,) = drive_step(sup, big)
    assert ch['n2'] > 10
    # fastest response subject to 20 %: 5 % -> faster (decrease), 40 % -> slower (increase)
    fastest = servo_cfg(servo_objective='min_rise_time', overshoot_limit=0.2)
    (ch,) = drive_step(Supervisor(fastest, OH), small)
    assert ch['n2'] < 10
    (ch,) = drive_step(Supervisor(fastest, OH), big)
    assert ch['n2'] > 10


@pytest.mark.parametrize(('sigma_u', 'up'), [(1.0, True), (0.02, False)])
def test_variance_target_direction(sigma_u: float, up: bool) -> None:
    """S_u² above its target: τ_c (c1) increases; below: it decreases (10.3.2-10.3.3)."""
    cfg = SupervisorConfig(
        servo_objective='none', variance_target=0.01, start_sample=0, monitor=False
    )
    sup = Supervisor(cfg, OH)
    rng = np.random.default_rng(0)
    changes = [sup.observe(0.0, 0.0, sigma_u * rng.standard_normal()) for _ in range(31)]
    (ch,) = [c for c in changes if c]
    c1 = -coefficients(ch, 'C_c')[1]
    assert (c1 > 0.8) if up else (c1 < 0.8)
    assert 0.5 <= c1 <= 0.95


def test_clamps_hold_for_extreme_measurements() -> None:
    sup = Supervisor(servo_cfg(n2_bounds=(3, 12)), OH)
    changes = drive_step(sup, first_order(0.1))  # nearly instantaneous: huge increase asked
    assert changes[-1]['n2'] == 12
    sup = Supervisor(servo_cfg(n2_bounds=(8, 12)), OH)
    assert drive_step(sup, np.zeros(21))[-1]['n2'] == 8  # never rises: decrease, clamped
    cfg = SupervisorConfig(servo_objective='none', variance_target=0.01, start_sample=0)
    sup = Supervisor(replace(cfg, monitor=False), OH)
    for t in range(400):
        ch = sup.observe(0.0, 0.0, 100.0 * (-1) ** t)
        if ch:
            assert -coefficients(ch, 'C_c')[1] == pytest.approx(0.95)


def test_a_variance_target_beyond_the_bound_of_c1_is_said_out_of_reach_once() -> None:
    """S_u² far above its target with c1 at 0.95, the end of c1_bounds (10.2.2.2): one
    ``target out of reach`` decision naming the bound, c1 held there (commanded once at the
    bound, then no more changes: not one decision per regulatory period); with S_u² below the
    target again the law moves c1 off the bound."""
    cfg = SupervisorConfig(
        servo_objective='none', variance_target=0.01, start_sample=0, monitor=False
    )
    sup = Supervisor(cfg, OH)
    moves = [sup.observe(0.0, 0.0, 100.0 * (-1) ** t) for t in range(400)]
    (held,) = [d for d in sup.decisions if 'out of reach' in d.reason]
    assert held.kind == 'regulatory'
    assert 'with c1 at its upper bound 0.95 (c1_bounds); holding c1' in held.reason
    assert 'mean S_u² = ' in held.reason
    assert moves[held.sample] == held.changes
    assert -coefficients(held.changes, 'C_c')[1] == pytest.approx(0.95)
    assert any(moves[: held.sample]) and not any(moves[held.sample + 1 :])
    back = [sup.observe(0.0, 0.0, 0.0) for _ in range(60)]  # S_u² 0: below the target
    (ch,) = [c for c in back if c]
    assert -coefficients(ch, 'C_c')[1] < 0.95


def test_no_adjustment_before_start_sample_and_decisions_logged() -> None:
    sup = Supervisor(servo_cfg(start_sample=1000), OH)
    assert drive_step(sup, first_order(3.0)) == []
    assert len(sup.servo_measurements) == 1
    sup = Supervisor(servo_cfg(), OH)
    drive_step(sup, first_order(3.0))
    (d,) = sup.decisions
    assert d.kind == 'servo' and d.changes == {'n2': 15} and 'τ63' in d.reason
    assert sup.state.servo_knob == 15
    sup.reset()
    assert sup.decisions == () and sup.state.servo_knob == 10


# -- property: bounds whatever is measured -------------------------------------------------

finite_or_not = st.one_of(
    st.floats(min_value=-1e6, max_value=1e6),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1.0]),
)


@given(
    data=st.lists(st.tuples(finite_or_not, finite_or_not, finite_or_not), max_size=300),
    knob=st.sampled_from(['n2', 'tau_p', 'lam_rel']),
    objective=st.sampled_from(['rise_time', 'min_rise_time']),
    window=st.integers(3, 12),
)
def test_commands_stay_within_bounds(
    data: list[tuple[float, float, float]], knob: str, objective: str, window: int
) -> None:
    cfg = SupervisorConfig(
        servo_knob=knob,  # type: ignore[arg-type]
        servo_objective=objective,  # type: ignore[arg-type]
        rise_time_target_s=window - 1.0,  # measurable in the window (T_s = 1 s)
        overshoot_limit=0.2,
        variance_target=0.01,
        start_sample=0,
        servo_window=window,
        regulatory_period=5,
        monitor_block=3,
        n2_bounds=(3, 30),
        lam_rel_bounds=(0.1, 100.0),
        p1_bounds=(0.6, 0.95),
        c1_bounds=(0.5, 0.95),
        backup=True,
        recovery_samples=5,
        return_samples=3,
    )
    ctrl = {
        'n2': OH,
        'lam_rel': preset('lw', na=1, nb=0, lam_rel=1.0),
        'tau_p': PPConfig(P=np.array([1.0, -0.8])),
    }[knob]
    sup = Supervisor(cfg, ctrl)
    for w, y, u in data:
        ch = sup.observe(w, y, u)
        for key, value in (ch or {}).items():
            if key == 'n2':
                assert isinstance(value, int) and 3 <= value <= 30
            elif key == 'lam_rel':
                assert isinstance(value, float) and 0.1 - 1e-12 <= value <= 100.0 + 1e-9
            elif key == 'P':
                assert isinstance(value, np.ndarray) and 0.6 - 1e-12 <= -value[1] <= 0.95 + 1e-12
            elif key == 'C_c':
                assert isinstance(value, np.ndarray) and 0.5 - 1e-12 <= -value[1] <= 0.95 + 1e-12
            else:
                assert key == 'active' and value in ('adaptive', 'backup')


def _piecewise_setpoints(segments: list[tuple[float, int]]) -> list[float]:
    return [w for w, n in segments for _ in range(n)]


@given(
    segments=st.lists(
        st.tuples(st.sampled_from([0.0, 1.0, -2.0, 5.0]), st.integers(1, 40)), max_size=12
    ),
    noise=st.lists(finite_or_not, min_size=1, max_size=50),
    knob=st.sampled_from(['n2', 'tau_p', 'lam_rel']),
    objective=st.sampled_from(['rise_time', 'min_rise_time']),
    detune_step=st.sampled_from([None, 0.5, 3.0]),
    settle=st.booleans(),
)
def test_commands_stay_within_bounds_with_setpoint_steps(  # noqa: PLR0917 (hypothesis)
    segments: list[tuple[float, int]],
    noise: list[float],
    knob: str,
    objective: str,
    detune_step: float | None,
    settle: bool,
) -> None:
    """As above, but with piecewise-constant setpoints: the servo windows complete, so the
    servo adjustments, the regulatory periods and the monitor's detunes are all exercised
    (the all-random setpoints above interrupt every window). y is the setpoint plus the
    drawn values (NaN, inf, 1e6 included), u the drawn values reversed."""
    cfg = SupervisorConfig(
        servo_knob=knob,  # type: ignore[arg-type]
        servo_objective=objective,  # type: ignore[arg-type]
        rise_time_target_s=4.0,  # measurable in the 5-sample window
        overshoot_limit=0.2,
        variance_target=0.01,
        start_sample=0,
        servo_window=5,
        regulatory_period=5,
        monitor_block=3,
        n2_bounds=(3, 30),
        lam_rel_bounds=(0.1, 100.0),
        p1_bounds=(0.6, 0.95),
        c1_bounds=(0.5, 0.95),
        detune_step=detune_step,
        settle_before_level=settle,
        backup=True,
        recovery_samples=5,
        return_samples=3,
    )
    ctrl = {
        'n2': OH,
        'lam_rel': preset('lw', na=1, nb=0, lam_rel=1.0),
        'tau_p': PPConfig(P=np.array([1.0, -0.8])),
    }[knob]
    sup = Supervisor(cfg, ctrl)
    ws = _piecewise_setpoints(segments)
    commanded: set[str] = set()  # the state holds the controller's own knobs until then
    for t, w in enumerate(ws):
        v = noise[t % len(noise)]
        ch = sup.observe(w, w + v, noise[-1 - t % len(noise)])
        _assert_within_bounds(ch)
        commanded |= set(ch or ())
        state = sup.state
        if commanded & {'n2', 'P', 'lam_rel'}:
            if knob == 'n2':
                assert 3 <= state.servo_knob <= 30
            elif knob == 'tau_p':
                assert 0.6 - 1e-12 <= state.p1 <= 0.95 + 1e-12
            else:
                assert 0.1 - 1e-12 <= state.servo_knob <= 100.0 + 1e-9
        if 'C_c' in commanded:
            assert 0.5 - 1e-12 <= state.c1 <= 0.95 + 1e-12


def _assert_within_bounds(ch: object) -> None:
    for key, value in (ch or {}).items():  # type: ignore[attr-defined]
        if key == 'n2':
            assert isinstance(value, int) and 3 <= value <= 30
        elif key == 'lam_rel':
            assert 0.1 - 1e-12 <= value <= 100.0 + 1e-9
        elif key == 'P':
            assert 0.6 - 1e-12 <= -value[1] <= 0.95 + 1e-12
        elif key == 'C_c':
            assert 0.5 - 1e-12 <= -value[1] <= 0.95 + 1e-12
        else:
            assert key == 'active' and value in ('adaptive', 'backup')


def test_random_measurements_exercise_every_adjustment() -> None:
    """The harness of the property test does reach the servo, regulatory and detune paths
    (one fixed random draw, NaN included), so the property is not vacuous."""
    rng = np.random.default_rng(1)
    noise = list(rng.standard_normal(97) * 0.5)
    noise[::13] = [math.nan] * len(noise[::13])
    segments = [(float(i % 2), 25) for i in range(20)]
    kinds: set[str] = set()
    for knob in ('n2', 'tau_p'):
        cfg = SupervisorConfig(
            servo_knob=knob,
            rise_time_target_s=4.0,  # measurable in the 5-sample window
            variance_target=0.01,
            start_sample=0,
            servo_window=5,
            regulatory_period=5,
            n2_bounds=(3, 30),
            p1_bounds=(0.6, 0.95),
            detune_step=0.5,
            error_limit=1.0,
        )
        ctrl = OH if knob == 'n2' else PPConfig(P=np.array([1.0, -0.8]))
        sup = Supervisor(cfg, ctrl)
        for t, w in enumerate(_piecewise_setpoints(segments)):
            v = noise[t % len(noise)] * (4.0 if 300 <= t < 330 else 1.0)
            _assert_within_bounds(sup.observe(w, w + v, noise[-1 - t % len(noise)]))
        kinds |= {d.kind for d in sup.decisions}
    assert {'servo', 'regulatory', 'instability', 'detune'} <= kinds


# -- incremental detuning and the settled level test (10.1.2.1) ----------------------------


def test_incremental_detune_steps_toward_the_safe_end_then_escalates() -> None:
    """detune_step 0.5: N2 5 -> 8 -> 11 -> 17 -> 20 (bound) and c1 0.8 -> its bound 0.95 by
    τ_c x1.5 per detection; only at the safe end does a further detection raise the alarm."""
    cc = preset('oh', na=1, nb=0, n2=5, C_c=np.array([1.0, -0.8]))
    cfg = SupervisorConfig(
        servo_objective='none',
        regulatory_objective='none',
        n2_bounds=(2, 20),
        detune_step=0.5,
        error_limit=1.0,
    )
    sup = Supervisor(cfg, cc)
    for _ in range(10):
        sup.observe(0.0, 0.0, 0.0)
    for _ in range(6):
        sup.observe(0.0, 5.0, 0.0)  # |e| beyond error_limit: a detection every sample
    detunes = [d.changes for d in sup.decisions if d.kind == 'detune']
    # the knob is continuous (5 -> 7.5 -> 11.25 -> 16.9 -> 20), N2 its rounded command
    assert [c['n2'] for c in detunes] == [8, 11, 17, 20, 20]
    c1s = [-float(c['C_c'][1]) for c in detunes]  # type: ignore[index]
    tau = [-1.0 / math.log(c) for c in c1s]
    assert tau[0] == pytest.approx(1.5 * -1.0 / math.log(0.8))
    assert tau[1] == pytest.approx(1.5 * tau[0])
    assert c1s[-1] == pytest.approx(0.95)
    assert all(a < b for a, b in itertools.pairwise(c1s[:-1]))
    kinds = [d.kind for d in sup.decisions]
    assert kinds.count('alarm') >= 1 and kinds.index('alarm') > kinds.index('detune')
    # without detune_step the first detection goes straight to the bounds
    sup = Supervisor(replace(cfg, detune_step=None), cc)
    for _ in range(10):
        sup.observe(0.0, 0.0, 0.0)
    sup.observe(0.0, 5.0, 0.0)
    (d,) = [d for d in sup.decisions if d.kind == 'detune']
    assert d.changes['n2'] == 20 and -d.changes['C_c'][1] == pytest.approx(0.95)  # type: ignore[index]


def _slow_step_run(settle: bool, kick: float = 0.0) -> list[str]:
    """60 samples of noise-level regulation, a unit step at 60, a slow response (τ = 15
    samples) observed over a 5-sample window; ``kick`` is added to y from sample 68 on (after
    the window, while |e| = 0.59 is still above the level threshold 0.4)."""
    cfg = SupervisorConfig(
        servo_objective='none',
        regulatory_objective='none',
        servo_window=5,
        settle_before_level=settle,
    )
    sup = Supervisor(cfg, OH)
    rng = np.random.default_rng(0)
    for t in range(200):
        w = 1.0 if t >= 60 else 0.0
        y = (1.0 - math.exp(-(t - 60) / 15.0)) if t >= 60 else 0.0
        y += 0.02 * rng.standard_normal() + (kick if t >= 68 else 0.0)
        sup.observe(w, y, 0.0)
    return [d.reason for d in sup.decisions if d.kind == 'instability']


def test_settle_before_level_ignores_a_slow_response_but_not_a_departure() -> None:
    """A slow first-order response still 0.7 from the setpoint at the end of the servo
    window: the default level test reads it as a burst; with settle_before_level it waits
    (the response decays), yet a departure beyond 1.5 x the step + error_floor after the
    window is still caught before the response settled."""
    (alarm,) = _slow_step_run(settle=False)[:1]
    assert 'slow level' in alarm
    assert _slow_step_run(settle=True) == []
    caught = _slow_step_run(settle=True, kick=-2.0)
    assert caught and 'before the response settled' in caught[0]


# -- measurement screening -----------------------------------------------------------------


def test_measurement_screen() -> None:
    s = MeasurementScreen(max_rate=0.5, outlier_max_consecutive=3, frozen_samples=4)
    assert s.check(0.0)[0] and s.check(0.1)[0]
    assert s.check(math.nan) == (False, 'non-finite measurement nan')
    ok, why = s.check(5.0)
    assert not ok and 'outlier' in why
    assert s.check(0.2)[0]  # the outlier is forgotten
    assert not s.check(3.0)[0] and not s.check(3.1)[0]
    assert s.check(3.05)[0]  # three in a row: a real jump, accepted
    s2 = MeasurementScreen(frozen_samples=3)
    assert [s2.check(1.0)[0] for _ in range(4)] == [True, True, False, False]


class SpikyPlant(LinearPlant):
    """Reports one wild value (50.0) as y(60)."""

    def step(self, u: float) -> PlantSample:
        self.n = getattr(self, 'n', 0) + 1
        s = super().step(u)
        return PlantSample(y=50.0 if self.n == 60 else s.y, u_applied=u)


def test_screened_plant_holds_control_on_a_spike() -> None:
    A, B = np.array([1.0, -0.9]), np.array([0.1])
    cfg = SupervisorConfig(
        servo_objective='none', regulatory_objective='none', max_rate=0.5, monitor=False
    )
    sup = Supervisor(cfg, OH)
    rec = ClosedLoop(ScreenedPlant(SpikyPlant(A, B), sup), GPCController(OH), model=(A, B)).run(
        Schedule(n_samples=100, setpoints=[(0, 0.0), (10, 1.0)])
    )
    assert rec.signals['y_rejected'][59] == 1.0
    assert math.isnan(rec.y[60])
    assert rec.u[60] == rec.u[59]  # control held, not acted on the spike
    assert max(abs(rec.y[61:] - 1.0)) < 0.2
    assert [d.kind for d in sup.decisions] == ['measurement', 'measurement']


# -- supervised controller: bumpless switching ---------------------------------------------


def test_supervised_controller_switches_bumplessly_through_config_changes() -> None:
    pi = PIDController(PIDConfig(K_c=0.5, tau_i_s=5.0))
    ctrl = SupervisedController(GPCController(OH), pi)
    A, B = np.array([1.0, -0.9]), np.array([0.1])
    ctrl.set_model(A, B)
    cfg = ctrl.config
    assert cfg.active == 'adaptive' and cfg.n2 == 10
    plant = LinearPlant(A, B)
    y = plant.reset().y
    us: list[float] = []
    for t in range(120):
        if t == 40:
            ctrl.retune(apply_changes(ctrl.config, {'active': 'backup', 'n2': 20}))
        if t == 80:
            ctrl.retune(apply_changes(ctrl.config, {'active': 'adaptive'}))
        u = ctrl.step(1.0, y, u_applied=us[-1] if us else None)
        us.append(u)
        y = plant.step(u).y
    assert ctrl.switches == [(40, 'backup'), (80, 'adaptive')]
    assert ctrl.adaptive.config.n2 == 20
    du = np.abs(np.diff(us))
    # at steady state the switch moves u by no more than the controllers' own increments
    assert du[39] < 1e-4 and du[79] < 1e-4
    with pytest.raises(ValueError, match='active'):
        apply_changes(ctrl.config, {'active': 'manual'})


# -- operations supervisor on Rohrs' process F (thesis 5.19) --------------------------------

A_F, B_F = zoh_discretize([458.0], np.convolve([1.0, 1.0], [1.0, 30.0, 229.0]).tolist(), 0.1)
ROM_F = (np.array([1.0, -0.93]), np.array([0.145]))


def rohrs_run(
    n2_max: int, *, backup: bool
) -> tuple[Supervisor, SupervisedController, np.ndarray, np.ndarray]:
    cc = preset('oh', na=1, nb=0, n2=10, sample_time_s=0.1)  # C_c = 1: unstable (5.19)
    cfg = SupervisorConfig(
        sample_time_s=0.1,
        servo_objective='none',
        regulatory_objective='none',
        n2_bounds=(2, n2_max),
        detune_regulatory=False,
        recovery_samples=30,
        growth_blocks=2,  # blocks of 0.8 s: two growing blocks are two oscillation periods
        detune_step=None,  # straight to the safe end (the default detunes one step at a time)
        backup=backup,
        max_returns=1,
    )
    sup = Supervisor(cfg, cc)
    pi = PIDController(PIDConfig(K_c=0.2, tau_i_s=1.0, sample_time_s=0.1, form='i_on_sp'))
    ctrl = SupervisedController(GPCController(cc), pi, supervisor=sup, start_from='mean')
    rec = ClosedLoop(LinearPlant(A_F, B_F, ts=0.1), ctrl, model=ROM_F, supervisor=sup).run(
        Schedule(n_samples=1500, setpoints=[(0, 0.0), (20, 1.0), (700, 0.0), (1100, 1.0)])
    )
    return sup, ctrl, rec.y, rec.w


def test_rohrs_unsupervised_loop_diverges() -> None:
    cc = preset('oh', na=1, nb=0, n2=10, sample_time_s=0.1)
    rec = ClosedLoop(LinearPlant(A_F, B_F, ts=0.1), GPCController(cc), model=ROM_F).run(
        Schedule(n_samples=300, setpoints=[(0, 0.0), (20, 1.0)])
    )
    assert np.abs(rec.y).max() > 100.0


def test_rohrs_instability_caught_and_backup_keeps_output_bounded() -> None:
    """N2 may only reach 20 (< 34): detuning cannot stabilise, the backup PI must.

    Band: the instability is detected (3.1 s after the step) before |w - y| has exceeded the
    setpoint step of 1 (the unsupervised loop passes 100 within 28 s); from the switch on
    |w - y| stays within 1.5 (measured 1.02) and the last 10 s are within 0.01 of the setpoint.
    """
    sup, ctrl, y, w = rohrs_run(20, backup=True)
    kinds = [d.kind for d in sup.decisions]
    first = next(d.sample for d in sup.decisions if d.kind == 'instability')
    assert np.abs(w - y)[: first + 1].max() <= 1.0 + 1e-9
    assert kinds[:3] == ['instability', 'detune', 'backup']
    assert 'return' in kinds  # the model predicted well under the PI: adaptive tried again
    assert ctrl.switches[-1][1] == 'backup' and sup.state.returns == 1
    switch = ctrl.switches[0][0]
    assert np.abs(w - y)[switch:].max() <= 1.5
    assert np.abs(w - y)[-100:].max() < 0.01


def test_rohrs_detuning_to_n2_50_bounds_the_oscillation() -> None:
    """N2 may reach 50 (>= 34, stable per 5.19): the detune alone bounds the loop.

    It stays lightly damped ("very oscillatory even as N2 -> inf", 5.19), so the recovery
    test (block mean halved within 3 s) fails and an alarm is logged; |w - y| <= 0.5 from
    20 s to the next setpoint step at 70 s (measured 0.37) and <= 0.05 over the last 10 s
    (measured 0.017).
    """
    sup, _, y, w = rohrs_run(50, backup=False)
    assert [d.kind for d in sup.decisions] == ['instability', 'detune', 'alarm']
    assert sup.decisions[1].changes == {'n2': 50}
    assert np.abs(w - y)[200:700].max() <= 0.5
    assert np.abs(w - y)[-100:].max() <= 0.05

"""Unit tests of gpc_ros.estimation.recursive: contract, validation, inflation, supervisor, bad
input."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import numpy.typing as npt
import pytest
from scipy import signal

from gpc_ros.core.contracts import Estimator
from gpc_ros.core.poly import max_abs_root, shift, zoh_discretize
from gpc_ros.estimation.batch import batch_least_squares, identify
from gpc_ros.estimation.config import EstimatorConfig, schur_stable
from gpc_ros.estimation.recursive import RecursiveEstimator


def prbs9(n: int = 511) -> np.ndarray:
    """9-bit maximum-length PRBS, x^9 + x^5 + 1, +-1, one bit per sample."""
    reg = [1] * 9
    out = []
    for _ in range(n):
        out.append(1.0 if reg[8] else -1.0)
        reg = [reg[8] ^ reg[4], *reg[:8]]
    return np.array(out)


A_TRUE = np.array([1.0, -1.5, 0.7])
B_TRUE = np.array([0.0, 0.5, 0.3])  # one sample of dead time: a leading zero of B


def arx_data(n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    u = np.tile(prbs9(), n // 511 + 1)[:n]
    return u, signal.lfilter(shift(B_TRUE, 1), A_TRUE, u)


def rohrs() -> tuple[np.ndarray, np.ndarray]:
    return zoh_discretize([458.0], np.convolve([1.0, 1.0], [1.0, 30.0, 229.0]).tolist(), 0.1)


# -- contract and boundary ------------------------------------------------------------------


def test_is_an_estimator_and_ros_free() -> None:
    assert isinstance(RecursiveEstimator(), Estimator)
    code = 'import sys, gpc_ros.estimation.recursive; print("rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == 'False'


def test_model_arrays_are_read_only_and_state_is_a_copy() -> None:
    est = RecursiveEstimator(EstimatorConfig(na=2, nb=2))
    u, y = arx_data(50)
    for t in range(1, 50):
        m = est.update(u[t - 1], y[t])
    with pytest.raises(ValueError, match='read-only'):
        m.A[1] = 5.0
    st = est.state
    with pytest.raises(ValueError, match='read-only'):
        st.P[0, 0] = 5.0
    assert st.P.shape == (5, 5)
    assert st.theta.shape == (5,)
    assert st.samples == 49


def test_reset_restores_initial_state() -> None:
    cfg = EstimatorConfig(na=2, nb=2, theta0=(0.1, 0.2, 0.3, 0.4, 0.5))
    est = RecursiveEstimator(cfg)
    u, y = arx_data(80)
    for t in range(1, 80):
        est.update(u[t - 1], y[t])
    est.reset()
    np.testing.assert_array_equal(est.state.theta, [0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_array_equal(est.state.P, np.eye(5) * cfg.trace / 5)
    assert est.state.samples == 0


def test_defaults_follow_the_thesis() -> None:
    cfg = EstimatorConfig(na=1, nb=2)
    # theta0: b0 = 1, the rest 0 (thesis Fig. 5.12, L2454); P0 = tr_0/n on the diagonal.
    np.testing.assert_array_equal(cfg.initial_theta(), [0.0, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(cfg.initial_P_diagonal(), [0.25] * 4)
    assert (cfg.startup_samples, cfg.startup_factor) == (25, 10.0)
    assert (cfg.setpoint_samples, cfg.setpoint_factor) == (10, 10.0)
    assert EstimatorConfig(gain_sign=-1).initial_theta()[1] == -1.0


# -- exact recovery ------------------------------------------------------------------------


def test_exact_recovery_of_noise_free_arx_model() -> None:
    """Noise-free ARX data satisfy the filtered incremental regression exactly (4.7.1)."""
    u, y = arx_data(600)
    cfg = EstimatorConfig(na=2, nb=2, C_e=(1.0, -1.6, 0.64), trace=1.0)
    theta_true = np.array([-1.5, 0.7, 0.0, 0.5, 0.3])
    fit = batch_least_squares(u, y, cfg, u_previous=0.0)
    # Batch: rows are consistent, lstsq error ~ eps * cond ~ 1e-16 * 1e3.
    np.testing.assert_allclose(fit.theta, theta_true, rtol=0, atol=1e-11)
    ident = identify(u, y, cfg, u_previous=0.0)
    # Recursive: converges geometrically from theta0; after 600 PRBS samples the error is at
    # rounding level (measured ~1e-14); 1e-9 is a convergence statement, not a rounding one.
    np.testing.assert_allclose(ident.state.theta, theta_true, rtol=0, atol=1e-9)
    assert abs(ident.final.prediction_error) < 1e-10
    np.testing.assert_allclose(ident.final.A, A_TRUE, atol=1e-9)
    np.testing.assert_allclose(ident.final.B, B_TRUE, atol=1e-9)


def test_na_zero_and_long_b() -> None:
    """na = 0 (FIR in increments) and nb = 10 work; the model is B only."""
    u = np.tile(prbs9(), 2)
    B = np.array([0.0, 0.0, 0.1, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01, 0.0, 0.0])
    y = signal.lfilter(shift(B, 1), [1.0], u)
    ident = identify(u, y, EstimatorConfig(na=0, nb=10), u_previous=0.0)
    np.testing.assert_allclose(ident.final.B, B, atol=1e-9)
    np.testing.assert_array_equal(ident.final.A, [1.0])


# -- start-up and setpoint inflation (7.2.3) -----------------------------------------------


def test_startup_and_setpoint_inflation_visible_in_trace() -> None:
    A, B = rohrs()
    u = np.tile(prbs9(), 1)[:300]
    y = signal.lfilter(shift(B, 1), A, u)
    w = np.where(np.arange(300) >= 150, 1.0, 0.0)  # one setpoint change at t = 150
    cfg = EstimatorConfig(na=1, nb=0, C_e=(1.0, -1.8, 0.81), trace=0.01, forgetting_min=1e-6)
    ident = identify(u, y, cfg, u_previous=0.0, setpoint=w)
    tr = np.array([e.trace for e in ident.estimates])
    assert not any(e.reason for e in ident.estimates[1:])  # no bound, no rejection
    # Constant trace: the trace equals its target to rounding (12 significant digits).
    np.testing.assert_allclose(tr[:25], 0.1, rtol=1e-12)  # x10 for the first 25 samples
    np.testing.assert_allclose(tr[25:150], 0.01, rtol=1e-12)
    np.testing.assert_allclose(tr[150:160], 0.1, rtol=1e-12)  # x10 for 10 samples
    np.testing.assert_allclose(tr[160:], 0.01, rtol=1e-12)


def test_setpoint_threshold_and_non_finite_setpoint() -> None:
    cfg = EstimatorConfig(startup_samples=0, setpoint_threshold=0.5, trace=1.0)
    est = RecursiveEstimator(cfg)
    est.update(0.0, 0.0, setpoint=1.0)
    est.update(0.0, 0.0, setpoint=1.2)  # below threshold
    assert est.state.inflation_left == 0
    m = est.update(0.0, 0.0, setpoint=math.nan)
    assert 'non-finite setpoint' in m.reason
    est.update(0.0, 0.0, setpoint=2.0)
    assert est.state.inflation_left == 9
    assert est.state.target_trace == 10.0


# -- supervisor (10.1.2.2) -----------------------------------------------------------------


def _first_rejection(ident_estimates: tuple[object, ...]) -> int:
    return next(i for i, e in enumerate(ident_estimates) if not e.accepted)  # type: ignore[attr-defined]


def test_gain_sign_check_keeps_last_good_model() -> None:
    """First-order model of Rohrs' process with C_e = 1 goes to b0 < 0 (Table 5.5)."""
    A, B = rohrs()
    u = prbs9()
    y = signal.lfilter(shift(B, 1), A, u)
    base = EstimatorConfig(na=1, nb=0, trace=0.5)  # ~1/mean(φᵀφ): see test_estimation_tables
    free = identify(u, y, base, u_previous=0.0)
    assert free.final.B[0] < 0.0  # the unsupervised estimate has the wrong gain sign
    ident = identify(u, y, dataclasses.replace(base, gain_sign=1), u_previous=0.0)
    k = _first_rejection(ident.estimates)
    rejected = ident.estimates[k]
    assert 'gain_sign' in rejected.reason and 'static gain B(1)/A(1) = -' in rejected.reason
    np.testing.assert_array_equal(rejected.A, ident.estimates[k - 1].A)
    np.testing.assert_array_equal(rejected.B, ident.estimates[k - 1].B)
    for e in ident.estimates:  # no published model has the wrong sign
        assert e.B.sum() / e.A.sum() > 0.0
    assert ident.state.rejections > 0


def test_gain_check_on_B1_and_negative_sign() -> None:
    A, B = rohrs()
    u = prbs9()
    y = -signal.lfilter(shift(B, 1), A, u)  # negative process gain
    cfg = EstimatorConfig(na=1, nb=0, trace=0.5, gain_sign=1, gain_check='B1')
    ident = identify(u, y, cfg, u_previous=0.0)
    assert any('gain_sign: B(1) = -' in e.reason for e in ident.estimates)


def test_gain_range_check_keeps_the_gain_realistic() -> None:
    """10.1.2.2 (L3835): a static gain outside [gain_min, gain_max] is rejected.

    First-order fit of ``y = 0.2/(1 - 0.8q^-1) u(t-1)`` (gain 1): without a range the
    estimated gain dips to 0.33 on the way from b0 = 1, a1 = 0 to the plant; with a range
    of [0.5, 2] no published model leaves it and the plant is still reached (the rejected
    steps are made up by later data); a range that excludes the plant's gain (above 2)
    rejects updates and says why. (A band too narrow for the path, such as [0.9, 1.1]
    here, holds the start estimate for good: the check rejects, it does not project.)
    """
    u = prbs9(300)
    y = signal.lfilter([0.0, 0.2], [1.0, -0.8], u)
    base = EstimatorConfig(na=1, nb=0, trace=1.0)
    free = identify(u, y, base, u_previous=0.0)
    gains = [float(e.B.sum() / e.A.sum()) for e in free.estimates]
    assert free.final.B[0] == pytest.approx(0.2, abs=1e-3)
    assert min(gains) < 0.5  # the free path leaves the band
    ident = identify(u, y, dataclasses.replace(base, gain_min=0.5, gain_max=2.0), u_previous=0.0)
    assert all(0.5 <= e.B.sum() / e.A.sum() <= 2.0 for e in ident.estimates)
    assert ident.state.rejections > 0
    assert ident.final.B[0] == pytest.approx(0.2, abs=0.005)  # the plant is inside: reached
    wrong = identify(u, y, dataclasses.replace(base, gain_min=2.0), u_previous=0.0)
    reasons = [e.reason for e in wrong.estimates if not e.accepted]
    assert reasons and 'gain range: |static gain B(1)/A(1)| = ' in reasons[0]
    assert '[2, inf]' in reasons[0]
    b1 = identify(u, y, dataclasses.replace(base, gain_check='B1', gain_min=0.3), u_previous=0.0)
    assert all(abs(e.B.sum()) >= 0.3 for e in b1.estimates)  # the plant's B(1) = 0.2
    assert any('gain range: |B(1)|' in e.reason for e in b1.estimates)


def test_stability_check() -> None:
    """An unstable plant (pole 1.03) declared stable: every unstable estimate is rejected."""
    u = prbs9(200)
    y = signal.lfilter([0.0, 0.1], [1.0, -1.03], u)
    base = EstimatorConfig(na=1, nb=0, trace=1.0)
    assert max_abs_root(identify(u, y, base, u_previous=0.0).final.A) > 1.0
    ident = identify(u, y, dataclasses.replace(base, require_stable_A=True), u_previous=0.0)
    reasons = [e.reason for e in ident.estimates if not e.accepted]
    assert reasons and all('require_stable_A' in r and 'max |root|' in r for r in reasons)
    assert all(max_abs_root(e.A) < 1.0 for e in ident.estimates)


def test_jump_and_condition_checks() -> None:
    u, y = arx_data(200)
    cfg = EstimatorConfig(na=2, nb=2, trace=1.0, startup_samples=0, max_relative_change=0.05)
    ident = identify(u, y, cfg, u_previous=0.0)
    k = _first_rejection(ident.estimates)
    assert 'max_relative_change' in ident.estimates[k].reason
    np.testing.assert_array_equal(ident.estimates[k].B, ident.estimates[k - 1].B)
    # The jump check is off during inflation by default.
    quiet = identify(u, y, dataclasses.replace(cfg, startup_samples=200), u_previous=0.0)
    assert all(e.accepted for e in quiet.estimates)
    cond = identify(u, y, EstimatorConfig(na=2, nb=2, max_condition=5.0), u_previous=0.0)
    assert any('max_condition: cond(P) = ' in e.reason for e in cond.estimates)


def test_non_finite_update_rejected_and_state_reverted() -> None:
    """Inputs so large that P overflows: the candidate P is nan; it is not passed on."""
    u, y = arx_data(100)
    est = RecursiveEstimator(EstimatorConfig(na=2, nb=2))
    for t in range(1, 100):
        est.update(u[t - 1], y[t])
    before = est.state
    m = est.update(1e200, -1e200)
    assert not m.accepted and 'check_finite' in m.reason
    after = est.state
    np.testing.assert_array_equal(after.theta, before.theta)
    np.testing.assert_array_equal(after.P, before.P)
    assert np.all(np.isfinite(m.A)) and np.all(np.isfinite(m.B))


def test_constant_data_for_a_million_samples() -> None:
    """No excitation: φ -> 0, P̄ = P, μ = 1; nothing drifts (digest 1.10)."""
    rng = np.random.default_rng(7)
    # condition_every=100: the eigenvalue computation is most of the cost of an update; the
    # finiteness and diagonal checks still run on every update.
    cfg = EstimatorConfig(na=2, nb=2, C_e=(1.0, -1.8, 0.81), condition_every=100)
    est = RecursiveEstimator(cfg)
    for _ in range(300):  # some excitation first, so the filters hold a decaying transient
        est.update(float(rng.standard_normal()), float(rng.standard_normal()))
    theta0 = est.state.theta
    update = est.update
    lo, hi = math.inf, -math.inf
    # Measured: θ last changes at sample 207 (the decaying filter transient; after it φ has
    # underflowed to 0), by 0.536 in all from θ0. From sample 1000 on (5x that) θ must not
    # move at all: every 1000th sample equals θ(1000) bit for bit, to the millionth.
    converged: npt.NDArray[np.float64] | None = None
    for t in range(1_000_000):
        m = update(0.5, 2.0)
        if t % 1000 == 0:
            lo, hi = min(lo, m.trace), max(hi, m.trace)
            assert m.accepted
            if t == 1000:
                converged = est.state.theta
            elif converged is not None:
                np.testing.assert_array_equal(est.state.theta, converged, err_msg=f't = {t}')
    st = est.state
    assert converged is not None
    np.testing.assert_array_equal(st.theta, converged)
    assert np.all(np.isfinite(st.theta)) and np.all(np.isfinite(st.P))
    # The transient's movement: measured 0.536, bound 0.75 (40 % margin).
    assert np.max(np.abs(st.theta - theta0)) < 0.75
    np.testing.assert_allclose([lo, hi], cfg.trace, rtol=1e-12)
    assert m.forgetting_factor == 1.0
    assert np.all(np.linalg.eigvalsh(st.P) > 0.0)
    assert math.isfinite(m.condition)


# -- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('bad_u', 'bad_y'), [(0.0, math.nan), (math.inf, 0.0), (math.nan, -math.inf)]
)
def test_non_finite_input_never_reaches_the_state(bad_u: float, bad_y: float) -> None:
    u, y = arx_data(600)
    cfg = EstimatorConfig(na=2, nb=2, C_e=(1.0, -1.6, 0.64))
    est = RecursiveEstimator(cfg)
    for t in range(1, 200):
        est.update(u[t - 1], y[t])
    before = est.state
    uu = bad_u if not math.isfinite(bad_u) else u[199]
    yy = bad_y if not math.isfinite(bad_y) else y[200]
    m = est.update(uu, yy)
    assert not m.accepted and 'non-finite input' in m.reason
    for name, v in (('u', bad_u), ('y', bad_y)):
        if not math.isfinite(v):
            assert f'{name}={v!r}' in m.reason
    np.testing.assert_array_equal(est.state.theta, before.theta)
    np.testing.assert_array_equal(est.state.P, before.P)
    np.testing.assert_array_equal(m.B, before.theta[2:])
    assert est.state.invalid_inputs == 1
    assert est.state.hold_left == cfg.hold_window()
    # The history held the last finite value; after the pause the estimator continues
    # correctly: the noise-free model is recovered again (to the tolerance of the exact
    # recovery test above).
    for t in range(201, 600):
        m = est.update(u[t - 1], y[t])
        assert np.all(np.isfinite(m.A)) and np.all(np.isfinite(m.B))
    np.testing.assert_allclose(est.state.theta, [-1.5, 0.7, 0.0, 0.5, 0.3], atol=1e-9)
    assert est.state.updates == 600 - 2 - cfg.hold_window() - 1


def test_non_finite_first_sample_ignored() -> None:
    est = RecursiveEstimator()
    m = est.update(math.nan, 1.0)
    assert not m.accepted and 'before any finite sample' in m.reason
    assert est.update(0.0, 1.0).accepted


# -- ELS -----------------------------------------------------------------------------------


def test_els_recovers_armax_c_and_projects_unstable_c() -> None:
    rng = np.random.default_rng(3)
    n = 4000
    u = np.sign(rng.standard_normal(n))
    xi = 0.1 * rng.standard_normal(n)
    A = np.array([1.0, -0.8])
    B = np.array([0.5])
    C0 = np.array([1.0, 0.5])
    # incremental CARIMA: A Δy = B Δu(t-1) + C ξ  ->  y = (q^-1 B u + C ξ/Δ)/A
    y = signal.lfilter(shift(B, 1), A, u) + signal.lfilter(C0, np.convolve(A, [1, -1]), xi)
    cfg = EstimatorConfig(na=1, nb=0, method='els', nc=1, trace=0.1, forgetting_min=0.5)
    ident = identify(u, y, cfg, u_previous=0.0)
    tail = ident.theta[-500:].mean(axis=0)
    # ELS is consistent for ARMAX. Measured (4000 samples, noise/signal 0.2), mean of the last
    # 500 estimates: |error| a1 0.0073, b0 0.0019, c1 0.0057 (a priori residuals: 0.0070,
    # 0.0018, 0.0076). Plain RLS on the same data is biased by the coloured noise: a1 0.0173,
    # b0 0.0045. atol 0.012: 1.6x the largest ELS error, below the RLS bias in a1.
    atol = 0.012
    np.testing.assert_allclose(tail, [-0.8, 0.5, 0.5], atol=atol)
    np.testing.assert_allclose(ident.final.C[0], 1.0)
    assert schur_stable(list(ident.final.C), radius=0.99 + 1e-12)
    # A posteriori versus a priori residuals both work.
    prior = identify(u, y, dataclasses.replace(cfg, residual='a_priori'), u_previous=0.0)
    np.testing.assert_allclose(prior.theta[-500:].mean(axis=0), [-0.8, 0.5, 0.5], atol=atol)
    # The bound tells ELS from plain RLS (which passed the earlier atol 0.08).
    rls = identify(u, y, dataclasses.replace(cfg, method='rls', nc=0), u_previous=0.0)
    rls_error = np.abs(rls.theta[-500:].mean(axis=0) - [-0.8, 0.5])
    assert np.max(rls_error) > atol, rls_error


def test_projection_of_c_hat() -> None:
    from gpc_ros.estimation.recursive import _project_monic

    c = _project_monic([1.0, 2.5, 1.0], 0.99)  # roots -0.5, -2
    np.testing.assert_allclose(np.sort(np.abs(np.roots(c))), [0.5, 0.99], rtol=1e-12)
    np.testing.assert_array_equal(_project_monic([1.0, 0.5], 0.99), [1.0, 0.5])


# -- retune --------------------------------------------------------------------------------


def test_retune_keeps_theta_and_p_and_rejects_structure() -> None:
    u, y = arx_data(102)
    cfg = EstimatorConfig(na=2, nb=2, trace=1.0, forgetting_min=1e-6)
    est = RecursiveEstimator(cfg)
    for t in range(1, 100):
        est.update(u[t - 1], y[t])
    before = est.state
    est.retune(dataclasses.replace(cfg, gain_sign=1, forgetting_min=0.7))
    np.testing.assert_array_equal(est.state.theta, before.theta)
    np.testing.assert_array_equal(est.state.P, before.P)
    est.retune(dataclasses.replace(cfg, trace=2.0))
    m = est.update(u[99], y[100])
    np.testing.assert_allclose(m.trace, 2.0, rtol=1e-12)  # rescaled to the new tr_0
    est.retune(dataclasses.replace(cfg, trace=2.0, C_e=(1.0, -0.8)))
    assert est.state.hold_left == est.config.hold_window()
    with pytest.raises(ValueError, match=r'na: 2 -> 3'):
        est.retune(dataclasses.replace(cfg, na=3))
    with pytest.raises(ValueError, match=r"method: 'rls' -> 'els'"):
        est.retune(dataclasses.replace(cfg, method='els', nc=1))


# -- validation ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('field', 'value'),
    [
        ('na', -1),
        ('na', 11),
        ('na', 1.5),
        ('nb', -1),
        ('nb', 31),
        ('nc', 1),  # nc > 0 needs ELS
        ('C_e', (2.0, -0.5)),
        ('C_e', (1.0, -1.2)),
        ('C_e', (1.0, -2.0, 1.0)),
        ('C_e', ()),
        ('C_e', (1.0, math.nan)),
        ('method', 'kalman'),
        ('residual', 'both'),
        ('c_max_root', 1.0),
        ('forgetting', 'exponential'),
        ('fixed_forgetting', 0.0),
        ('fixed_forgetting', 1.01),
        ('forgetting_min', 0.0),
        ('forgetting_min', 1.5),
        ('trace', 0.0),
        ('trace', -1.0),
        ('trace', math.inf),
        ('trace', math.nan),
        ('theta0', (1.0, 2.0, 3.0)),
        ('theta0', (1.0, math.nan)),
        ('P0_diagonal', (1.0, -1.0)),
        ('P0_diagonal', (1.0,)),
        ('startup_samples', -1),
        ('startup_factor', 0.5),
        ('setpoint_samples', -2),
        ('setpoint_factor', math.inf),
        ('setpoint_threshold', -0.1),
        ('check_finite', 'yes'),
        ('gain_sign', 2),
        ('gain_check', 'A1'),
        ('gain_min', 0.0),
        ('gain_max', math.inf),
        ('require_stable_A', 1),
        ('stable_radius', 1.5),
        ('max_relative_change', 0.0),
        ('max_relative_change', math.nan),
        ('jump_floor', 0.0),
        ('max_condition', 0.5),
        ('hold_samples', -1),
        ('condition_every', 0),
    ],
)
def test_invalid_settings_are_rejected_with_name_and_value(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf'EstimatorConfig\.{field}: .*got ') as info:
        EstimatorConfig(**{field: value})  # type: ignore[arg-type]
    assert repr(value) in str(info.value)


def test_gain_max_must_exceed_gain_min() -> None:
    with pytest.raises(ValueError, match=r'EstimatorConfig\.gain_max: must exceed gain_min'):
        EstimatorConfig(gain_min=2.0, gain_max=1.0)


def test_els_requires_nc() -> None:
    with pytest.raises(ValueError, match=r'EstimatorConfig\.nc: .*got 0'):
        EstimatorConfig(method='els', nc=0)
    assert EstimatorConfig(method='els', nc=3).n_theta == 5


def test_identify_and_batch_input_validation() -> None:
    with pytest.raises(ValueError, match='u: must be finite'):
        identify([0.0, math.nan, 1.0], [0.0, 0.0, 0.0], EstimatorConfig())
    with pytest.raises(ValueError, match='equal lengths'):
        batch_least_squares([0.0, 1.0], [0.0], EstimatorConfig())
    with pytest.raises(ValueError, match='nc = 0'):
        batch_least_squares([0.0, 1.0], [0.0, 1.0], EstimatorConfig(method='els', nc=1))

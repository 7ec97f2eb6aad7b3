"""Recursive versus batch least squares, and Hypothesis properties of the covariance."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from gpc_ros.estimation.batch import batch_least_squares, identify
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator


def random_record(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal(n), rng.standard_normal(n)


def test_fixed_forgetting_one_equals_batch_with_prior() -> None:
    """λ = 1: RLS is exactly the regularised LS with prior (θ0, P0); agree to 1e-10.

    300 rank-1 updates of a 6x6 P with cond(R) ~ 1e2 accumulate rounding ~1e-13; 1e-10
    relative is a rounding bound with margin, not a fit.
    """
    u, y = random_record(300, 1)
    cfg = EstimatorConfig(
        na=2, nb=3, C_e=(1.0, -1.6, 0.64), forgetting='fixed', startup_samples=0, trace=3.0
    )
    rec = identify(u, y, cfg).state.theta
    bat = batch_least_squares(u, y, cfg, prior=True).theta
    np.testing.assert_allclose(rec, bat, rtol=1e-10, atol=1e-12)


def test_huge_initial_covariance_equals_plain_batch() -> None:
    """λ = 1, P(0) = 1e8/n I: RLS equals unregularised batch LS to 1e-9 (absolute, θ ~ 1).

    Two errors meet here (measured on this record): the prior's bias falls as 1/tr_0
    (8.7e-11 at 1e8) and the rounding of the conventional (non-factorised) covariance update
    grows with tr_0 (5.6e-11 at 1e8, 1.4e-8 at 1e10, 2e-6 at 1e12: the cancellation in
    P - ggᵀ/(1 + φᵀPφ) at the first updates). 1e8 is the sweet spot; a UD form would push the
    rounding down.
    """
    u, y = random_record(400, 2)
    cfg = EstimatorConfig(na=2, nb=2, forgetting='fixed', startup_samples=0, trace=1e8)
    rec = identify(u, y, cfg).state.theta
    bat = batch_least_squares(u, y, cfg, prior=False).theta
    np.testing.assert_allclose(rec, bat, rtol=0, atol=1e-9)


def test_constant_trace_equals_weighted_batch() -> None:
    """Constant trace: P(t)^-1 = μ(t)[P(t-1)^-1 + φφᵀ], so θ is the weighted LS with
    λ_k = μ(t-1); agree to 1e-9 (rounding over 500 updates with μ down to ~0.6)."""
    u, y = random_record(500, 3)
    cfg = EstimatorConfig(
        na=2, nb=1, C_e=(1.0, -0.8), trace=0.05, startup_samples=0, forgetting_min=1e-9
    )
    ident = identify(u, y, cfg)
    mus = [e.forgetting_factor for e in ident.estimates]
    assert min(mus[1:]) < 0.95  # the forgetting is really variable
    lam = [1.0, *mus[1:-1]]  # row of sample t: λ = μ(t-1); the first row has no forgetting
    bat = batch_least_squares(u, y, cfg, prior=True, forgetting=lam).theta
    np.testing.assert_allclose(ident.state.theta, bat, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([e.trace for e in ident.estimates[1:]], 0.05, rtol=1e-12)


@given(
    data=st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=3, max_size=80),
    na=st.integers(0, 3),
    nb=st.integers(0, 4),
    trace=st.floats(1e-3, 1e3),
    forgetting_min=st.floats(0.05, 1.0),
    ce=st.sampled_from([(1.0,), (1.0, -0.8), (1.0, -1.8, 0.81)]),
)
def test_covariance_stays_symmetric_positive_definite_with_constant_trace(
    *,
    data: list[tuple[float, float]],
    na: int,
    nb: int,
    trace: float,
    forgetting_min: float,
    ce: tuple[float, ...],
) -> None:
    cfg = EstimatorConfig(na=na, nb=nb, C_e=ce, trace=trace, forgetting_min=forgetting_min)
    est = RecursiveEstimator(cfg)
    for u, y in data:
        m = est.update(u, y)
        s = est.state
        np.testing.assert_array_equal(s.P, s.P.T)  # exactly symmetric by construction
        assert np.all(np.linalg.eigvalsh(s.P) > 0.0)
        assert np.all(np.isfinite(s.theta))
        if m.accepted and not s.forgetting_bound_active:
            # constant trace to rounding (n <= 9 diagonal terms, relative 1e-12)
            np.testing.assert_allclose(m.trace, s.target_trace, rtol=1e-12)
        else:
            assert m.trace <= s.target_trace * (1 + 1e-12)
        assert 0.0 < m.forgetting_factor <= 1.0

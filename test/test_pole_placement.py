"""Pole placement (thesis chapter 3): unit, reference and property tests.

Tolerances are stated where they are used, with the reason.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from gpc_ros.control.control_law import ActuatorLimits, DesignError
from gpc_ros.control.pid import PIDConfig, PIDController
from gpc_ros.control.pole_placement import (
    PPConfig,
    PPController,
    PPDesign,
    closed_loop_characteristic,
    design_pp,
    i_on_sp_gains,
    pid_on_sp_gains,
    pid_structure,
)
from gpc_ros.core.poly import (
    DELTA,
    Poly,
    at_one,
    from_roots,
    lfilter_ic,
    max_abs_root,
    mul,
    roots,
    shift,
    zoh_discretize,
)

# ------------------------------------------------------------------------------------------
# Helpers

Signal = Sequence[float] | npt.NDArray[np.float64]  # a list or an array of samples


def poly(*c: float) -> Poly:
    return np.array(c, dtype=float)


def simulate(
    ctrl: PPController | PIDController,
    A: Poly,
    B: Poly,
    w: Signal,
    *,
    d_u: Signal | None = None,
    D: Poly | None = None,
    v: Signal | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop on the true process ``A y(t) = B (u + d_u)(t-1) + D v(t-1)`` from rest."""
    n = len(w)
    d_u_arr = np.zeros(n) if d_u is None else np.asarray(d_u, dtype=float)
    v_arr = np.zeros(n) if v is None else np.asarray(v, dtype=float)
    D = np.zeros(1) if D is None else D
    y = np.zeros(n)
    u = np.zeros(n)
    for t in range(n):
        acc = 0.0
        for i in range(1, A.size):
            if t - i >= 0:
                acc -= A[i] * y[t - i]
        for j in range(B.size):
            if t - 1 - j >= 0:
                acc += B[j] * (u[t - 1 - j] + d_u_arr[t - 1 - j])
        for j in range(D.size):
            if t - 1 - j >= 0:
                acc += D[j] * v_arr[t - 1 - j]
        y[t] = acc
        u[t] = ctrl.step(float(w[t]), acc, v=float(v_arr[t]))
    return u, y


def steps(n: int, levels: Sequence[tuple[int, float]]) -> np.ndarray:
    w = np.zeros(n)
    for start, level in levels:
        w[start:] = level
    return w


def match_roots(found: np.ndarray, expected: np.ndarray, atol: float) -> None:
    """Each expected root has its own found root within ``atol`` (roots are separated)."""
    assert found.size == expected.size, (found, expected)
    left = list(found)
    for z in expected:
        k = int(np.argmin([abs(z - f) for f in left]))
        assert abs(z - left[k]) <= atol, (z, found)
        left.pop(k)


# Thesis processes (Table 5.1) as the one tested converter gives them.
A_C, B_C = zoh_discretize([1.0], np.polymul(np.polymul([1, 1], [3, 1]), [5, 1]).tolist(), 1.0)
A_F, B_F = zoh_discretize([458.0], np.polymul([1, 1], [1, 30, 229]).tolist(), 0.1)
C2 = mul(poly(1, -0.9), poly(1, -0.9))


def true_max_pole(
    model: tuple[Poly, Poly], process: tuple[Poly, Poly], P: Poly, C_c: Poly
) -> float:
    """Max |pole| of ``Ĝ A Δ + q^-1 B F̂`` with the TRUE A, B (thesis 6.4, L3037-3041)."""
    design = design_pp(*model, PPConfig(P=P, C_c=C_c))
    return max_abs_root(closed_loop_characteristic(*process, design))


# ------------------------------------------------------------------------------------------
# Unit: shapes, degrees, validation


def test_minimal_degrees_and_first_coefficient() -> None:
    # ng = nb, nf = max(na, np + nc - nb - 1) (3.2.1); g0 = p̄0 = 1 from the first row.
    A, B = poly(1, -0.9), poly(0, 0, 0.1, 0.2)  # na = 1, nb = 3 (two samples dead time)
    d = design_pp(A, B, PPConfig(P=poly(1, -0.8), C_c=C2))
    assert d.G.size == 4
    assert d.F.size == 2  # max(1, 1 + 2 - 3 - 1)
    assert d.G[0] == pytest.approx(1.0, abs=1e-14)
    d = design_pp(poly(1, -0.9), poly(0.1), PPConfig(P=mul(poly(1, -0.8), C2)))
    assert d.G.size == 1 and d.F.size == 3  # nf = np + nc - nb - 1 = 2


def test_design_is_read_only() -> None:
    d = design_pp(poly(1, -0.9), poly(0.1), PPConfig())
    with pytest.raises(ValueError, match='read-only'):
        d.F[0] = 1.0


def test_law_mapping() -> None:
    # T = G, R = H, S = F, V = S_ff (3.1.21).
    D = poly(0.05, 0.02)
    d = design_pp(A_C, B_C, PPConfig(P=poly(1, -0.8), C_c=poly(1, -0.8), D=D))
    law = d.law
    assert_allclose(law.T, d.G, rtol=0, atol=0)
    assert_allclose(law.R, d.H, rtol=0, atol=0)
    assert_allclose(law.S, d.F, rtol=0, atol=0)
    # S_ff = D(1) G / B(1) (3.1.27); exact arithmetic of one product, so 1e-15.
    assert_allclose(law.V, at_one(D) * d.G / at_one(B_C), rtol=1e-15)
    assert_allclose(d.H, 0.2 * poly(1, -0.8) / at_one(B_C), rtol=1e-15)  # P(1) C/B(1) (3.1.14)


@pytest.mark.parametrize(
    ('kwargs', 'pattern'),
    [
        ({'P': poly(2, -0.8)}, r'P: must be monic.*2 - 0\.8q\^-1'),
        ({'P': poly(1, -1.2)}, r'P: roots must lie inside the unit circle.*1\.2'),
        ({'P': poly(1, -1.0)}, r'P: roots must lie inside'),
        ({'C_c': poly(1.5, -0.8)}, r'C_c: must be monic.*1\.5'),
        ({'C_c': poly(1, -2.0, 1.1)}, r'C_c: roots must lie inside the unit circle'),
        ({'P': poly(1, math.nan)}, r'P: coefficients must be finite.*nan'),
        ({'C_c': [1.0, math.inf]}, r'C_c: coefficients must be finite.*inf'),
        ({'D': poly(math.nan)}, r'D: coefficients must be finite'),
        ({'fsp_num': poly(0.5), 'fsp_den': poly(1.0)}, r'fsp_num/fsp_den: .*F_sp\(1\) = 1'),
        ({'fsp_num': poly(-1.0), 'fsp_den': poly(1, -2.0)}, r'fsp_den: .*stable'),
        ({'sample_time_s': 0.0}, r'sample_time_s: .*got 0\.0'),
        ({'sample_time_s': math.nan}, r'sample_time_s: .*got nan'),
        ({'cond_limit': 1.0}, r'cond_limit: .*got 1\.0'),
        ({'cond_limit': math.inf}, r'cond_limit: .*got inf'),
        ({'cond_limit': 1e16}, r'cond_limit: .*got 1e\+16'),
        ({'limits': (0.0, 1.0)}, r'limits: must be an ActuatorLimits'),
    ],
)
def test_config_rejects(kwargs: dict[str, object], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        PPConfig(**kwargs)  # type: ignore[arg-type]


def test_retune_with_replace() -> None:
    cfg = dataclasses.replace(PPConfig(), P=poly(1, -0.7))
    assert_allclose(cfg.P_bar, poly(1, -0.7))
    with pytest.raises(ValueError, match='P: must be monic'):
        dataclasses.replace(cfg, P=poly(0.3))


@pytest.mark.parametrize(
    ('A', 'B', 'pattern'),
    [
        (poly(1, -0.5), poly(0.1, -0.1), r'B\(1\) = 0 is zero .*B = 0\.1 - 0\.1q\^-1'),
        (poly(1, -0.5), poly(0, 0, 0), r'B = 0'),
        (poly(1, -0.5), poly(1e-309), r'B: .*too small'),
        (poly(2, -0.5), poly(0.1), r'A: the model denominator must be monic, got 2'),
        (poly(1, math.nan), poly(0.1), r'A: coefficients must be finite.*nan'),
        (poly(1, -0.5), poly(0.1, math.inf), r'B: coefficients must be finite.*inf'),
        # An exact common factor (1 - 0.5q^-1) of A Δ and B: S_V singular (3.2.1).
        (poly(1, -0.5), poly(0.1, -0.05), r'Sylvester matrix singular'),
    ],
)
def test_design_rejects_models(A: Poly, B: Poly, pattern: str) -> None:
    with pytest.raises(DesignError, match=pattern):
        design_pp(A, B, PPConfig(P=poly(1, -0.8)))


def test_trailing_zeros_are_dropped() -> None:
    # Exact trailing zeros are not poles or zeros: the design equals that of the trimmed model.
    cfg = PPConfig(P=poly(1, -0.8), C_c=poly(1, -0.9))
    a = design_pp(poly(1, -0.9, 0.0), poly(0.1, 0.05, 0.0), cfg)
    b = design_pp(poly(1, -0.9), poly(0.1, 0.05), cfg)
    assert_allclose(a.F, b.F, rtol=1e-14)
    assert_allclose(a.G, b.G, rtol=1e-14)


# ------------------------------------------------------------------------------------------
# Property: the poles are placed, offset-free, gain invariant, servo response (3.1.15)

# Roots within 0.01 of z = 0 are excluded: they make trailing coefficients of order 1e-300
# whose roots numpy trims away, a test artefact rather than a design property.
real_root = st.floats(min_value=-0.9, max_value=0.95).filter(lambda r: abs(r) >= 0.01)
design_root = st.floats(min_value=0.01, max_value=0.95)


@st.composite
def problems(draw: st.DrawFn) -> tuple[Poly, Poly, Poly, Poly]:
    """A random stable model (real poles), a numerator with B(1) away from 0, P and C_c."""
    A = from_roots(draw(st.lists(real_root, min_size=1, max_size=3)))
    coefficient = st.floats(min_value=-1.0, max_value=1.0).filter(lambda c: abs(c) >= 1e-3)
    b = draw(st.lists(coefficient | st.just(0.0), min_size=1, max_size=4))
    B = shift(np.array(b), draw(st.integers(min_value=0, max_value=2)))
    assume(abs(at_one(B)) > 0.05 * float(np.sum(np.abs(B))))
    # No (near-)common factor of A Δ and B: that makes S_V singular (3.2.1), tested apart.
    poles, zeros = roots(mul(A, DELTA)), roots(B)
    assume(all(abs(z - p) >= 0.02 for z in zeros for p in poles))
    P = from_roots(draw(st.lists(design_root, min_size=0, max_size=3)))
    C_c = from_roots(draw(st.lists(design_root, min_size=0, max_size=2)))
    return A, B, P, C_c


@given(problems())
def test_property_diophantine_identity(problem: tuple[Poly, Poly, Poly, Poly]) -> None:
    A, B, P, C_c = problem
    d = design_pp(A, B, PPConfig(P=P, C_c=C_c))
    char = closed_loop_characteristic(A, B, d)
    expected = np.zeros(char.size)
    expected[: P.size + C_c.size - 1] = mul(P, C_c)
    # LU with partial pivoting is backward stable: the residual of S_V x = t is of order
    # n eps (|S_V| |x|) whatever the conditioning. 1e-9 times that scale leaves a margin of
    # about 1e5 over the bound and still catches any wrong coefficient.
    scale = 1.0 + np.sum(np.abs(d.G)) * np.sum(np.abs(mul(A, DELTA)))
    scale += np.sum(np.abs(B)) * np.sum(np.abs(d.F))
    assert_allclose(char, expected, rtol=0, atol=1e-9 * scale)
    # Offset-free: F(1) = P(1)C(1)/B(1) = H(1) (3.1.18, 3.3.2). At q = 1 the identity reads
    # B(1)(F(1) - H(1)) = sum of the residuals, hence the bound.
    bound = char.size * 1e-9 * scale / abs(at_one(B))
    assert at_one(d.F) == pytest.approx(at_one(d.H), rel=0, abs=bound)


@given(problems())
def test_property_closed_loop_poles(problem: tuple[Poly, Poly, Poly, Poly]) -> None:
    A, B, P, C_c = problem
    target = roots(mul(P, C_c))
    # Separated roots (>= 0.05) make root finding well conditioned; a repeated root would
    # turn a 1e-15 coefficient error into an eps^(1/k) root error.
    assume(all(abs(a - b) >= 0.05 for i, a in enumerate(target) for b in target[i + 1 :]))
    d = design_pp(A, B, PPConfig(P=P, C_c=C_c))
    assume(d.well_conditioned)
    char = closed_loop_characteristic(A, B, d)
    n_target = target.size + 1
    # Beyond deg P̄ the coefficients cancel to rounding (checked in the identity test); as
    # polynomial roots they would be a k-fold root at 0 perturbed to eps^(1/k), so they are
    # cut off here and the degree of the closed loop is checked on its own.
    assert np.max(np.abs(char[n_target:]), initial=0.0) <= 1e-9 * np.max(np.abs(char))
    found = roots(char[:n_target])
    # Root error ~ coefficient error (~1e-13 at condition <= 1e4) / |P̄'(z)| (>= 0.05^5 here):
    # at most ~3e-8, so 1e-6.
    match_roots(found, target, atol=1e-6)


@given(problems(), st.floats(min_value=0.01, max_value=100.0), st.booleans())
def test_property_gain_invariance(
    problem: tuple[Poly, Poly, Poly, Poly], gain: float, negative: bool
) -> None:
    # Scaling B by K_p leaves G unchanged and scales F (and H) by 1/K_p (6.1.2).
    A, B, P, C_c = problem
    k = -gain if negative else gain
    cfg = PPConfig(P=P, C_c=C_c)
    d = design_pp(A, B, cfg)
    assume(d.well_conditioned)
    dk = design_pp(A, k * B, cfg)
    # The two systems differ only by rounding of the scaled columns: errors ~ cond * eps,
    # <= 1e4 * 2.2e-16, so rtol 1e-9 (with a matching atol for coefficients near 0).
    atol_g = 1e-9 * float(np.max(np.abs(d.G)))
    atol_f = 1e-9 * float(np.max(np.abs(d.F)))
    assert_allclose(dk.G, d.G, rtol=1e-9, atol=atol_g)
    assert_allclose(k * dk.F, d.F, rtol=1e-9, atol=atol_f)
    assert_allclose(k * dk.H, d.H, rtol=1e-12)
    if not negative:
        # The column scaling makes S_V D the same matrix up to rounding.
        assert dk.condition == pytest.approx(d.condition, rel=1e-6)


@given(problems())
def test_property_servo_response_and_cc_invariance(
    problem: tuple[Poly, Poly, Poly, Poly],
) -> None:
    # With H = P(1)C/B(1) the servo response is y = P(1) B q^-1 w/(P B(1)) and
    # u = P(1) A w/(P B(1)) for any C_c (3.1.15-3.1.16): checked through the runtime and a
    # true-process simulation, independently of the polynomial algebra above.
    A, B, P, C_c = problem
    # The separation of A Δ and B in problems() does not bound the Sylvester condition: a
    # design above cond_limit is refused by set_model by design (tested apart), so the
    # property is about the designs the controller takes.
    assume(design_pp(A, B, PPConfig(P=P, C_c=C_c)).well_conditioned)
    ctrl = PPController(PPConfig(P=P, C_c=C_c))
    assert ctrl.set_model(A, B)
    n = 80
    w = steps(n, [(3, 1.0), (40, -0.5)])
    u, y = simulate(ctrl, A, B, w)
    g = at_one(P) / at_one(B)
    y_ref = lfilter_ic(g * shift(B, 1), P, w)
    u_ref = lfilter_ic(g * A, P, w)
    # Rounding grows with the controller coefficients; at condition <= 1e4 and poles <= 0.95,
    # 1e-8 relative to the signal size is about 1e4 above the rounding level.
    scale_u = 1.0 + float(np.max(np.abs(u_ref)))
    assert_allclose(y, y_ref, rtol=0, atol=1e-8 * scale_u * (1 + float(np.sum(np.abs(B)))))
    assert_allclose(u, u_ref, rtol=0, atol=1e-8 * scale_u)


# ------------------------------------------------------------------------------------------
# Reference: the thesis runs under model-plant mismatch (Figs 6.5-6.7)

ROM_F = (poly(1, -0.93), poly(0.145))
ROM_C1 = (poly(1, -0.94), poly(0.080))
ROM_C2 = (poly(1, -0.91), poly(0.012, 0.023, 0.065))


def test_rohrs_stability_boundary_in_p1() -> None:
    # Fig 6.5: Rohrs' process F under PP on the ROM (1 - .93q^-1, .145), P = 1 - p1 q^-1,
    # C_c = 1 is stable "only for p1 >= 0.91" (L3035). The true closed-loop polynomial
    # Ĝ A Δ + q^-1 B F̂ crosses the unit circle once between p1 = 0.8 and 0.95, so bisection
    # finds the boundary; the digest's recomputation gives ~0.905, and the thesis, reading
    # from runs on a grid, states 0.91.
    def radius(p1: float) -> float:
        return true_max_pole(ROM_F, (A_F, B_F), poly(1, -p1), poly(1))

    lo, hi = 0.8, 0.95
    assert radius(lo) > 1.0 > radius(hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) > 1.0 else (lo, mid)
    assert 0.90 <= hi <= 0.91


@pytest.mark.parametrize(
    ('C_c', 'expected'),
    [(poly(1, -0.9), 0.916), (C2, 0.967)],
)
def test_rohrs_cc_stabilises_at_p1_08(C_c: Poly, expected: float) -> None:
    # Fig 6.5 at p1 = 0.8: unstable with C_c = 1, stabilised by a first- or second-order C_c
    # (digest 4.4 row 6.5: 0.916 / 0.967). 0.005 is the rounding of the quoted values.
    P = poly(1, -0.8)
    assert true_max_pole(ROM_F, (A_F, B_F), P, poly(1)) > 1.0
    assert true_max_pole(ROM_F, (A_F, B_F), P, C_c) == pytest.approx(expected, abs=0.005)


@pytest.mark.parametrize(
    ('rom', 'C_c', 'expected'),
    [
        (ROM_C1, poly(1), 1.167),
        (ROM_C1, poly(1, -0.9), 0.927),
        # Marginally unstable: the digest notes the thesis's p1 for Fig 6.6 is not stated and
        # probably differs from 0.8; this checks the computation, not the figure.
        (ROM_C1, C2, 1.004),
        (ROM_C2, poly(1), 0.899),
    ],
)
def test_process_c_reduced_models(rom: tuple[Poly, Poly], C_c: Poly, expected: float) -> None:
    # Figs 6.6-6.7 at p1 = 0.8 (digest 4.4 rows 6.6-6.7); 0.005 is the rounding of the values.
    radius = true_max_pole(rom, (A_C, B_C), poly(1, -0.8), C_c)
    assert radius == pytest.approx(expected, abs=0.005)


def test_two_degrees_of_freedom_cases_identical() -> None:
    # Table 6.1 / Fig 6.4: the three ways of getting P_s = 1 - .8q^-1 (servo) and
    # P_r = (1 - .8q^-1)(1 - .9q^-1) (regulation) give identical control laws, so identical
    # runs. Process C, exact model; setpoint steps and an input load step.
    Ps, Pr = poly(1, -0.8), mul(poly(1, -0.8), poly(1, -0.9))
    cases = [
        PPConfig(P=Ps, C_c=poly(1, -0.9)),
        PPConfig(P=poly(1), C_c=Pr, fsp_num=poly(0.2), fsp_den=Ps),
        PPConfig(P=Pr, C_c=poly(1), fsp_num=poly(1, -0.9) / 0.1, fsp_den=poly(1)),
    ]
    n = 120
    w = steps(n, [(5, 1.0), (70, 0.0)])
    d_u = steps(n, [(40, 0.1)])
    runs = []
    for cfg in cases:
        ctrl = PPController(cfg)
        assert ctrl.set_model(A_C, B_C)
        runs.append(simulate(ctrl, A_C, B_C, w, d_u=d_u))
    # Same law, different order of rounding (prefilter vs H): 1e-10 on signals of order 1.
    for u, y in runs[1:]:
        assert_allclose(u, runs[0][0], rtol=0, atol=1e-10)
        assert_allclose(y, runs[0][1], rtol=0, atol=1e-10)


def test_feedforward_exact_when_d_proportional_to_b() -> None:
    # (3.1.24): the measured disturbance enters as (D G - B S_ff) q^-1 Δv/(P C). With
    # D = k B the steady-state compensator S_ff = D(1) G/B(1) = k G cancels it exactly.
    B = poly(0.1, 0.05)
    A = poly(1, -1.2, 0.35)
    D = 0.5 * B
    cfg = PPConfig(P=poly(1, -0.7), C_c=poly(1, -0.8), D=D)
    n = 60
    v = steps(n, [(10, 1.0), (35, -2.0)])
    ctrl = PPController(cfg)
    assert ctrl.set_model(A, B)
    _, y = simulate(ctrl, A, B, np.zeros(n), D=D, v=v)
    assert_allclose(y, 0.0, atol=1e-12)  # exact cancellation up to rounding
    no_ff = PPController(dataclasses.replace(cfg, D=None))
    assert no_ff.set_model(A, B)
    _, y_open = simulate(no_ff, A, B, np.zeros(n), D=D, v=v)
    assert np.max(np.abs(y_open)) > 0.1  # without it the disturbance is seen


# ------------------------------------------------------------------------------------------
# Near-common factor (Fig 8.7) and the condition guard

A_87 = poly(1, -1.6678, 0.6796)  # (1 - .9596q^-1)(1 - .7082q^-1)
B_87 = poly(-0.0734, 0.0519)  # -.0734(1 - .7071q^-1), multiplying u(t-1)


def _scaled_sylvester(A: Poly, B: Poly, n_pbar: int) -> np.ndarray:
    """S_V (3.2.3) built column by column, B columns scaled to the 1-norm of A Δ."""
    abar = mul(A, DELTA)
    na, nb = A.size - 1, B.size - 1
    ng, nf = nb, max(na, n_pbar - 1 - nb - 1)
    n = ng + nf + 2
    S = np.zeros((n, n))
    for i in range(ng + 1):
        S[i : i + abar.size, i] = abar
    scale = np.sum(np.abs(abar)) / np.sum(np.abs(B))
    for i in range(nf + 1):
        S[i + 1 : i + 1 + B.size, ng + 1 + i] = scale * B
    return S


def test_condition_estimate_is_honest() -> None:
    # dgecon estimates ||S^-1||_1 from below (Hager/Higham); LAPACK's estimate is rarely off by
    # more than a factor of 3 and is usually exact for matrices this small.
    for A, B, P in [
        (A_87, B_87, poly(1, -0.8)),
        (A_C, B_C, poly(1, -0.8)),
        (A_F, B_F, mul(poly(1, -0.8), C2)),
        (poly(1, -0.9), poly(0, 0, 0.1, 0.2, 0.3, 0.1, 0.05), poly(1, -0.8)),
    ]:
        exact = float(np.linalg.cond(_scaled_sylvester(A, B, P.size), 1))
        est = design_pp(A, B, PPConfig(P=P)).condition
        assert exact / 3 <= est <= exact * (1 + 1e-9)


def test_near_common_factor_is_ill_conditioned() -> None:
    # Fig 8.7: the zero at .7071 is next to the pole at .7082.
    cfg = PPConfig(P=poly(1, -0.8))
    d = design_pp(A_87, B_87, cfg)
    assert d.condition > 10 * cfg.cond_limit  # ~1.6e5 against the default guard 1e4
    assert not d.well_conditioned
    # What the condition number means here: a change of 1e-4 in a2 (the estimator's noise
    # level) moves F by more than 20 % (1.5e-4 relative x condition 1.5e5 ~ 20).
    d2 = design_pp(A_87 + poly(0, 0, 1e-4), B_87, cfg)
    assert np.max(np.abs(d2.F - d.F)) > 0.2 * np.max(np.abs(d.F))
    # The same A with a nb = 0 model (Fig 8.8) is well conditioned.
    assert design_pp(A_87, poly(-0.0734), cfg).condition < 100


def test_controller_keeps_last_well_conditioned_law() -> None:
    cfg = PPConfig(P=poly(1, -0.8))
    ctrl = PPController(cfg)
    good_B = poly(-0.0734, -0.03)
    assert ctrl.set_model(A_87, good_B)
    kept = ctrl.design
    assert kept is not None
    assert not ctrl.set_model(A_87, B_87)  # Tzouanas and Shah: not used
    assert ctrl.design is kept
    assert ctrl.runtime.law is not None
    assert_allclose(ctrl.runtime.law.S, kept.F, rtol=0, atol=0)
    diag = ctrl.diagnostics
    assert diag.held_last_law
    assert diag.condition > cfg.cond_limit
    assert 'ill-conditioned' in diag.design_error
    assert 'kept the last well-conditioned law' in diag.design_error
    assert math.isfinite(ctrl.step(1.0, 0.0))
    # A larger guard accepts it (the user's choice), and a good model clears the report.
    ctrl.retune(dataclasses.replace(cfg, cond_limit=1e6))
    redesigned = ctrl.design  # retune redesigns the last *accepted* model, not the 8.7 one
    assert redesigned is not None
    assert_allclose(redesigned.F, kept.F, rtol=1e-14)
    assert ctrl.set_model(A_87, B_87)
    assert ctrl.set_model(A_87, good_B)
    assert not ctrl.diagnostics.held_last_law
    assert ctrl.diagnostics.design_error == ''


def test_controller_without_any_good_model_holds_output() -> None:
    ctrl = PPController(PPConfig(P=poly(1, -0.8)), u0=2.5)
    assert not ctrl.set_model(A_87, B_87)
    assert 'no law yet, output held' in ctrl.diagnostics.design_error
    assert ctrl.step(1.0, 0.0) == 2.5
    assert not ctrl.set_model(poly(1, -0.5), poly(0.1, -0.1))  # B(1) = 0
    assert 'B(1)' in ctrl.diagnostics.design_error
    assert math.isnan(ctrl.diagnostics.condition)


# ------------------------------------------------------------------------------------------
# Controller contract


def test_contract_reset_modes_and_retune() -> None:
    A, B = poly(1, -0.9), poly(0.1)
    ctrl = PPController(PPConfig(P=poly(1, -0.8), limits=ActuatorLimits(-5.0, 5.0)))
    assert ctrl.set_model(A, B)
    u, y = simulate(ctrl, A, B, steps(150, [(0, 1.0)]))
    # Steady state: y = w and u = w A(1)/B(1) = 1 (integral action, 3.1.20); the slowest
    # pole is 0.8, and 0.8^150 ~ 3e-15, so 1e-10.
    assert y[-1] == pytest.approx(1.0, abs=1e-10)
    assert u[-1] == pytest.approx(1.0, abs=1e-10)
    # Manual holds the output; back in automatic at steady state with w = y there is no bump.
    ctrl.set_mode('manual')
    assert ctrl.step(1.0, 1.0) == pytest.approx(u[-1])
    ctrl.set_mode('auto')
    assert ctrl.step(1.0, 1.0) == pytest.approx(u[-1], abs=1e-10)
    # Retune keeps the signal history: at steady state the new law makes no move either.
    ctrl.retune(dataclasses.replace(ctrl.config, P=poly(1, -0.5), C_c=poly(1, -0.9)))
    assert ctrl.step(1.0, 1.0) == pytest.approx(u[-1], abs=1e-10)
    assert ctrl.diagnostics.characteristic == pytest.approx((1.0, -1.4, 0.45))
    assert ctrl.diagnostics.max_pole == pytest.approx(0.9)
    ctrl.reset(u=0.0, y=0.0)
    assert ctrl.runtime.u == 0.0
    with pytest.raises(ValueError, match="mode: must be 'auto' or 'manual'"):
        ctrl.set_mode('cascade')  # type: ignore[arg-type]
    with pytest.raises(ValueError, match='manual_output: must be finite, got nan'):
        ctrl.set_mode('manual', math.nan)


def test_limits_respected() -> None:
    A, B = poly(1, -0.9), poly(0.1)
    ctrl = PPController(PPConfig(P=poly(1), limits=ActuatorLimits(-1.0, 1.0, du_max=0.3)))
    assert ctrl.set_model(A, B)
    u, _ = simulate(ctrl, A, B, steps(40, [(2, 5.0)]))
    assert np.all(np.abs(u) <= 1.0)
    assert np.all(np.abs(np.diff(u)) <= 0.3 + 1e-12)


# ------------------------------------------------------------------------------------------
# PID equivalents (3.3)

A2 = from_roots([0.8, 0.5])  # 1 - 1.3q^-1 + 0.4q^-2: na = 2
B0 = poly(0.25)  # nb = 0
TS = 2.0


def _compare_with_pid(pp: PPController, pid: PIDController, A: Poly, B: Poly) -> None:
    n = 120
    w = steps(n, [(5, 1.0), (60, -0.5)])
    d_u = steps(n, [(30, 0.2), (90, 0.0)])
    u_pp, _ = simulate(pp, A, B, w, d_u=d_u)
    u_pid, _ = simulate(pid, A, B, w, d_u=d_u)
    # The same law computed two ways (Sylvester solve vs closed form): 1e-10 on u of order 1.
    assert_allclose(u_pid, u_pp, rtol=0, atol=1e-10)


def test_i_on_sp_pid_equivalent() -> None:
    # PP with C = 1, na = 2, nb = 0 and third-order P is the "I on SP" PID of (3.3.12).
    P = from_roots([0.6, 0.6, 0.6])
    gains = i_on_sp_gains(A2, B0, P, TS)
    a1, a2 = A2[1], A2[2]
    p1, p2, p3 = P[1], P[2], P[3]
    k = a1 + a2 + p2 + 2 * p3
    assert gains.K_c == pytest.approx(-k / B0[0], rel=1e-14)  # (3.3.12)
    assert gains.tau_i_s == pytest.approx(-TS * k / (1 + p1 + p2 + p3), rel=1e-14)
    assert gains.tau_d_s == pytest.approx(-TS * (a2 + p3) / k, rel=1e-14)
    pp = PPController(PPConfig(P=P, sample_time_s=TS))
    assert pp.set_model(A2, B0)
    diag = pp.diagnostics
    assert diag.pid_form == 'i_on_sp'
    assert diag.pid is not None
    # The design's own law read back through (2.4.10) gives the same constants.
    assert diag.pid.K_c == pytest.approx(gains.K_c, rel=1e-12)
    assert diag.pid.tau_i_s == pytest.approx(gains.tau_i_s, rel=1e-12)
    assert diag.pid.tau_d_s == pytest.approx(gains.tau_d_s, rel=1e-12)
    pid = PIDController(PIDConfig.from_gains(gains, form='i_on_sp', sample_time_s=TS))
    _compare_with_pid(pp, pid, A2, B0)


def test_i_on_sp_pi_equivalent() -> None:
    # na = 1: "I on SP" PI (3.3.13-3.3.14).
    A1, P = poly(1, -0.85), from_roots([0.7, 0.6])
    gains = i_on_sp_gains(A1, B0, P, TS)
    assert gains.K_c == pytest.approx(-(A1[1] + P[2]) / B0[0], rel=1e-14)
    assert gains.tau_i_s == pytest.approx(-TS * (A1[1] + P[2]) / at_one(P), rel=1e-14)
    assert gains.tau_d_s == 0.0
    pp = PPController(PPConfig(P=P, sample_time_s=TS))
    assert pp.set_model(A1, B0)
    pid = PIDController(PIDConfig.from_gains(gains, form='i_on_sp', sample_time_s=TS))
    _compare_with_pid(pp, pid, A1, B0)


def test_pid_on_sp_equivalent() -> None:
    # C = A, P = 1 + p1 q^-1: G = 1, F = H = (1 + p1) A/b0 ([RECON] of 3.3.15), the PID with
    # everything on the error and the constants of (3.3.17).
    p1 = -0.7
    gains = pid_on_sp_gains(A2, B0, p1, TS)
    a1, a2 = A2[1], A2[2]
    assert gains.K_c == pytest.approx(-(1 + p1) * (a1 + 2 * a2) / B0[0], rel=1e-14)
    assert gains.tau_i_s == pytest.approx(-TS * (a1 + 2 * a2) / (1 + a1 + a2), rel=1e-14)
    assert gains.tau_d_s == pytest.approx(-TS * a2 / (a1 + 2 * a2), rel=1e-14)
    pp = PPController(PPConfig(P=poly(1, p1), C_c=A2, sample_time_s=TS))
    assert pp.set_model(A2, B0)
    d = pp.design
    assert d is not None
    assert_allclose(d.G, [1.0], atol=1e-14)
    assert_allclose(d.F, (1 + p1) * A2 / B0[0], rtol=1e-12)
    assert pid_structure(d, TS)[1] == 'pid_on_sp'
    pid = PIDController(PIDConfig.from_gains(gains, form='pid_on_sp', sample_time_s=TS))
    _compare_with_pid(pp, pid, A2, B0)


def test_pi_on_sp_equivalent() -> None:
    # na = 1, C = A: "PI on SP" (3.3.18); with τ_D = 0 it is the PI on the error.
    A1, p1 = poly(1, -0.85), -0.6
    gains = pid_on_sp_gains(A1, B0, p1, TS)
    assert gains.K_c == pytest.approx(-(1 + p1) * A1[1] / B0[0], rel=1e-14)
    assert gains.tau_i_s == pytest.approx(-TS * A1[1] / (1 + A1[1]), rel=1e-14)
    pp = PPController(PPConfig(P=poly(1, p1), C_c=A1, sample_time_s=TS))
    assert pp.set_model(A1, B0)
    pid = PIDController(PIDConfig.from_gains(gains, form='pi_on_sp', sample_time_s=TS))
    _compare_with_pid(pp, pid, A1, B0)


def test_pid_structure_absent_for_general_models() -> None:
    d = design_pp(A_C, B_C, PPConfig(P=poly(1, -0.8)))
    assert pid_structure(d, 1.0) == (None, '')
    # C = 1 - .8q^-1 with nb = 0: G = 1 but H is neither F(1), F nor (3.3.7b).
    d = design_pp(A2, B0, PPConfig(P=poly(1, -0.8), C_c=poly(1, -0.8)))
    assert pid_structure(d, 1.0) == (None, '')


@pytest.mark.parametrize(
    ('call', 'pattern'),
    [
        (lambda: i_on_sp_gains(A_C, B0, poly(1), 1.0), r'A: a PID equivalent needs .*na = 1 or 2'),
        (lambda: i_on_sp_gains(A2, poly(0.1, 0.1), poly(1), 1.0), r'B: .*nb = 0'),
        (lambda: i_on_sp_gains(A2, B0, poly(1, 0, 0, 0, 0.1), 1.0), r'P: .*degree <= na \+ 1'),
        (lambda: pid_on_sp_gains(A2, B0, 1.2, 1.0), r'p1: .*got 1\.2'),
        (lambda: pid_on_sp_gains(poly(1, -1.5), B0, 0.5, 1.0), r'A: C = A must be stable'),
    ],
)
def test_pid_equivalent_rejects(call: object, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        call()  # type: ignore[operator]


def test_pp_design_type() -> None:
    assert isinstance(design_pp(A2, B0, PPConfig()), PPDesign)

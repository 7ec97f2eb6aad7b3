"""Properties of GPC that hold for any stable model (Hypothesis), checked against numpy.

The reference quantities are built here independently of gpc_ros.control.gpc: ``E_j`` and ``G̃_j``
by
series division of ``C P/(AΔ)`` and ``P B/(AΔ)``, ``F_j = q^j (C P - E_j AΔ)``,
``Ḡ_j = q^j (E_j B - G̃_j C)`` (2.2.16, 2.2.20) and ``h`` by least squares (2.1.21).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from gpc_ros.control import gpc as gpc_module
from gpc_ros.control.control_law import DesignError, IncrementalController, RSTLaw
from gpc_ros.control.gpc import GPCConfig, GPCDesign, design_gpc, exact_condition, minimum_horizon
from gpc_ros.core.poly import DELTA, Poly, add, at_one, from_roots, mul, pad, shift
from gpc_ros.sim import analysis

# ------------------------------------------------------------------------------------------
# Strategies.


@st.composite
def stable_monic(draw: st.DrawFn, min_degree: int, max_degree: int, radius: float = 0.9) -> Poly:
    """Monic polynomial with real roots and complex pairs inside ``|z| <= radius``."""
    degree = draw(st.integers(min_degree, max_degree))
    roots: list[complex] = []
    while len(roots) < degree:
        if degree - len(roots) >= 2 and draw(st.booleans()):
            r = draw(st.floats(0.05, radius))
            theta = draw(st.floats(0.1, math.pi - 0.1))
            roots.append(r * complex(math.cos(theta), math.sin(theta)))
            roots.append(roots[-1].conjugate())
        else:
            roots.append(complex(draw(st.floats(-radius, radius))))
    return from_roots(roots) if roots else np.array([1.0])


@st.composite
def numerator(draw: st.DrawFn, max_nb: int = 3) -> Poly:
    """``B`` with ``nb`` in 0..max_nb, a clear steady-state gain and a clear first term."""
    nb = draw(st.integers(0, max_nb))
    B = np.array([draw(st.floats(-2.0, 2.0)) for _ in range(nb + 1)])
    norm = float(np.sum(np.abs(B)))
    assume(norm > 0.05)
    assume(abs(at_one(B)) > 0.2 * norm)  # K_p well away from 0 (B(1) = 0: no gain)
    assume(abs(B[0]) > 0.1 * norm)  # g0 = b0 not negligible: G_rᵀG_r well conditioned
    return B


@dataclass(frozen=True)
class Case:
    A: Poly
    B: Poly
    C_c: Poly
    P: Poly
    config: GPCConfig


@st.composite
def cases(draw: st.DrawFn) -> Case:
    A = draw(stable_monic(1, 3))
    B = draw(numerator())
    C_c = draw(stable_monic(0, 2))
    P = draw(stable_monic(0, 2))
    n1 = draw(st.integers(1, 3))
    n2 = draw(st.integers(n1, 15))
    nu = draw(st.integers(1, min(4, n2)))
    lam = draw(st.sampled_from([0.0, 0.0, 1e-3, 0.1, 1.0, 10.0]))
    try:
        config = GPCConfig(n1=n1, n2=n2, nu=nu, lam=lam, P=P, C_c=C_c)
    except ValueError:
        assume(False)
        raise
    return Case(A=A, B=B, C_c=C_c, P=config.P_normalised, config=config)


def _design(A: Poly, B: Poly, config: GPCConfig) -> GPCDesign:
    try:
        design = design_gpc(A, B, config)
    except DesignError:
        assume(False)
        raise
    # Rounding in h grows like cond(G_rᵀG_r + λI) eps; the 2-norm value by SVD below 1e5 keeps
    # it near 1e-11 relative, so the 1e-9..1e-7 comparisons below test the algebra.
    assume(exact_condition(design, config) < 1e5)
    return design


# ------------------------------------------------------------------------------------------
# Independent numpy reference.


def series(num: Poly, den: Poly, n: int) -> Poly:
    """First ``n`` coefficients of ``num/den`` (den monic) by long division."""
    out = np.zeros(n)
    rem = pad(num.astype(float), n + den.size)
    for k in range(n):
        out[k] = rem[k]
        rem[k : k + den.size] -= out[k] * den
    return out


@dataclass(frozen=True)
class Predictor:
    E: list[Poly]
    F: list[Poly]
    G_tilde: list[Poly]
    G_bar: list[Poly]
    g: Poly


def predictor(A: Poly, B: Poly, C: Poly, P: Poly, n2: int) -> Predictor:
    """``E_j, F_j, G̃_j, Ḡ_j`` for j = 1..N2 (2.2.16, 2.2.20), from series divisions."""
    a_bar = mul(A, DELTA)
    cp = mul(C, P)
    e_all = series(cp, a_bar, n2)
    g_all = series(mul(P, B), a_bar, n2)  # the g̃ are the first coefficients of PB/(AΔ)
    E, F, Gt, Gb = [], [], [], []
    for j in range(1, n2 + 1):
        E_j = e_all[:j]
        resid = add(cp, -mul(E_j, a_bar))  # C P - E_j AΔ = q^-j F_j
        F.append(resid[j:])
        E.append(E_j)
        Gt_j = g_all[:j]
        resid_g = add(mul(E_j, B), -mul(Gt_j, C))  # E_j B - G̃_j C = q^-j Ḡ_j
        Gb.append(resid_g[j:])
        Gt.append(Gt_j)
    return Predictor(E=E, F=F, G_tilde=Gt, G_bar=Gb, g=g_all)


def gain_vector(g: Poly, config: GPCConfig) -> Poly:
    """First row of ``(G_rᵀG_r + λI)^-1 G_rᵀ`` (2.1.20-2.1.21) by a linear solve."""
    rows = config.n2 - config.n1 + 1
    G_r = np.zeros((rows, config.nu))
    for r, j in enumerate(range(config.n1, config.n2 + 1)):
        for k in range(config.nu):
            if j - 1 - k >= 0:
                G_r[r, k] = g[j - 1 - k]
    M = G_r.T @ G_r + config.lam * np.eye(config.nu)
    solution = np.asarray(np.linalg.solve(M, G_r.T), dtype=np.float64)
    first: Poly = solution[0]
    return first


def _close(a: Poly, b: Poly, atol: float, *, scale: float = 1.0) -> None:
    """Equal to ``atol`` relative to the largest coefficient, or to ``scale`` if larger."""
    n = max(a.size, b.size)
    scale = max(scale, float(np.max(np.abs(a))), float(np.max(np.abs(b))))
    np.testing.assert_allclose(pad(a, n), pad(b, n), atol=atol * scale, rtol=0)


# ------------------------------------------------------------------------------------------
# Properties.


@given(cases())
def test_diophantine_identity_and_the_rst_polynomials(case: Case) -> None:
    # C P = E_j AΔ + q^-j F_j (2.2.16): the series-division E_j leaves a remainder whose first
    # j coefficients vanish; S = Σ h_j F_j, T = C + q^-1 Σ h_j Ḡ_j, R = C Σ h_j (2.3.14) built
    # from it match the design.
    cfg = case.config
    design = _design(case.A, case.B, cfg)
    ref = predictor(case.A, case.B, case.C_c, case.P, cfg.n2)
    a_bar = mul(case.A, DELTA)
    for j in range(1, cfg.n2 + 1):
        rebuilt = add(mul(ref.E[j - 1], a_bar), shift(ref.F[j - 1], j))
        _close(rebuilt, mul(case.C_c, case.P), 1e-9)
    h = gain_vector(ref.g, cfg)
    np.testing.assert_allclose(design.h, h, atol=1e-9 * max(1.0, float(np.max(np.abs(h)))))
    np.testing.assert_allclose(design.g, ref.g, atol=1e-9)
    js = range(cfg.n1, cfg.n2 + 1)
    S = np.zeros(1)
    G_sum = np.zeros(1)
    for hj, j in zip(h, js, strict=True):
        S = add(S, hj * ref.F[j - 1])
        G_sum = add(G_sum, hj * ref.G_bar[j - 1])
    law = design.law
    # The sums cancel: |h_j| can be 1e4 while Σ h_j ≈ 1 (small A, B), so the rounding of both
    # implementations is relative to Σ|h_j| times the largest F_j, Ḡ_j coefficient.
    size = float(np.sum(np.abs(h)))
    f_max = max(float(np.max(np.abs(ref.F[j - 1]), initial=0.0)) for j in js)
    g_max = max(float(np.max(np.abs(ref.G_bar[j - 1]), initial=0.0)) for j in js)
    _close(law.S, S, 1e-9, scale=size * f_max)
    _close(law.T, add(case.C_c, shift(G_sum, 1)), 1e-9, scale=size * max(1.0, g_max))
    _close(law.R, float(np.sum(h)) * case.C_c, 1e-9, scale=size)


@given(cases())
def test_offset_free_s1_equals_r1_and_unit_servo_gain(case: Case) -> None:
    # F_j(1) = C(1) P(1) = C(1), so S(1) = R(1) (2.3.15 steady state): the servo gain
    # q^-1 BR/Φ at z = 1 is R(1)/S(1) = 1 and G_yd(1) = G_ud(1) = 0, model exact or not.
    design = _design(case.A, case.B, case.config)
    law = design.law
    scale = max(1.0, float(np.sum(np.abs(law.S))))
    assert abs(at_one(law.S) - at_one(law.R)) <= 1e-9 * scale
    tfs = analysis.transfer_functions(law, case.A, case.B)
    assert abs(tfs.servo.dc_gain - 1.0) <= 1e-8
    assert abs(at_one(tfs.output_disturbance.num)) <= 1e-12 * scale


@given(cases(), stable_monic(1, 3))
def test_servo_response_does_not_depend_on_c_c(case: Case, C_other: Poly) -> None:
    # With an exact model C_c cancels from the servo path (4.5.15-4.5.16). As rational
    # functions: cross-multiplied numerators and denominators agree (any loop); as step
    # responses over 60 samples when the loop is stable (an unstable one grows), atol 1e-8.
    cfg1 = replace(case.config, C_c=np.array([1.0]))
    cfg2 = replace(case.config, C_c=C_other)
    tf1 = analysis.transfer_functions(_design(case.A, case.B, cfg1).law, case.A, case.B).servo
    tf2 = analysis.transfer_functions(_design(case.A, case.B, cfg2).law, case.A, case.B).servo
    _close(mul(tf1.num, tf2.den), mul(tf2.num, tf1.den), 1e-8)
    loop = analysis.closed_loop(_design(case.A, case.B, cfg1).law, case.A, case.B)
    if loop.max_abs_pole < 0.98:
        y1, y2 = tf1.step(60), tf2.step(60)
        np.testing.assert_allclose(y2, y1, atol=1e-8 * max(1.0, float(np.max(np.abs(y1)))))


@given(cases(), st.floats(0.01, 100.0), st.booleans(), st.floats(0.01, 100.0))
def test_output_response_is_gain_invariant(
    case: Case, gain: float, negative: bool, lam_rel: float
) -> None:
    # B -> K B in model and plant: with λ = 0, h -> h/K, T unchanged, R, S -> /K (4.1.5); with
    # λ = λ_rel B(1)^2 the same holds (4.3.7-4.3.9). Φ is then unchanged, and so are the output
    # responses to w, d_u and d_y (compared as rational functions, relative 1e-7).
    K = -gain if negative else gain
    for cfg in (replace(case.config, lam=0.0), replace(case.config, lam_rel=lam_rel)):
        law1 = _design(case.A, case.B, cfg).law
        law2 = _design(case.A, K * case.B, cfg).law
        t1 = analysis.transfer_functions(law1, case.A, case.B)
        t2 = analysis.transfer_functions(law2, case.A, K * case.B)
        for a, b in (
            (t1.servo, t2.servo),
            (t1.input_disturbance, t2.input_disturbance),
            (t1.output_disturbance, t2.output_disturbance),
        ):
            _close(mul(a.num, b.den), mul(b.num, a.den), 1e-7)


class RecedingHorizon:
    """GPC computed the long way at every sample (2.1.11-2.1.21, 2.2.19-2.2.22).

    ``f(t+j) = F_j y^f(t) + Ḡ_j Δu^f(t-1)`` with ``y^f = y/C``, ``Δu^f = Δu/C``; the first
    move is ``Δu(t) = h (w - f)`` for constant future setpoints (2.3.3).
    """

    def __init__(self, A: Poly, B: Poly, config: GPCConfig) -> None:
        self.cfg = config
        self.C = config.C_c
        self.ref = predictor(A, B, self.C, config.P_normalised, config.n2)
        self.h = gain_vector(self.ref.g, config)
        self.yf: list[float] = []
        self.duf: list[float] = []
        self.y: list[float] = []
        self.du: list[float] = []
        self.u = 0.0

    @staticmethod
    def _filter(x: list[float], xf: list[float], C: Poly) -> float:
        """Newest sample of ``x/C``: ``xf(t) = x(t) - Σ_{i>=1} c_i xf(t-i)``."""
        acc = x[-1]
        for i in range(1, C.size):
            if len(xf) >= i:
                acc -= C[i] * xf[-i]
        return acc

    def _past(self, history: list[float], poly: Poly) -> float:
        """``poly(q^-1) x(t)`` with ``history[-1] = x(t)`` and zero before the start."""
        return float(sum(c * history[-1 - i] for i, c in enumerate(poly) if len(history) > i))

    def step(self, w: float, y: float) -> float:
        self.y.append(y)
        self.yf.append(self._filter(self.y, self.yf, self.C))
        f = []
        for j in range(self.cfg.n1, self.cfg.n2 + 1):
            free = self._past(self.yf, self.ref.F[j - 1])  # F_j y^f(t)
            free += self._past(self.duf, self.ref.G_bar[j - 1]) if self.duf else 0.0
            f.append(free)  # + Ḡ_j Δu^f(t-1)
        du = float(self.h @ (w - np.asarray(f)))
        self.du.append(du)
        self.duf.append(self._filter(self.du, self.duf, self.C))
        self.u += du
        return self.u


def _run(
    controller: IncrementalController | RecedingHorizon,
    A: Poly,
    B: Poly,
    w: npt.NDArray[np.float64],
    d: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    n = w.size
    y = np.zeros(n)
    u = np.zeros(n)
    for t in range(n):
        acc = d[t]
        for i in range(1, A.size):
            acc -= A[i] * y[t - i] if t - i >= 0 else 0.0
        for i in range(B.size):
            acc += B[i] * u[t - 1 - i] if t - 1 - i >= 0 else 0.0
        y[t] = acc
        u[t] = controller.step(float(w[t]), float(y[t]))
    return u


@given(cases(), st.integers(0, 2**32 - 1))
def test_receding_horizon_equals_the_rst_form(case: Case, seed: int) -> None:
    # The same law in two forms on the model with random setpoint steps and load changes.
    # Only a stable loop is compared (an unstable one amplifies rounding); 1e-9 relative.
    design = _design(case.A, case.B, case.config)
    assume(analysis.closed_loop(design.law, case.A, case.B).max_abs_pole < 0.99)
    rng = np.random.default_rng(seed)
    n = 60
    w = np.repeat(rng.normal(size=6), 10)
    d = np.cumsum(rng.normal(size=n) * (rng.random(n) < 0.1))  # random steps (5.1.1 d_u)
    u_rst = _run(IncrementalController(design.law), case.A, case.B, w, d)
    u_rh = _run(RecedingHorizon(case.A, case.B, case.config), case.A, case.B, w, d)
    np.testing.assert_allclose(u_rst, u_rh, atol=1e-9 * max(1.0, float(np.max(np.abs(u_rh)))))


@st.composite
def well_damped(draw: st.DrawFn) -> tuple[Poly, Poly, Poly]:
    """Real poles in [0.3, 0.85], 0.15 apart; B with positive coefficients."""
    na = draw(st.integers(1, 3))
    poles = sorted(draw(st.floats(0.3, 0.85)) for _ in range(na))
    assume(all(b - a >= 0.15 for a, b in itertools.pairwise(poles)))
    nb = draw(st.integers(0, 3))
    B = np.array([draw(st.floats(0.1, 1.0)) for _ in range(nb + 1)])
    return from_roots(poles), B, np.asarray(poles)


@given(well_damped())
def test_mean_level_moves_the_poles_to_the_open_loop_poles(model: tuple[Poly, Poly, Poly]) -> None:
    # OH with N2 -> ∞ is mean-level control (2.5.11): Φ/t0 -> A (2.5.16-2.5.20). The part of
    # the step response still in transient adds O(1/N2) to S and T: at N2 = 300 Φ/t0 is
    # within ~2e-3 of A (5e-3 asserted). Simple, well-separated poles move by about as much
    # (atol 1e-2); the extra roots at the origin form a multiple root that spreads like
    # (1/N2)^(1/m), so they are only bounded (|z| < 0.15) and the A roots are kept away from
    # the origin and from each other, and real (a well-damped, monotone step response).
    A, B, poles = model
    law = design_gpc(A, B, GPCConfig(n1=1, n2=300, nu=1)).law
    phi = analysis.characteristic_polynomial(law, A, B)
    n = max(phi.size, A.size)
    np.testing.assert_allclose(pad(phi / phi[0], n), pad(A, n), atol=5e-3)
    computed = analysis.closed_loop_poles(law, A, B)
    na = A.size - 1
    np.testing.assert_allclose(np.sort(computed[:na].real), poles, atol=1e-2)
    np.testing.assert_allclose(computed[:na].imag, 0.0, atol=1e-2)
    assert np.all(np.abs(computed[na:]) < 0.15)


@given(stable_monic(1, 3), numerator(), st.integers(0, 3))
def test_deadbeat_puts_every_pole_at_the_origin(A: Poly, B: Poly, extra: int) -> None:
    # LW settings with λ = 0: NU = na + 1, N1 = nb + 1, N2 >= NU + N1 - 1 (Table 2.1, L1258).
    # All poles at the origin means Φ = t0: its other coefficients vanish to rounding. That is
    # relative to ||T||·||AΔ|| + ||B||·||S|| (the terms that cancel) times the conditioning of
    # the λ = 0 solve (up to ~1e6 here, see _design): 1e-7 relative, against O(1) for a loop
    # that is not deadbeat. The roots themselves are not a usable test: a root of
    # multiplicity m at 0 is computed with magnitude ~eps^(1/m), up to ~1e-2 for m = 7.
    na, nb = A.size - 1, B.size - 1
    nu, n1 = na + 1, nb + 1
    cfg = GPCConfig(n1=n1, n2=nu + n1 - 1 + extra, nu=nu)
    law = _design(A, B, cfg).law
    phi = analysis.characteristic_polynomial(law, A, B)
    norm = np.sum(np.abs(law.T)) * np.sum(np.abs(mul(A, DELTA)))
    norm += np.sum(np.abs(B)) * np.sum(np.abs(law.S))
    np.testing.assert_allclose(phi[1:], 0.0, atol=1e-7 * float(norm))
    assert analysis.closed_loop(law, A, B).max_abs_pole < 0.05


@given(stable_monic(1, 3), numerator(), stable_monic(1, 2), st.integers(0, 2), st.integers(1, 5))
def test_exact_model_following_contains_the_roots_of_p(
    A: Poly, B: Poly, P: Poly, d: int, extra: int
) -> None:
    # NU = N2 - d, λ = 0, N1 = 1 gives exact model-following (section 2.5.2): Φ has the roots of
    # P (and cancels the process zeros). Checked as |Φ(z_P)| relative to Σ|φ_i| < 1e-7.
    B_d = shift(B, d)
    n2 = d + extra
    cfg = GPCConfig(n1=1, n2=n2, nu=n2 - d, P=P)
    law: RSTLaw = _design(A, B_d, cfg).law
    phi = analysis.characteristic_polynomial(law, A, B_d)
    for z in np.roots(P):
        value = abs(np.polyval(phi, z))  # ascending q^-1 array = descending z array
        assert value <= 1e-7 * float(np.sum(np.abs(phi))), (z, value)


@settings(max_examples=200, deadline=None)
@given(
    a=st.lists(st.floats(-1.5, 1.5), min_size=0, max_size=3),
    b=st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=4),
)
def test_minimum_horizon_is_the_first_n2_whose_step_response_sum_has_the_gain_sign(
    a: list[float], b: list[float]
) -> None:
    # The reference: g̃ of the Diophantine recursion (2.1.6, P = C = 1) for all 60 horizons,
    # then the first N2 meeting (4.2.6); minimum_horizon runs the step response and stops early.
    A, B = np.array([1.0, *a]), np.array(b)
    n_max = 60
    expected = None
    a1, b1 = float(A.sum()), float(B.sum())
    if abs(a1) >= 1e-12 and abs(b1) >= 1e-15:
        delta_a = np.convolve(A, [1.0, -1.0]).tolist()
        g, _, _ = gpc_module._diophantine(delta_a, B.tolist(), [1.0], [1.0], n2=n_max)
        partial = np.cumsum(g)
        hits = np.flatnonzero(partial * np.sign(b1 / a1) > 0)
        expected = int(hits[0]) + 1 if hits.size else None
    assert minimum_horizon(A, B, n_max=n_max) == expected

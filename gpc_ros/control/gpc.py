"""Generalized Predictive Control (Clarke et al. 1987; thesis chapters 2 and 4).

The design maps a CARIMA model ``A y(t) = B u(t-1) + D v(t-1) + C ξ(t)/Δ`` and the tuning
(N1, N2, NU, λ, P = P_n/P_d, C_c, F_sp) to the linear law ``T Δu = R w - S y - V Δv``
(2.3.14) run by :class:`gpc_ros.control.control_law.IncrementalController`.

One Diophantine recursion gives everything. With ``N = C P_n`` and ``Ā' = A Δ P_d``:

- ``C P_n = E_j A Δ P_d + q^-j F_j`` (2.2.16, with P = P_n/P_d as in 2.2.4);
  ``F_0 = N``, ``e_j = f_{j,0}``, ``F_{j+1} = q (F_j - e_j Ā')`` (2.1.6, 2.2.27);
- ``G_j = E_j B = G̃_j C + q^-j Ḡ_j`` (2.2.20): ``g̃_j = ḡ_{j,0} + e_j b_0`` and
  ``Ḡ_{j+1} = q (Ḡ_j + e_j B - g̃_j C)``; the g̃ are the first coefficients of
  ``P B/(A Δ)``, independent of C (2.2.28-2.2.32);
- ``h`` = first row of ``(G_rᵀ G_r + λ I)^-1 G_rᵀ`` (2.1.21);
- ``T = P_d (C + q^-1 Σ h_j Ḡ_j)``, ``R = P_d C Σ h_j``, ``S = Σ h_j F_j`` (2.3.14).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from gpc_ros.control.constrained_gpc import (
    GPCConstraints,
)
from gpc_ros.control.control_law import (
    ActuatorLimits,
    DesignError,
    RSTLaw,
    validate_prefilter,
)
from gpc_ros.core.lazy import lazy_module
from gpc_ros.core.poly import (
    DELTA,
    Poly,
    as_poly,
    at_one,
    format_poly,
    is_stable,
    max_abs_root,
    mul,
    require_monic_stable,
)

_lapack = lazy_module('scipy.linalg.lapack', globals(), '_lapack')  # 0.2-0.5 s: at first use

Configuration = Literal['oh', 'lw', 'dmf']

_COND_LIMIT = 1e12


def _one() -> Poly:
    return np.array([1.0])


@dataclass(frozen=True)
class GPCConfig:
    """Tuning of GPC; validated on construction, retuned with :func:`dataclasses.replace`.

    Attributes
    ----------
    n1, n2
        Minimum and maximum output horizons, ``1 <= N1 <= N2`` (2.1.11).
    nu
        Control horizon, ``1 <= NU <= N2`` (2.1.19).
    lam
        Constant control weighting λ >= 0, used when ``lam_rel`` is None.
    lam_rel
        If set, λ = λ_rel B̂(1)^2 (4.3.9): gain-invariant Lambda Weighting.
    P, P_d
        Output weighting ``P = P_n/P_d`` (2.2.1-2.2.6). P_n must be monic or already
        normalised to P(1) = 1; it is scaled so that P(1) = 1 (4.4.4). P_d is monic.
    C_c
        Controller design polynomial (monic, stable), usually ``(1 - c1 q^-1)^na`` (4.5).
    fsp_num, fsp_den
        Setpoint prefilter ``F_sp = fsp_num/fsp_den`` with F_sp(1) = 1 (2.1.10, 4.6).
    D
        Measured-disturbance model ``D v(t-1)`` for feedforward (2.2.11-2.2.13), or None.
    limits
        Actuator limits (saturation, rate), applied by clipping after the law.
    sample_time_s
        Sample time, used only for PID equivalents and reference models.
    constraints
        Limits the law plans with (constrained GPC, a QP each sample; see
        :mod:`gpc_ros.control.constrained_gpc`). All unset (the default): the unconstrained law.
    """

    n1: int = 1
    n2: int = 10
    nu: int = 1
    lam: float = 0.0
    lam_rel: float | None = None
    P: Poly = field(default_factory=_one)
    P_d: Poly = field(default_factory=_one)
    C_c: Poly = field(default_factory=_one)
    fsp_num: Poly = field(default_factory=_one)
    fsp_den: Poly = field(default_factory=_one)
    D: Poly | None = None
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)
    sample_time_s: float = 1.0
    constraints: GPCConstraints = field(default_factory=GPCConstraints)

    def __post_init__(self) -> None:
        for name in ('n1', 'n2', 'nu'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                msg = f'{name}: must be an integer, got {value!r}'
                raise ValueError(msg)
        if self.n1 < 1:
            msg = f'n1: the minimum output horizon N1 must be >= 1, got {self.n1}'
            raise ValueError(msg)
        if self.n2 < self.n1:
            msg = f'n2: N2 must be >= N1 = {self.n1}, got {self.n2}'
            raise ValueError(msg)
        if not 1 <= self.nu <= self.n2:
            msg = f'nu: the control horizon NU must be in [1, N2 = {self.n2}], got {self.nu}'
            raise ValueError(msg)
        if self.n2 > 500:
            msg = f'n2: at most 500, got {self.n2}'
            raise ValueError(msg)
        if not (math.isfinite(self.lam) and self.lam >= 0):
            msg = f'lam: λ must be a finite number >= 0, got {self.lam!r}'
            raise ValueError(msg)
        if self.lam_rel is not None and not (math.isfinite(self.lam_rel) and self.lam_rel >= 0):
            msg = f'lam_rel: λ_rel must be a finite number >= 0, got {self.lam_rel!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.sample_time_s) and self.sample_time_s > 0):
            msg = f'sample_time_s: must be a positive finite number, got {self.sample_time_s!r}'
            raise ValueError(msg)
        for name in ('P', 'P_d', 'C_c', 'fsp_num', 'fsp_den'):
            object.__setattr__(self, name, as_poly(getattr(self, name), name=name))
        if self.D is not None:
            object.__setattr__(self, 'D', as_poly(self.D, name='D'))
        require_monic_stable(self.C_c, name='C_c')
        require_monic_stable(self.P_d, name='P_d')
        p_at_one = at_one(self.P)
        if not (abs(self.P[0] - 1.0) <= 1e-12 or abs(p_at_one - 1.0) <= 1e-9):
            msg = (
                f'P: must be monic (it is then normalised to P(1) = 1) or have P(1) = 1, '
                f'got {format_poly(self.P)}'
            )
            raise ValueError(msg)
        if self.P.size > 1 and not is_stable(self.P):
            msg = (
                f'P: roots must lie inside the unit circle, got {format_poly(self.P)} '
                f'with max |root| = {max_abs_root(self.P):.4g}'
            )
            raise ValueError(msg)
        if abs(p_at_one) < 1e-12:
            msg = f'P: P(1) must not be 0, got {format_poly(self.P)}'
            raise ValueError(msg)
        validate_prefilter(self.fsp_num, self.fsp_den)

    @property
    def P_normalised(self) -> Poly:
        """``P_n`` scaled so that ``P(1) = P_n(1)/P_d(1) = 1``."""
        return self.P * (at_one(self.P_d) / at_one(self.P))


@dataclass(frozen=True)
class GPCDesign:
    """The result of one design: the law plus what the user is told about it.

    Attributes
    ----------
    T, R, S, V
        Coefficients of the law ``T Δu = R w - S y - V Δv`` (2.3.14); :attr:`law` wraps them.
    h
        First row of ``(G_rᵀG_r + λI)^-1 G_rᵀ`` for j = N1..N2 (2.3.3).
    g
        ``g̃_0 .. g̃_{N2-1}``: first coefficients of ``P B/(AΔ)`` (step response when P = 1).
    lam
        The λ used (constant or λ_rel B̂(1)^2).
    lam_start
        The starting-value guide ``trace(G_rᵀG_r)/NU`` (4.3.10, reconstruction m = 1).
    condition
        Estimate of the condition number of ``G_rᵀG_r + λI``: the squared ratio of the
        largest to the smallest Cholesky pivot (a lower bound of the 2-norm condition number,
        exact for diagonal matrices; 1 for NU = 1). :func:`exact_condition` gives the SVD value.
    """

    T: tuple[float, ...]
    R: tuple[float, ...]
    S: tuple[float, ...]
    V: tuple[float, ...]
    h: tuple[float, ...]
    g: tuple[float, ...]
    lam: float
    lam_start: float
    condition: float

    @property
    def law(self) -> RSTLaw:
        return RSTLaw(
            T=np.array(self.T), R=np.array(self.R), S=np.array(self.S), V=np.array(self.V)
        )


@dataclass(frozen=True, slots=True)
class _Plan:
    """The parts of the design that depend on the tuning only, as Python lists."""

    c: list[float]  # C_c
    n_poly: list[float]  # N = C_c P_n
    pd_delta: list[float]  # Δ P_d
    pd: list[float]  # P_d
    d: list[float] | None  # D


def _plan(config: GPCConfig) -> _Plan:
    return _Plan(
        c=config.C_c.tolist(),
        n_poly=mul(config.C_c, config.P_normalised).tolist(),
        pd_delta=mul(DELTA, config.P_d).tolist(),
        pd=config.P_d.tolist(),
        d=None if config.D is None else config.D.tolist(),
    )


def _conv(a: list[float], b: list[float]) -> list[float]:
    """Polynomial product on Python lists (faster than np.convolve for a few terms)."""
    out = [0.0] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        if ai != 0.0:
            for j, bj in enumerate(b):
                out[i + j] += ai * bj
    return out


def _diophantine(
    a_bar: list[float], b: list[float], c: list[float], n_poly: list[float], *, n2: int
) -> tuple[list[float], list[list[float]], list[list[float]]]:
    """Run the recursion of the module docstring for j = 0..N2-1.

    ``a_bar`` is ``Ā' = A Δ P_d``, ``n_poly`` is ``N = C P_n``, ``b`` the numerator (B, or D
    for feedforward). Returns ``g̃_0..g̃_{N2-1}``, ``F_1..F_N2`` and ``Ḡ_1..Ḡ_N2``.
    """
    lf = max(len(a_bar), len(n_poly))
    a_bar = a_bar + [0.0] * (lf - len(a_bar))
    f = n_poly + [0.0] * (lf - len(n_poly))  # F_0 = N (E_0 = 0)
    lg = max(len(b), len(c))
    b = b + [0.0] * (lg - len(b))
    c = c + [0.0] * (lg - len(c))
    gbar = [0.0] * lg  # Ḡ_0 = 0, with one trailing slot
    g_tilde: list[float] = []
    F_list: list[list[float]] = []
    Gbar_list: list[list[float]] = []
    rf, rg = range(lf - 1), range(lg - 1)
    b0 = b[0]
    for _ in range(n2):
        e = f[0]  # e_j = f_{j,0}                                               (2.1.6a)
        f = [f[i + 1] - e * a_bar[i + 1] for i in rf]  # F_{j+1} = q(F_j - e_j Ā')  (2.1.6b)
        f.append(0.0)
        g = gbar[0] + e * b0  # g̃_j = ḡ_{j,0} + e_j b_0 (C monic)                  (2.2.20)
        gbar = [gbar[i + 1] + e * b[i + 1] - g * c[i + 1] for i in rg]
        gbar.append(0.0)  # Ḡ_{j+1} = q(Ḡ_j + e_j B - g̃_j C)                      (2.2.20)
        g_tilde.append(g)
        F_list.append(f)
        Gbar_list.append(gbar)
    return g_tilde, F_list, Gbar_list


def _singular(n1: int, n2: int, nu: int, lam: float, why: str) -> DesignError:
    return DesignError(
        f'G_rᵀG_r + λI is singular ({why}): the predicted outputs hardly depend on the moves; '
        f'with dead time choose N1 beyond it, NU <= N2 - d, or λ > 0 '
        f'(N1={n1}, N2={n2}, NU={nu}, λ={lam})'
    )


_Factor = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]] | None
"""``(G_rᵀ, L, M)``, ``M = L Lᵀ = G_rᵀG_r + λI`` (NU > 1), kept for the constrained law."""


def _solve_h(
    g: list[float], n1: int, n2: int, nu: int, lam: float
) -> tuple[list[float], float, _Factor]:
    """First row of ``(G_rᵀG_r + λI)^-1 G_rᵀ`` (2.1.21), a condition estimate, the factor."""
    if nu == 1:
        # G_r is the column g̃_{j-1}, j = N1..N2: a scalar division (thesis after 2.1.21).
        col = g[n1 - 1 : n2]
        m = sum(x * x for x in col) + lam
        if not m > 1e-300:
            raise _singular(n1, n2, nu, lam, 'zero')
        return [x / m for x in col], 1.0, None
    # G_rᵀ (2.1.20): row k holds g̃_{j-1-k} for j = N1..N2, zero below index 0.
    rows = n2 - n1 + 1
    Gr_t = np.zeros((nu, rows))
    g_arr = np.asarray(g)
    for k in range(nu):
        first = max(0, k + 1 - n1)  # the first j whose index j-1-k is >= 0
        if first < rows:
            Gr_t[k, first:] = g_arr[n1 - 1 - k + first : n2 - k]
    M = Gr_t @ Gr_t.T  # G_rᵀG_r + λI
    M.flat[:: nu + 1] += lam
    # Cholesky M = L Lᵀ (LAPACK potrf); M is positive definite unless the moves do not act.
    L, info = _lapack.dpotrf(M, lower=1)
    if info != 0:
        raise _singular(n1, n2, nu, lam, 'not positive definite')
    pivots = np.abs(np.diag(L))
    cond = float((pivots.max() / pivots.min()) ** 2)
    if not cond < _COND_LIMIT:
        raise _singular(n1, n2, nu, lam, f'condition estimate {cond:.3g}')
    # x = M^-1 e_0 (M symmetric: x is the first row of M^-1), by potrs on the factor.
    e0 = np.zeros(nu)
    e0[0] = 1.0
    x, info = _lapack.dpotrs(L, e0, lower=1)
    h: list[float] = (x @ Gr_t).tolist()  # h = xᵀ G_rᵀ
    return h, cond, (Gr_t, L, M)


def exact_condition(design: GPCDesign, config: GPCConfig) -> float:
    """The 2-norm condition number of ``G_rᵀG_r + λI`` by SVD (diagnostics, not the hot path)."""
    g = np.asarray(design.g)
    rows = config.n2 - config.n1 + 1
    G_r = np.zeros((rows, config.nu))
    for r, j in enumerate(range(config.n1, config.n2 + 1)):
        for k in range(config.nu):
            if j - 1 - k >= 0:
                G_r[r, k] = g[j - 1 - k]
    return float(np.linalg.cond(G_r.T @ G_r + design.lam * np.eye(config.nu)))


def minimum_horizon(A: Poly, B: Poly, *, n_max: int = 200) -> int | None:
    """N_min of (4.2.6): the smallest N2 with ``sign(Σ_{j=1..N2} g_{j-1}) = sign(K_p)``.

    ``g_j`` is the step response of ``B/A`` (the g̃ of 2.1.6 with P = C = 1), run sample by
    sample and stopped at the first N2 that meets the condition (the controller reports N_min
    every sample). None when the model has no finite non-zero gain or the condition is not met
    up to ``n_max``.
    """
    a1, b1 = at_one(A), at_one(B)
    if abs(a1) < 1e-12 or abs(b1) < 1e-15:
        return None
    sign_kp = math.copysign(1.0, b1 / a1)
    a = [float(v) for v in A[1:]]
    b = [float(v) for v in B]
    past = [0.0] * len(a)  # impulse responses h_{k-1}, h_{k-2}, ... of B/A
    step = total = 0.0
    for n in range(1, n_max + 1):
        k = n - 1
        h = (b[k] if k < len(b) else 0.0) - sum(ai * hi for ai, hi in zip(a, past, strict=True))
        if past:
            past = [h, *past[:-1]]
        step += h  # g_k = Σ_{i<=k} h_i
        total += step
        if total * sign_kp > 0:
            return n
    return None


def design_gpc(A: Poly, B: Poly, config: GPCConfig) -> GPCDesign:
    """Design the GPC law for the model ``A y(t) = B u(t-1) (+ D v(t-1)) + C_c ξ/Δ``.

    Raises
    ------
    DesignError
        When the law is undefined for this model: non-finite or non-monic A,
        ``B = 0``, or ``G_rᵀG_r + λI`` singular.
    """
    return _design(_as_list(A, 'A'), _as_list(B, 'B'), config, _plan(config))


def _as_list(p: Poly | list[float], name: str) -> list[float]:
    values = p.tolist() if isinstance(p, np.ndarray) else [float(x) for x in p]
    if not values or not math.isfinite(math.fsum(abs(v) for v in values)):
        msg = f'{name}: the model coefficients must be finite and non-empty, got {values!r}'
        raise DesignError(msg)
    return values


@dataclass(frozen=True, slots=True)
class _Parts:
    """What the recursion gave besides the law: the predictions the constrained law needs."""

    g: list[float]
    F_list: list[list[float]]
    Gbar_list: list[list[float]]
    d_tilde: list[float] | None
    Dbar_list: list[list[float]] | None
    factor: _Factor


def _design(a: list[float], b: list[float], cfg: GPCConfig, plan: _Plan) -> GPCDesign:
    return _design_parts(a, b, cfg, plan)[0]


def _design_parts(
    a: list[float],
    b: list[float],
    cfg: GPCConfig,
    plan: _Plan,
    *,
    sums: Callable[[_Parts, float], list[float]] | None = None,
) -> tuple[GPCDesign, _Parts]:
    """The law and the predictions it came from.

    ``sums(parts, λ)``, when given, returns the row ``Σ_j h_j [F_j | Ḡ_j (| d̃_{j-1} | D̄_j)]``
    (j = N1..N2) the law's S, T and V are made of (2.3.14); the constrained controller takes
    it from the planner it builds from the same predictions (the first row of K M). Without
    it the sums are formed here.
    """
    if abs(a[0] - 1.0) > 1e-12:
        msg = f'A: the model denominator must be monic, got {format_poly(np.array(a))}'
        raise DesignError(msg)
    b1 = sum(b)
    if not any(b):
        msg = 'B: the model has no input effect (B = 0); the control law is undefined'
        raise DesignError(msg)
    lam = cfg.lam if cfg.lam_rel is None else cfg.lam_rel * b1 * b1  # λ = λ_rel B̂(1)^2 (4.3.9)
    a_bar = _conv(a, plan.pd_delta)  # Ā' = A Δ P_d
    g, F_list, Gbar_list = _diophantine(a_bar, b, plan.c, plan.n_poly, n2=cfg.n2)
    h, cond, factor = _solve_h(g, cfg.n1, cfg.n2, cfg.nu, lam)
    n1 = cfg.n1
    d_tilde: list[float] | None = None
    Dbar_list: list[list[float]] | None = None
    if plan.d is not None:
        # Feedforward (2.2.12-2.2.13): the same split with D in place of B; future Δv = 0,
        # so f(t+j) gains d̃_{j-1} Δv(t) + D̄_j Δv^f(t-1).
        d_tilde, _, Dbar_list = _diophantine(a_bar, plan.d, plan.c, plan.n_poly, n2=cfg.n2)
    parts = _Parts(g, F_list, Gbar_list, d_tilde, Dbar_list, factor)
    n_f, n_g = len(F_list[0]), len(Gbar_list[0])
    if sums is not None:
        row = sums(parts, lam)
        S, Gsum = row[: n_f - 1], row[n_f : n_f + n_g - 1]
    else:
        # S = Σ h_j F_j and Σ h_j Ḡ_j over j = N1..N2 (2.3.14)
        S = [
            sum(hj * F[i] for hj, F in zip(h, F_list[n1 - 1 :], strict=True))
            for i in range(n_f - 1)
        ]
        Gsum = [
            sum(hj * G[i] for hj, G in zip(h, Gbar_list[n1 - 1 :], strict=True))
            for i in range(n_g - 1)
        ]
    h_sum = sum(h)
    T = _conv(plan.pd, _add_shifted_list(plan.c, Gsum))  # T = P_d (C + q^-1 Σ h_j Ḡ_j)
    R = [h_sum * x for x in _conv(plan.c, plan.pd)]  # R = P_d C Σ h_j
    V = [0.0]
    if plan.d is not None and d_tilde is not None and Dbar_list is not None:
        if sums is not None:
            n_d = len(Dbar_list[0])
            dsum, Dsum = row[n_f + n_g], row[n_f + n_g + 1 : n_f + n_g + n_d]
        else:
            dsum = sum(hj * d_tilde[j - 1] for hj, j in zip(h, range(n1, cfg.n2 + 1), strict=True))
            Dsum = [
                sum(hj * D[i] for hj, D in zip(h, Dbar_list[n1 - 1 :], strict=True))
                for i in range(len(Dbar_list[0]) - 1)
            ]
        V = _conv(plan.pd, _add_shifted_list([dsum * x for x in plan.c], Dsum))
    design = GPCDesign(
        T=tuple(T),
        R=tuple(R),
        S=tuple(S),
        V=tuple(V),
        h=tuple(h),
        g=tuple(g),
        lam=lam,
        lam_start=_trace_gr(g, n1, cfg.n2, cfg.nu) / cfg.nu,
        condition=cond,
    )
    return design, parts


def _add_shifted_list(head: list[float], tail: list[float]) -> list[float]:
    """``head + q^-1 tail`` on lists."""
    out = head + [0.0] * max(0, len(tail) + 1 - len(head))
    for i, x in enumerate(tail):
        out[i + 1] += x
    return out


def _trace_gr(g: list[float], n1: int, n2: int, nu: int) -> float:
    """``trace(G_rᵀG_r)``: column k sums g̃_{j-1-k}^2 over j = N1..N2 (prefix sums)."""
    prefix = [0.0]
    for x in g[:n2]:
        prefix.append(prefix[-1] + x * x)
    return sum(prefix[n2 - k] - prefix[max(n1 - 1 - k, 0)] for k in range(nu))


__all__ = [
    'Configuration',
    'GPCConfig',
    'GPCDesign',
    'design_gpc',
    'exact_condition',
    'minimum_horizon',
]

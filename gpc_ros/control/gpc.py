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
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from gpc_ros.control.constrained_gpc import (
    ConstrainedPlanner,
    GPCConstraints,
    PlanResult,
    SignalFilters,
    predictions,
)
from gpc_ros.control.control_law import (
    HISTORY,
    ActuatorLimits,
    DesignError,
    IncrementalController,
    LawController,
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
    trim,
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
    a: list[float], b: list[float], cfg: GPCConfig, plan: _Plan
) -> tuple[GPCDesign, _Parts]:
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
    # S = Σ h_j F_j and Σ h_j Ḡ_j over j = N1..N2 (2.3.14)
    S = [
        sum(hj * F[i] for hj, F in zip(h, F_list[n1 - 1 :], strict=True))
        for i in range(len(F_list[0]) - 1)
    ]
    Gsum = [
        sum(hj * G[i] for hj, G in zip(h, Gbar_list[n1 - 1 :], strict=True))
        for i in range(len(Gbar_list[0]) - 1)
    ]
    h_sum = sum(h)
    T = _conv(plan.pd, _add_shifted_list(plan.c, Gsum))  # T = P_d (C + q^-1 Σ h_j Ḡ_j)
    R = [h_sum * x for x in _conv(plan.c, plan.pd)]  # R = P_d C Σ h_j
    V = [0.0]
    d_tilde: list[float] | None = None
    Dbar_list: list[list[float]] | None = None
    if plan.d is not None:
        # Feedforward (2.2.12-2.2.13): the same split with D in place of B; future Δv = 0,
        # so f(t+j) gains d̃_{j-1} Δv(t) + D̄_j Δv^f(t-1).
        d_tilde, _, Dbar_list = _diophantine(a_bar, plan.d, plan.c, plan.n_poly, n2=cfg.n2)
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
    return design, _Parts(g, F_list, Gbar_list, d_tilde, Dbar_list, factor)


def constrained_planner(A: Poly, B: Poly, config: GPCConfig) -> ConstrainedPlanner:
    """The QP of the constrained law for a model and tuning (what the controller builds)."""
    a, b = _as_list(A, 'A'), _as_list(B, 'B')
    design, parts = _design_parts(a, b, config, _plan(config))
    return _planner((a, b), parts, design.lam, config)


def _weighted(cfg: GPCConfig) -> bool:
    """P != 1: ψ = P y is not y, the output limits need their own predictions."""
    return not (np.array_equal(cfg.P_normalised, [1.0]) and np.array_equal(cfg.P_d, [1.0]))


def _planner(
    model: tuple[list[float], list[float]], parts: _Parts, lam: float, cfg: GPCConfig
) -> ConstrainedPlanner:
    n1, n2, nu = cfg.n1, cfg.n2, cfg.nu
    G_r = None if parts.factor is None else parts.factor[0].T
    cost = predictions(
        parts.g,
        parts.F_list,
        parts.Gbar_list,
        d_tilde=parts.d_tilde,
        Dbar_list=parts.Dbar_list,
        G=G_r,
        n1=n1,
        n2=n2,
        nu=nu,
    )
    output = cost
    if cfg.constraints.has_output and _weighted(cfg):
        # ŷ of y itself: the same recursion with P_n = P_d = 1 (N = C, Ā' = A Δ).
        a, b = model
        c = cfg.C_c.tolist()
        a_delta = _conv(a, [1.0, -1.0])
        g, F_list, Gbar_list = _diophantine(a_delta, b, c, c, n2=cfg.n2)
        d_tilde = Dbar_list = None
        if cfg.D is not None:
            d_tilde, _, Dbar_list = _diophantine(a_delta, cfg.D.tolist(), c, c, n2=cfg.n2)
        output = predictions(
            g, F_list, Gbar_list, d_tilde=d_tilde, Dbar_list=Dbar_list, n1=n1, n2=n2, nu=nu
        )
    chol, hessian = (None, None) if parts.factor is None else parts.factor[1:]
    return ConstrainedPlanner(
        cost, output, lam=lam, constraints=cfg.constraints, cholesky=chol, hessian=hessian
    )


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


# ------------------------------------------------------------------------------------------
# Configurations (table in 4.8) and reference models (4.4.1).


def preset(
    configuration: Configuration,
    *,
    na: int,
    nb: int,
    dead_time: int = 0,
    n2: int | None = None,
    lam_rel: float | None = None,
    P: Poly | None = None,
    **overrides: object,
) -> GPCConfig:
    """The three tuning configurations of the thesis (4.2.1a, 4.3.1a, 4.4.1a; table 4.8).

    Parameters
    ----------
    configuration
        ``'oh'`` Output Horizon: N1 = 1, NU = 1, λ = 0, P = 1, N2 active.
        ``'lw'`` Lambda Weighting: N1 = nb + 1, NU = na + 1, N2 >= NU + N1 - 1, P = 1,
        λ = λ_rel B̂(1)^2 active.
        ``'dmf'`` Detuned Model-Following: N1 = 1, NU = na + 1, N2 > d + NU, λ = 0, P active.
    na, nb
        Model orders (nb counts B's coefficients beyond b0, dead time included, as in the
        thesis: "nb includes the delay").
    dead_time
        Physical dead time d in samples (DMF needs N2 > d + NU).
    n2
        Maximum horizon; defaults to 10 (Clarke's default) or the smallest valid value.
    overrides
        Any further :class:`GPCConfig` field (C_c, limits, ...).
    """
    for name, value in (('na', na), ('nb', nb), ('dead_time', dead_time)):
        if value < 0:
            msg = f'{name}: must be >= 0, got {value}'
            raise ValueError(msg)
    kwargs: dict[str, object] = dict(overrides)
    if configuration == 'oh':
        kwargs.update(n1=1, nu=1, lam=0.0, lam_rel=None, P=np.array([1.0]), n2=n2 or 10)
    elif configuration == 'lw':
        nu, n1 = na + 1, nb + 1
        kwargs.update(n1=n1, nu=nu, P=np.array([1.0]), n2=max(n2 or 10, nu + n1 - 1))
        kwargs['lam_rel'] = 1.0 if lam_rel is None else lam_rel
    elif configuration == 'dmf':
        nu = na + 1
        kwargs.update(n1=1, nu=nu, lam=0.0, lam_rel=None, n2=max(n2 or 10, dead_time + nu + 1))
        kwargs['P'] = np.array([1.0]) if P is None else P
    else:
        msg = f"configuration: must be 'oh', 'lw' or 'dmf', got {configuration!r}"
        raise ValueError(msg)
    if configuration != 'dmf' and P is not None:
        msg = f'P: only the DMF configuration has P active, got P for {configuration!r}'
        raise ValueError(msg)
    return GPCConfig(**kwargs)  # type: ignore[arg-type]


def first_order_reference(tau_cl_s: float, sample_time_s: float) -> Poly:
    """``P = 1 - p1 q^-1`` with ``p1 = exp(-T_s/τ_CL)`` (4.4.2-4.4.4; GPC scales to P(1) = 1)."""
    if not (math.isfinite(tau_cl_s) and tau_cl_s > 0):
        msg = f'tau_cl_s: must be a positive finite number, got {tau_cl_s!r}'
        raise ValueError(msg)
    return np.array([1.0, -math.exp(-sample_time_s / tau_cl_s)])


def second_order_reference(tau_s: float, zeta: float, sample_time_s: float) -> Poly:
    """All-pole ``P = 1 + p1 q^-1 + p2 q^-2`` of ``1/(τ²s² + 2ζτs + 1)`` (4.4.5-4.4.7).

    ``p1 = -2 e^{-ζT/τ} cos(T/τ sqrt(1-ζ²))``, ``p2 = e^{-2ζT/τ}`` (4.4.6); for ζ > 1 the
    cosine becomes a hyperbolic cosine.
    """
    if not (math.isfinite(tau_s) and tau_s > 0):
        msg = f'tau_s: must be a positive finite number, got {tau_s!r}'
        raise ValueError(msg)
    if not (math.isfinite(zeta) and zeta > 0):
        msg = f'zeta: the damping ratio must be a positive finite number, got {zeta!r}'
        raise ValueError(msg)
    x = sample_time_s / tau_s
    decay = math.exp(-zeta * x)
    if zeta < 1:
        osc = math.cos(x * math.sqrt(1 - zeta * zeta))
    else:
        osc = math.cosh(x * math.sqrt(zeta * zeta - 1))
    return np.array([1.0, -2.0 * decay * osc, decay * decay])


def zeta_from_overshoot(overshoot: float) -> float:
    """Damping ratio for a fractional overshoot (4.4.9 with the square root restored)."""
    if not (math.isfinite(overshoot) and 0 < overshoot < 1):
        msg = f'overshoot: must be a fraction in (0, 1), got {overshoot!r}'
        raise ValueError(msg)
    log_ov = math.log(overshoot)
    return math.sqrt(log_ov * log_ov / (math.pi * math.pi + log_ov * log_ov))


def overshoot_from_zeta(zeta: float) -> float:
    """``o_v = exp(-πζ/sqrt(1 - ζ²))`` (4.4.8); 0 for ζ >= 1."""
    if zeta >= 1:
        return 0.0
    return math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))


# ------------------------------------------------------------------------------------------
# PID equivalents (2.4.10, 2.4.12).


@dataclass(frozen=True, slots=True)
class PIDGains:
    """Velocity-form PID constants: gain, integral time and derivative time (seconds)."""

    K_c: float
    tau_i_s: float
    tau_d_s: float


def pid_equivalent(law: RSTLaw, sample_time_s: float) -> PIDGains | None:
    """The PID/PI constants of a law with ``T = 1`` and ``deg S <= 2`` (2.4.10, 2.4.12).

    GPC has this "I on SP" structure when na <= 2, nb = 0 and C = 1. Returns None when the
    law has another structure.
    """
    T, S = trim(law.T, atol=1e-14), trim(law.S, atol=1e-14)
    if T.size != 1 or S.size > 3 or abs(T[0] - 1.0) > 1e-12:
        return None
    s = np.concatenate([S, np.zeros(3 - S.size)])
    s0, s1, s2 = (float(x) for x in s)
    k_c = -(s1 + 2 * s2)  # (2.4.10)
    total = s0 + s1 + s2
    if k_c == 0 or total == 0:
        return None
    return PIDGains(
        K_c=k_c,
        tau_i_s=-sample_time_s * (s1 + 2 * s2) / total,
        tau_d_s=-s2 * sample_time_s / (s1 + 2 * s2),
    )


# ------------------------------------------------------------------------------------------
# The controller object of the stepping contract.


@dataclass(frozen=True, slots=True)
class GPCDiagnostics:
    """What the controller reports about its current design."""

    lam: float
    lam_start: float
    n_min: int | None
    condition: float
    design_error: str
    T: tuple[float, ...]
    R: tuple[float, ...]
    S: tuple[float, ...]
    constraints_active: int = 0
    """Limits met with equality by the last sample's plan (0 without constraints)."""
    qp_status: str = ''
    """The last sample's constrained-law status ('' without constraints; 'fallback' when the
    QP failed and the clipped unconstrained move was used, see ``qp_detail``)."""
    qp_detail: str = ''
    qp_fallbacks: int = 0
    """Samples since start that fell back to the clipped unconstrained move."""


class GPCController(LawController):
    """Self-tuning GPC: ``set_model`` redesigns, ``step`` runs the law (contract in contracts).

    With ``config.constraints`` set, the move of each sample is planned under those limits
    (:mod:`gpc_ros.control.constrained_gpc`) inside the same runtime: the runtime's prefilter,
    actuator clipping and anti-windup by the applied increment act on the planned move.
    """

    def __init__(self, config: GPCConfig, *, u0: float = 0.0) -> None:
        self._config = config
        self._runtime = IncrementalController(
            None,
            limits=config.limits,
            prefilter=(config.fsp_num, config.fsp_den),
            u0=u0,
        )
        self._model: tuple[list[float], list[float]] | None = None
        self._plan = _plan(config)
        self._design: GPCDesign | None = None
        self._parts: _Parts | None = None
        self._design_error = ''
        self._n_min: int | None = None
        self._filters: SignalFilters | None = None
        self._planner: ConstrainedPlanner | None = None
        self._future: npt.NDArray[np.float64] | None = None
        self._last_plan: PlanResult | None = None
        self._fallbacks = 0
        self._set_constrained(config)

    # -- contract -------------------------------------------------------------------------
    @property
    def config(self) -> GPCConfig:
        return self._config

    @property
    def design(self) -> GPCDesign | None:
        return self._design

    @property
    def constraints_active(self) -> int | None:
        """Limits the last sample's plan met with equality; None without ``constraints``."""
        if self._filters is None:
            return None
        return 0 if self._last_plan is None else self._last_plan.active

    @property
    def last_plan(self) -> PlanResult | None:
        """The constrained law's result of the last automatic sample (None without limits)."""
        return self._last_plan

    def set_model(self, A: Poly, B: Poly) -> bool:
        """Redesign for the model; on a :class:`DesignError` keep the last law and report it."""
        try:
            a, b = _as_list(A, 'A'), _as_list(B, 'B')
            design, parts = _design_parts(a, b, self._config, self._plan)
        except DesignError as exc:
            self._design_error = str(exc)
            return False
        self._model = (a, b)
        self._install(design, parts)
        return True

    def _install(self, design: GPCDesign, parts: _Parts) -> None:
        self._design = design
        self._parts = parts
        self._planner = None  # rebuilt at the next sample that plans
        self._design_error = ''
        self._n_min = None
        self._runtime.set_coefficients(design.T, design.R, design.S, design.V)

    def retune(self, config: GPCConfig) -> None:
        """Apply a new tuning from the next sample on, keeping the signal history."""
        plan = _plan(config)
        if self._model is not None:
            self._install(*_design_parts(self._model[0], self._model[1], config, plan))
        old = self._config
        self._config = config
        self._plan = plan
        self._runtime.set_limits(config.limits)
        self._runtime.set_prefilter((config.fsp_num, config.fsp_den))
        filters_change = not (
            np.array_equal(old.C_c, config.C_c) and np.array_equal(old.P_d, config.P_d)
        )
        if filters_change or old.constraints != config.constraints:
            self._set_constrained(config, refilter=filters_change or not old.constraints.active)

    def _set_constrained(self, config: GPCConfig, *, refilter: bool = True) -> None:
        """Install (or remove) the constrained law's planner hook and its signal filters."""
        self._planner = None
        if not config.constraints.active:
            self._filters = None
            self._last_plan = None
            self._runtime.planner = None
            return
        if refilter or self._filters is None:
            filters = SignalFilters(self._plan.c, self._plan.pd, length=HISTORY)
            filters.refilter(*self._runtime.histories())
            self._filters = filters
        self._runtime.planner = self._plan_move

    def reset(self, u: float | None = None, y: float = 0.0) -> None:
        """Start from rest at output ``u`` with measurement ``y`` (see the runtime's reset)."""
        self._runtime.reset(u, y)
        if self._filters is not None:
            self._filters.reset(y)

    def step(
        self,
        w: float,
        y: float,
        *,
        u_applied: float | None = None,
        v: float | None = None,
        w_future: npt.ArrayLike | None = None,
    ) -> float:
        """``u(t)``; ``w_future`` = known setpoints ``w(t+1) .. w(t+N2)`` (2.1.11)."""
        w_eff = None
        future = None
        if w_future is not None and self._design is not None:
            future = self._future_setpoints(w, np.asarray(w_future, dtype=float))
            w_eff = None if future is None else self._effective_setpoint(future)
        filters = self._filters
        if filters is None:
            return self._runtime.step(w, y, u_applied=u_applied, v=v, w_eff=w_eff)
        runtime = self._runtime
        if u_applied is not None:
            runtime.track(u_applied)
        filters.push_du(runtime.last_du)  # Δu(t-1), as applied
        self._future = future
        self._last_plan = None  # stays None when no move is planned (manual, held)
        u = runtime.step(w, y, v=v, w_eff=w_eff)
        filters.push_y(runtime.last_y)
        filters.push_dv(runtime.last_dv)
        return u

    def _plan_move(self, du_law: float) -> float:
        """The runtime's planner hook: the constrained Δu(t) for the law's unconstrained one."""
        filters, parts, design = self._filters, self._parts, self._design
        if filters is None or parts is None or design is None or self._model is None:
            return du_law
        runtime = self._runtime
        planner = self._planner
        if planner is None:
            planner = self._planner = _planner(self._model, parts, design.lam, self._config)
        cfg = self._config
        rows = cfg.n2 - cfg.n1 + 1
        future = self._future
        w = np.full(rows, runtime.w) if future is None else future[cfg.n1 - 1 : cfg.n2]
        state = filters.state(
            runtime.last_y, dv=runtime.last_dv, u_prev=runtime.u, w=w, columns=planner.columns
        )
        result = planner.solve(state, law_move=du_law)  # inside the limits: du_law itself
        self._last_plan = result
        if result.status == 'fallback':
            self._fallbacks += 1
        return result.du

    def _future_setpoints(
        self, w: float, w_future: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64] | None:
        """``w(t+1) .. w(t+N2)``: the known ones, the last repeated (None if not finite)."""
        if not np.all(np.isfinite(w_future)):
            return None
        cfg = self._config
        future = np.full(cfg.n2, w_future[-1] if w_future.size else w)
        future[: min(cfg.n2, w_future.size)] = w_future[: cfg.n2]
        return future

    def _effective_setpoint(self, future: npt.NDArray[np.float64]) -> float | None:
        """``Σ h_j w(t+j)/Σ h_j`` so that ``R w_eff = P_d C Σ_j h_j w(t+j)`` (2.3.3 relaxed)."""
        design = self._design
        if design is None:
            return None
        cfg = self._config
        h_sum = sum(design.h)
        if h_sum == 0.0:
            return None
        return float(np.asarray(design.h) @ future[cfg.n1 - 1 : cfg.n2]) / h_sum

    # -- operator interface ---------------------------------------------------------------

    @property
    def diagnostics(self) -> GPCDiagnostics:
        d = self._design
        plan = self._last_plan
        if d is not None and self._model is not None and self._n_min is None:
            self._n_min = minimum_horizon(np.array(self._model[0]), np.array(self._model[1]))
        return GPCDiagnostics(
            lam=d.lam if d else math.nan,
            lam_start=d.lam_start if d else math.nan,
            n_min=self._n_min,
            condition=d.condition if d else math.nan,
            design_error=self._design_error,
            T=d.T if d else (),
            R=d.R if d else (),
            S=d.S if d else (),
            constraints_active=plan.active if plan else 0,
            qp_status=plan.status if plan else '',
            qp_detail=plan.detail if plan else '',
            qp_fallbacks=self._fallbacks,
        )


__all__ = [
    'Configuration',
    'GPCConfig',
    'GPCController',
    'GPCDesign',
    'GPCDiagnostics',
    'PIDGains',
    'constrained_planner',
    'design_gpc',
    'first_order_reference',
    'minimum_horizon',
    'overshoot_from_zeta',
    'pid_equivalent',
    'preset',
    'second_order_reference',
    'zeta_from_overshoot',
]

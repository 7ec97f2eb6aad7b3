"""Incremental pole placement after Tuffs (1984) (thesis chapter 3, tuning in chapter 6).

The law is ``G Δu(t) = H w(t) - F y(t) - S_ff Δv(t)`` (3.1.1, 3.1.21), that is the
:class:`gpc_ros.control.control_law.RSTLaw` with ``T = G``, ``R = H``, ``S = F``, ``V = S_ff``. For
the
model ``A y(t) = B u(t-1) + D v(t-1) + C ξ(t)/Δ`` (3.1.22):

- ``G A Δ + q^-1 B F = P C`` (3.1.11) places the closed-loop poles at the roots of ``P C``;
  it is solved as the Sylvester system ``S_V x = t`` (3.2.3) with the minimal degrees
  ``ng = nb``, ``nf = max(na, np + nc - nb - 1)`` (3.2.1);
- ``H = P(1) C / B(1)`` (3.1.14) removes ``C`` from the servo response, which becomes
  ``y = P(1) B q^-1 w / (P B(1))`` (3.1.15): unit gain, open-loop zeros kept;
- ``S_ff = D(1) G / B(1)`` (3.1.27) is the steady-state feedforward compensator.

``P`` is **not** normalised: ``P(1) != 1`` is fine, ``H`` supplies the gain (chapter 6). ``C`` is
the design polynomial ``C_c``.

Numerics. ``S_V`` is singular when ``A Δ`` and ``B`` share a factor (for example ``B(1) = 0``),
and ill-conditioned when they nearly do (3.2.1; Fig 8.7). :func:`design_pp` solves the system by
one LU factorisation with partial pivoting (LAPACK ``dgetrf``/``dgetrs``, the factorisation
``numpy.linalg.solve`` uses) and reuses the factors for LAPACK's 1-norm condition estimator
(``dgecon``, Hager/Higham): about 4.5 us for the 9 x 9 system of na = 1, nb = 6, against
14 us for the SVD of ``numpy.linalg.cond`` plus 5.5 us for the solve. Before factorising, the
``B`` columns are scaled so that every column has the 1-norm ``||A Δ||_1``: the condition
number then measures how close ``A Δ`` and ``B`` are to a common factor and does not change
with the process gain (``G`` is gain invariant, ``F`` scales with ``1/K_p``, 6.1.2). The
design raises :class:`DesignError` only when the law is undefined (non-monic or non-finite
``A``, ``B = 0``, ``B(1) = 0``, ``S_V`` numerically singular); :class:`PPController` applies
the condition guard of Tzouanas and Shah (1985): a design whose condition exceeds
``cond_limit`` is not used, the last well-conditioned law is kept and the diagnostics say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from gpc_ros.control.control_law import (
    ActuatorLimits,
    DesignError,
    IncrementalController,
    LawController,
    RSTLaw,
    validate_prefilter,
)
from gpc_ros.control.gpc import PIDGains, pid_equivalent
from gpc_ros.core.lazy import lazy_module
from gpc_ros.core.poly import (
    Poly,
    as_poly,
    at_one,
    format_poly,
    is_stable,
    max_abs_root,
    mul,
    require_monic_stable,
)

lapack = lazy_module('scipy.linalg.lapack', globals(), 'lapack')  # 0.2-0.5 s: at first use

_EPS = float(np.finfo(float).eps)
_SINGULAR = 1.0 / _EPS
"""A condition number this large means ``S_V`` is singular to working precision."""


def _one() -> Poly:
    return np.array([1.0])


@dataclass(frozen=True)
class PPConfig:
    """Tuning of pole placement; validated on construction, retuned with ``replace``.

    Attributes
    ----------
    P
        Desired closed-loop characteristic polynomial, monic and stable, for example
        ``1 - p1 q^-1`` with ``p1 = exp(-T_s/τ_CL)`` (6.2.1). Not normalised: ``H`` gives the
        unit servo gain.
    C_c
        Controller design polynomial (monic, stable), the surrogate noise model of (3.1.9);
        its roots are extra closed-loop poles that act on disturbances only (3.1.15).
    fsp_num, fsp_den
        Setpoint prefilter ``F_sp = fsp_num/fsp_den`` with ``F_sp(1) = 1`` (Table 6.1).
    D
        Measured-disturbance model ``D v(t-1)`` for the feedforward ``S_ff`` (3.1.27), or None.
    limits
        Actuator limits (saturation, rate).
    sample_time_s
        Sample time T_s, used for PID equivalents.
    cond_limit
        Largest acceptable condition number of the (column-scaled) Sylvester matrix; a design
        above it is not applied by :class:`PPController` (Tzouanas and Shah, 1985). The
        default 1e4 means that a relative error of 1e-4 in the estimated model may change the
        controller coefficients by up to 100 %; the near-common-factor estimate of Fig 8.7 has
        about 4e5, well-posed models of chapter 6 below 100. At most 1e15.
    """

    P: Poly = field(default_factory=_one)
    C_c: Poly = field(default_factory=_one)
    fsp_num: Poly = field(default_factory=_one)
    fsp_den: Poly = field(default_factory=_one)
    D: Poly | None = None
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)
    sample_time_s: float = 1.0
    cond_limit: float = 1e4
    _P_bar: Poly = field(init=False, repr=False, compare=False)
    _gains: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ('P', 'C_c', 'fsp_num', 'fsp_den'):
            object.__setattr__(self, name, as_poly(getattr(self, name), name=name))
        if self.D is not None:
            object.__setattr__(self, 'D', as_poly(self.D, name='D'))
        require_monic_stable(self.P, name='P')
        require_monic_stable(self.C_c, name='C_c')
        if not isinstance(self.limits, ActuatorLimits):
            msg = f'limits: must be an ActuatorLimits, got {self.limits!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.sample_time_s) and self.sample_time_s > 0):
            msg = f'sample_time_s: must be a positive finite number, got {self.sample_time_s!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.cond_limit) and 1.0 < self.cond_limit <= 1e15):
            msg = f'cond_limit: must be a number in (1, 1e15], got {self.cond_limit!r}'
            raise ValueError(msg)
        validate_prefilter(self.fsp_num, self.fsp_den)
        P_bar = mul(self.P, self.C_c)  # P̄ = P C (3.2.2)
        P_bar.setflags(write=False)
        object.__setattr__(self, '_P_bar', P_bar)
        d_at_one = 0.0 if self.D is None else at_one(self.D)
        object.__setattr__(self, '_gains', (at_one(self.P), d_at_one))  # P(1), D(1)

    @property
    def P_bar(self) -> Poly:
        """``P̄ = P C_c``, the designed closed-loop characteristic polynomial (3.1.11)."""
        return self._P_bar


@dataclass(frozen=True)
class PPDesign:
    """The result of one design.

    Attributes
    ----------
    G, F
        The minimal-degree solution of ``G A Δ + q^-1 B F = P C`` (3.1.11, 3.2.1).
    H
        ``P(1) C / B(1)`` (3.1.14).
    V
        Feedforward ``S_ff = D(1) G / B(1)`` (3.1.27); ``[0]`` without ``D``.
    condition
        1-norm condition estimate of the column-scaled Sylvester matrix (module docstring);
        a lower bound of the exact 1-norm condition number, usually equal to it.
    well_conditioned
        ``condition <= cond_limit`` of the configuration used.
    characteristic
        ``P C``, the designed closed-loop characteristic polynomial.
    """

    G: Poly
    F: Poly
    H: Poly
    V: Poly
    condition: float
    well_conditioned: bool
    characteristic: Poly

    @property
    def law(self) -> RSTLaw:
        """``G Δu = H w - F y - S_ff Δv`` as ``T = G, R = H, S = F, V = S_ff`` (3.1.21)."""
        return RSTLaw(T=self.G, R=self.H, S=self.F, V=self.V)


@lru_cache(maxsize=64)
def _sylvester_index(n_abar: int, n_b: int, ng: int, nf: int) -> npt.NDArray[np.intp]:
    """Gather indices that build ``S_V`` (3.2.3) from ``v = [0, Ā, s B]`` in one take.

    Column ``i <= ng`` holds ``Ā`` from row ``i``; column ``ng + 1 + i`` holds ``B`` from row
    ``i + 1``; index 0 of ``v`` is the zero everywhere else.
    """
    n = ng + nf + 2
    index = np.zeros((n, n), dtype=np.intp)
    for i in range(ng + 1):
        index[i : i + n_abar, i] = np.arange(1, 1 + n_abar)
    for i in range(nf + 1):
        index[i + 1 : i + 1 + n_b, ng + 1 + i] = np.arange(1 + n_abar, 1 + n_abar + n_b)
    index.setflags(write=False)
    return index


def _model_poly(p: Poly, name: str) -> Poly:
    """A model polynomial as a finite 1-D float array; a :class:`DesignError` otherwise."""
    # Fast path: a finite 1-D float array (an overflow of p @ p just takes the slow path).
    if (
        type(p) is np.ndarray
        and p.dtype == np.float64
        and p.ndim == 1
        and p.size
        and math.isfinite(float(p @ p))
    ):
        return p
    try:
        return as_poly(p, name=name)
    except ValueError as exc:
        raise DesignError(str(exc)) from None


def design_pp(A: Poly, B: Poly, config: PPConfig) -> PPDesign:
    """Design the pole-placement law for the model ``A y(t) = B u(t-1) + C_c ξ(t)/Δ``.

    Parameters
    ----------
    A
        Monic model denominator, ascending powers of q^-1.
    B
        Model numerator; dead time is its leading zeros ("nb includes the delay").
    config
        ``P``, ``C_c``, ``D`` and the condition limit.

    Returns
    -------
    PPDesign
        ``G``, ``F``, ``H``, ``S_ff``, the condition estimate and whether it is within
        ``config.cond_limit``. Exact trailing zeros of ``A`` and ``B`` are dropped first, so the
        degrees are the minimal ones of (3.2.1) for the polynomials as they are.

    Raises
    ------
    DesignError
        If ``A`` is not monic, a coefficient is not finite, ``B = 0`` or ``B(1) = 0`` (no
        steady-state gain: ``H`` is undefined and ``S_V`` singular), or ``S_V`` is singular to
        working precision (``A Δ`` and ``B`` share a factor).

    Notes
    -----
    Equating coefficients of ``G Ā + q^-1 B F = P̄`` with ``Ā = A Δ``, ``P̄ = P C`` gives
    ``nf + ng + 2`` equations (3.2.2-3.2.3) in ``x = [g0..g_ng, f0..f_nf]``. The ``F`` columns
    are scaled by ``s = ||Ā||_1/||B||_1`` and the solution unscaled; this changes neither the
    solution nor its accuracy but makes the condition number independent of the gain.

    References
    ----------
    Tuffs (1984); Tzouanas and Shah (1985); thesis sections 3.1-3.2.
    """
    A = _model_poly(A, 'A')
    B = _model_poly(B, 'B')
    if A[0] != 1.0 and abs(A[0] - 1.0) > 1e-12:
        msg = f'A: the model denominator must be monic, got {format_poly(A)}'
        raise DesignError(msg)
    na = A.size - 1
    while na > 0 and A[na] == 0.0:  # exact trailing zeros are not poles
        na -= 1
    nb = B.size - 1
    while nb > 0 and B[nb] == 0.0:
        nb -= 1
    b_list = B.tolist()[: nb + 1]
    b_norm = sum([abs(c) for c in b_list])  # ||B||_1
    if b_norm == 0.0:
        msg = 'B: the model has no input effect (B = 0); the control law is undefined'
        raise DesignError(msg)
    b_at_one = sum(b_list)  # B(1)
    if abs(b_at_one) <= 1e-10 * b_norm:
        msg = (
            f'B: B(1) = {b_at_one:.3g} is zero (no steady-state gain), so H = P(1) C/B(1) is '
            f'undefined and A Δ and B share the factor Δ (3.1.14, 3.2.1); got B = '
            f'{format_poly(B)}'
        )
        raise DesignError(msg)
    a_list = A.tolist()[: na + 1]
    abar = [*a_list, 0.0]  # Ā = A Δ                                                 (3.2.2)
    for i in range(1, na + 2):
        abar[i] -= a_list[i - 1]
    abar_norm = sum([abs(c) for c in abar])  # ||Ā||_1
    P_bar = config.P_bar
    ng = nb  # (3.2.1)
    nf = max(na, P_bar.size - 1 - nb - 1)  # nf = max(na, np + nc - nb - 1)            (3.2.1)
    n = ng + nf + 2  # equations and unknowns                                        (3.2.3)
    scale = abar_norm / b_norm  # every column of S_V D has 1-norm ||Ā||_1
    if not math.isfinite(scale):
        msg = f'B: ||B||_1 = {b_norm:.3g} is too small: F ~ 1/B(1) would overflow'
        raise DesignError(msg)
    values = np.array([0.0, *abar, *[scale * c for c in b_list]])
    S_V = values[_sylvester_index(na + 2, nb + 1, ng, nf)]  # S_V D                     (3.2.3)
    rhs = np.zeros(n)
    rhs[: P_bar.size] = P_bar  # t = [p̄0 .. p̄_{np+nc}, 0 .. 0]                        (3.2.3)
    lu, piv, info = lapack.dgetrf(S_V, overwrite_a=True)
    if info > 0:
        raise _singular(A, B, math.inf)
    rcond, _ = lapack.dgecon(lu, abar_norm, norm='1')  # 1/κ_1 estimate, ||S_V D||_1 = ||Ā||_1
    condition = math.inf if rcond == 0.0 else 1.0 / float(rcond)
    if not condition < _SINGULAR:
        raise _singular(A, B, condition)
    x, _ = lapack.dgetrs(lu, piv, rhs)  # S_V D y = t                                (3.2.3)
    G = x[: ng + 1]  # g0..g_ng
    F = x[ng + 1 :] * scale  # f = s y_f, undoing the column scaling
    if not math.isfinite(float(G @ G) + float(F @ F)):
        raise _singular(A, B, condition)
    p_at_one, d_at_one = config._gains
    H = config.C_c * (p_at_one / b_at_one)  # H = P(1) C / B(1)                        (3.1.14)
    V = G * (d_at_one / b_at_one) if config.D is not None else np.zeros(1)  # S_ff   (3.1.27)
    for poly in (G, F, H, V):
        poly.setflags(write=False)
    return PPDesign(
        G=G,
        F=F,
        H=H,
        V=V,
        condition=condition,
        well_conditioned=condition <= config.cond_limit,
        characteristic=P_bar,
    )


def _singular(A: Poly, B: Poly, condition: float) -> DesignError:
    return DesignError(
        f'Sylvester matrix singular (condition {condition:.3g}): A Δ and B share a factor, '
        f'so the poles cannot be placed; lower na or nb (3.2.1). A = {format_poly(A)}, '
        f'B = {format_poly(B)}'
    )


def closed_loop_characteristic(A: Poly, B: Poly, design: PPDesign) -> Poly:
    """``G A Δ + q^-1 B F`` for the *true* process ``A, B`` (3.1.10).

    With the design model it equals ``P C`` (3.1.11); with another process its roots are the
    actual closed-loop poles under model-plant mismatch (section 6.4.2.1, where the extracted
    text prints ``B̂`` for the true ``B``; the loop ``G Δu = H w - F y`` around
    ``A y = B u(t-1)`` gives ``B``).
    """
    A = as_poly(A, name='A')
    B = as_poly(B, name='B')
    left = mul(design.G, A, np.array([1.0, -1.0]))  # G A Δ
    right = np.concatenate([[0.0], mul(B, design.F)])  # q^-1 B F
    n = max(left.size, right.size)
    out = np.zeros(n)
    out[: left.size] += left
    out[: right.size] += right
    return out


# ------------------------------------------------------------------------------------------
# PID equivalents (3.3).


def _pid_model(A: Poly, B: Poly) -> tuple[list[float], float]:
    A = as_poly(A, name='A')
    B = as_poly(B, name='B')
    if abs(A[0] - 1.0) > 1e-12 or A.size not in (2, 3):
        msg = f'A: a PID equivalent needs a monic A with na = 1 or 2, got {format_poly(A)}'
        raise ValueError(msg)
    if B.size != 1 or B[0] == 0.0:
        msg = f'B: a PID equivalent needs B = b0 != 0 (nb = 0, 3.3.1), got {format_poly(B)}'
        raise ValueError(msg)
    return [float(c) for c in A[1:]] + [0.0] * (3 - A.size), float(B[0])


def _gains(kc: float, tau_i: float, tau_d: float) -> PIDGains:
    if not (math.isfinite(kc) and math.isfinite(tau_i) and math.isfinite(tau_d)) or kc == 0.0:
        msg = f'no PID equivalent: K_c = {kc!r}, τ_I = {tau_i!r}, τ_D = {tau_d!r}'
        raise DesignError(msg)
    return PIDGains(K_c=kc, tau_i_s=tau_i, tau_d_s=tau_d)


def i_on_sp_gains(A: Poly, B: Poly, P: Poly, sample_time_s: float) -> PIDGains:
    """PID (na = 2) or PI (na = 1) constants of PP with ``C = 1``, "I on SP" (3.3.12, 3.3.14).

    ``G = 1`` and ``F = q (P - A Δ)/b0`` (3.3.8-3.3.9), ``H = F(1)``, so the law is the "I on
    SP" PID (3.3.6) with ``K_c = -(f1 + 2 f2)``, ``τ_I = -T_s (f1 + 2 f2)/F(1)``,
    ``τ_D = -T_s f2/(f1 + 2 f2)`` (3.3.10-3.3.11, with the printed ``K_c`` typo corrected).

    Raises
    ------
    ValueError
        If ``A`` is not monic of degree 1 or 2, ``B`` is not a single non-zero ``b0``, or
        ``P`` is not monic of degree ``<= na + 1``.
    DesignError
        If the constants are degenerate (``K_c = 0``).
    """
    (a1, a2), b0 = _pid_model(A, B)
    P = as_poly(P, name='P')
    na = as_poly(A).size - 1
    if abs(P[0] - 1.0) > 1e-12 or P.size > na + 2:
        msg = f'P: must be monic of degree <= na + 1 = {na + 1} (3.3.8), got {format_poly(P)}'
        raise ValueError(msg)
    p1, p2, p3 = ([float(c) for c in P[1:]] + [0.0, 0.0, 0.0])[:3]
    ts = sample_time_s
    k = a1 + a2 + p2 + 2.0 * p3  # b0 (f1 + 2 f2)                                        (3.3.12)
    kc = -k / b0  # K_c = -(a1 + a2 + p2 + 2 p3)/b0                         (3.3.12, 3.3.14)
    tau_i = -ts * k / (1.0 + p1 + p2 + p3)  # τ_I = -T_s (...)/P(1)               (3.3.12, 3.3.14)
    tau_d = -ts * (a2 + p3) / k if k != 0.0 else math.nan  # τ_D (3.3.12); 0 for na = 1
    return _gains(kc, tau_i, tau_d)


def pid_on_sp_gains(A: Poly, B: Poly, p1: float, sample_time_s: float) -> PIDGains:
    """PID (na = 2) or PI (na = 1) constants of PP with ``C = A``, ``P = 1 + p1 q^-1``.

    ``G = 1``, ``F = (1 + p1) A/b0`` and ``H = P(1) A/b0 = F`` (3.3.15-3.3.16, reconstructed),
    so the law is the PID with everything on the error, the thesis's "PID on SP" (3.3.4), and
    ``K_c = -(1 + p1)(a1 + 2 a2)/b0``, ``τ_I = -T_s (a1 + 2 a2)/A(1)``,
    ``τ_D = -T_s a2/(a1 + 2 a2)`` (3.3.17); for na = 1 the "PI on SP" of (3.3.18).
    ``C = A`` needs an open-loop stable ``A``.

    Raises
    ------
    ValueError
        If ``A`` is not monic of degree 1 or 2 or not stable, ``B`` is not a single non-zero
        ``b0``, or ``|p1| >= 1``.
    DesignError
        If the constants are degenerate.
    """
    (a1, a2), b0 = _pid_model(A, B)
    if not (math.isfinite(p1) and abs(p1) < 1.0):
        msg = f'p1: P = 1 + p1 q^-1 must be stable, |p1| < 1, got {p1!r}'
        raise ValueError(msg)
    if not is_stable(as_poly(A)):
        msg = f'A: C = A must be stable, got {format_poly(as_poly(A))}'
        raise ValueError(msg)
    ts = sample_time_s
    k = a1 + 2.0 * a2  # b0 (f1 + 2 f2)/(1 + p1)
    kc = -(1.0 + p1) * k / b0  # (3.3.17, 3.3.18)
    tau_i = -ts * k / (1.0 + a1 + a2)  # (3.3.17, 3.3.18)
    tau_d = -ts * a2 / k if k != 0.0 else math.nan  # (3.3.17)
    return _gains(kc, tau_i, tau_d)


def pid_structure(design: PPDesign, sample_time_s: float) -> tuple[PIDGains | None, str]:
    """PID constants and form of a design, if it has a PID structure (3.3.7).

    Needs ``G = 1`` and ``deg F <= 2`` (na <= 2, nb = 0); the form follows from ``H``:
    ``H = F(1)`` is "I on SP" (3.3.7c), ``H = F`` "PID on SP" (3.3.7a), ``h0 = f0 - f2,
    h1 = f1 + 2 f2`` "PI on SP" (3.3.7b). Returns ``(None, '')`` otherwise.
    """
    gains = pid_equivalent(design.law, sample_time_s)  # (2.4.10) on T = G, S = F
    if gains is None:
        return None, ''
    f0, f1, f2 = ([*design.F.tolist(), 0.0, 0.0])[:3]
    scale = abs(f0) + abs(f1) + abs(f2)
    h = [*design.H.tolist(), 0.0, 0.0, 0.0]
    h_extra = sum(abs(c) for c in h[3:])
    candidates = (
        ('i_on_sp', [f0 + f1 + f2, 0.0, 0.0]),  # (3.3.7c)
        ('pid_on_sp', [f0, f1, f2]),  # (3.3.7a)
        ('pi_on_sp', [f0 - f2, f1 + 2.0 * f2, 0.0]),  # (3.3.7b)
    )
    for form, target in candidates:
        if h_extra + sum(abs(a - b) for a, b in zip(h, target, strict=False)) <= 1e-9 * scale:
            return gains, form
    return None, ''


# ------------------------------------------------------------------------------------------
# The controller object of the stepping contract.


@dataclass(frozen=True, slots=True)
class PPDiagnostics:
    """What the controller reports about its current design.

    Attributes
    ----------
    condition
        Condition estimate of the last design attempted (nan before the first).
    cond_limit
        The guard in use.
    held_last_law
        True when the last model was not used (ill-conditioned or a :class:`DesignError`)
        and the law in use comes from an earlier model (or there is none yet).
    design_error
        Why the last model was not used; empty when it was.
    characteristic
        ``P C_c`` of the law in use: the designed closed-loop characteristic polynomial.
    max_pole
        Largest root magnitude of ``characteristic``.
    T, R, S, V
        The law in use (``G, H, F, S_ff``).
    pid, pid_form
        PID constants and the :class:`gpc_ros.control.pid.PIDConfig` form when the law has a PID
        structure (na <= 2, nb = 0 and ``H = F(1)``, ``H = F`` or (3.3.7b)), else None and ''.
    """

    condition: float
    cond_limit: float
    held_last_law: bool
    design_error: str
    characteristic: tuple[float, ...]
    max_pole: float
    T: tuple[float, ...]
    R: tuple[float, ...]
    S: tuple[float, ...]
    V: tuple[float, ...]
    pid: PIDGains | None
    pid_form: str


class PPController(LawController):
    """Self-tuning pole placement: ``set_model`` redesigns, ``step`` runs the law.

    The contract is that of :class:`gpc_ros.control.gpc.GPCController`. A model whose Sylvester
    matrix
    has a condition number above ``cond_limit`` is not used: the last well-conditioned law is
    kept (Tzouanas and Shah, 1985) and :attr:`diagnostics` reports it. Before the first good
    model there is no law and the runtime holds its output.
    """

    def __init__(self, config: PPConfig, *, u0: float = 0.0) -> None:
        self._config = config
        self._runtime = IncrementalController(
            None,
            limits=config.limits,
            prefilter=(config.fsp_num, config.fsp_den),
            u0=u0,
        )
        self._model: tuple[Poly, Poly] | None = None
        self._design: PPDesign | None = None
        self._design_error = ''
        self._last_condition = math.nan

    # -- contract -------------------------------------------------------------------------
    @property
    def config(self) -> PPConfig:
        return self._config

    @property
    def design(self) -> PPDesign | None:
        """The design whose law is in use."""
        return self._design

    def set_model(self, A: Poly, B: Poly) -> bool:
        """Redesign for the model; True when the new law is in use.

        On a :class:`DesignError` or a condition above ``cond_limit`` the last law is kept and
        the reason recorded in :attr:`diagnostics`.
        """
        try:
            design = design_pp(A, B, self._config)
        except ValueError as exc:  # DesignError included
            self._design_error = str(exc)
            self._last_condition = math.nan
            return False
        self._last_condition = design.condition
        if not design.well_conditioned:
            self._design_error = self._ill_conditioned(design, A, B)
            return False
        self._model = (A, B)
        self._adopt(design)
        return True

    def _ill_conditioned(self, design: PPDesign, A: Poly, B: Poly) -> str:
        kept = 'kept the last well-conditioned law' if self._design else 'no law yet, output held'
        return (
            f'Sylvester matrix ill-conditioned (condition {design.condition:.3g} > cond_limit '
            f'{self._config.cond_limit:.3g}): A Δ and B nearly share a factor; {kept} '
            f'(A = {format_poly(np.asarray(A, dtype=float))}, '
            f'B = {format_poly(np.asarray(B, dtype=float))})'
        )

    def _adopt(self, design: PPDesign) -> None:
        # The design already checked the coefficients: the cheap path, no RSTLaw validation.
        self._runtime.set_coefficients(
            design.G.tolist(), design.H.tolist(), design.F.tolist(), design.V.tolist()
        )
        self._design = design
        self._design_error = ''

    def retune(self, config: PPConfig) -> None:
        """Apply a new tuning from the next sample on, keeping the signal history.

        The last accepted model is redesigned with the new tuning; if that design is
        ill-conditioned under the new ``cond_limit`` the previous law stays and is reported.
        """
        self._config = config
        self._runtime.set_limits(config.limits)
        self._runtime.set_prefilter((config.fsp_num, config.fsp_den))
        if self._model is not None:
            design = design_pp(self._model[0], self._model[1], config)
            self._last_condition = design.condition
            if design.well_conditioned:
                self._adopt(design)
            else:
                self._design_error = self._ill_conditioned(design, *self._model)

    def step(
        self,
        w: float,
        y: float,
        *,
        u_applied: float | None = None,
        v: float | None = None,
    ) -> float:
        """``u(t)`` for setpoint ``w(t)``, measurement ``y(t)``, measured disturbance ``v(t)``."""
        return self._runtime.step(w, y, u_applied=u_applied, v=v)

    # -- operator interface ---------------------------------------------------------------

    @property
    def diagnostics(self) -> PPDiagnostics:
        d = self._design
        pid, form = pid_structure(d, self._config.sample_time_s) if d else (None, '')
        return PPDiagnostics(
            condition=self._last_condition,
            cond_limit=self._config.cond_limit,
            held_last_law=bool(self._design_error),
            design_error=self._design_error,
            characteristic=tuple(d.characteristic.tolist()) if d else (),
            max_pole=max_abs_root(d.characteristic) if d else math.nan,
            T=tuple(d.G.tolist()) if d else (),
            R=tuple(d.H.tolist()) if d else (),
            S=tuple(d.F.tolist()) if d else (),
            V=tuple(d.V.tolist()) if d else (),
            pid=pid,
            pid_form=form,
        )


__all__ = [
    'PPConfig',
    'PPController',
    'PPDesign',
    'PPDiagnostics',
    'closed_loop_characteristic',
    'design_pp',
    'i_on_sp_gains',
    'pid_on_sp_gains',
    'pid_structure',
]

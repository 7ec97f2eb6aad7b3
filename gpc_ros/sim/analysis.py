"""Closed-loop analysis of an RST law on a process (thesis chapter 5, sections 5.1.2-5.1.4).

Every function takes the law ``T Δu(t) = R w(t) - S y(t)`` (:class:`RSTLaw`, 2.3.4) and the
*true* process ``A y(t) = B u(t-1) + d_u(t) + A d_y(t)`` (5.1.1). The law may have been designed
for a different model: the characteristic polynomial is then ``T̂ AΔ + q^-1 B Ŝ`` with the true
``A`` and ``B`` (5.1.2b). Polynomials follow :mod:`gpc_ros.core.poly` (ascending powers of q^-1).

From (5.1.3) and (2.3.16), with ``Φ = T A Δ + q^-1 B S`` (5.1.2a):

- servo ``y/w = q^-1 B R / Φ`` (2.3.15), control ``u/w = A R / Φ`` (2.3.16);
- input step disturbance ``y/d_u = G_ud = T Δ / Φ``, ``u/d_u = -S / Φ``;
- output step disturbance ``y/d_y = G_yd = T A Δ / Φ`` (Isermann's dynamic control factor),
  ``u/d_y = -S A / Φ``.

A setpoint prefilter ``w = F_sp y_sp`` (2.1.10) multiplies the servo transfer functions.
The module is ROS-free; plotting lives in :mod:`gpc_ros.cli.analyze_output`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from gpc_ros.control.control_law import RSTLaw
from gpc_ros.control.gpc import minimum_horizon
from gpc_ros.core.poly import (
    DELTA,
    Poly,
    add,
    as_poly,
    at_one,
    lfilter_ic,
    mul,
    roots,
    shift,
    trim,
)
from plant_sim.linear import TABLE_5_1

ComplexArray = npt.NDArray[np.complex128]
JSONValue = float | int | str | bool | None | list['JSONValue'] | dict[str, 'JSONValue']

STABILITY_MARGIN = 1e-9
"""A loop is stable when every closed-loop pole has ``|z| < 1 - STABILITY_MARGIN``."""


class HasLaw(Protocol):
    """A design result carrying its law (:class:`~gpc_ros.control.gpc.GPCDesign`, ``PPDesign``)."""

    @property
    def law(self) -> RSTLaw: ...


# ------------------------------------------------------------------------------------------
# The simulated processes of Table 5.1 (defined once, in plant_sim.linear).

THESIS_PROCESSES: tuple[str, ...] = tuple(sorted(TABLE_5_1))
"""Names of the processes of Table 5.1: T_s = 1 for A-E and 0.1 for F."""


def thesis_process(name: str) -> tuple[Poly, Poly, float]:
    """``(A, B, T_s)`` of process ``name`` (``'A'`` .. ``'F'``, any case) of Table 5.1.

    The exact ZOH discretisation of the continuous transfer function
    (:data:`plant_sim.linear.TABLE_5_1` through :func:`gpc_ros.core.poly.zoh_discretize`).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    key = name.strip().upper()
    if key not in TABLE_5_1:
        msg = f'plant: unknown process {name!r}; choose one of {", ".join(THESIS_PROCESSES)}'
        raise ValueError(msg)
    process = TABLE_5_1[key]
    A, B = process.discretize()
    return A, B, process.sample_time_s


# ------------------------------------------------------------------------------------------
# Characteristic polynomial and poles.


def characteristic_polynomial(law: RSTLaw, A: Poly, B: Poly) -> Poly:
    """``Φ = T A Δ + q^-1 B S`` with the true process ``A``, ``B`` (5.1.2a, 5.1.2b).

    Notes
    -----
    From ``A Δ y = q^-1 B Δu + ...`` and ``T Δu = R w - S y`` (2.3.4); the closed-loop poles
    are the z-plane roots of ``Φ(z^-1)``.
    """
    A = as_poly(A, name='A')
    B = as_poly(B, name='B')
    return add(mul(law.T, A, DELTA), shift(mul(B, law.S), 1))  # TAΔ + q^-1 BS (5.1.2)


def _sorted_roots(p: Poly) -> ComplexArray:
    r = roots(trim(p))
    order = np.lexsort((r.imag, r.real, -np.abs(r)))
    return np.asarray(r[order], dtype=np.complex128)


@dataclass(frozen=True)
class ClosedLoop:
    """Characteristic polynomial and poles of one law on one process.

    Attributes
    ----------
    characteristic
        ``Φ = T A Δ + q^-1 B S`` (5.1.2).
    poles
        Roots of ``Φ`` in the z-plane, largest magnitude first. A root of multiplicity ``m`` at
        the origin comes out with magnitude of order ``eps^(1/m)`` (about 1e-5 for m = 3).
    max_abs_pole
        Spectral radius; 0 when ``Φ`` is a constant (all poles at the origin: deadbeat).
    stable
        ``max_abs_pole < 1 - STABILITY_MARGIN``.
    """

    characteristic: Poly
    poles: ComplexArray
    max_abs_pole: float
    stable: bool


def closed_loop(law: RSTLaw, A: Poly, B: Poly) -> ClosedLoop:
    """Closed-loop characteristic polynomial and poles (5.1.2a/b)."""
    phi = characteristic_polynomial(law, A, B)
    poles = _sorted_roots(phi)
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    return ClosedLoop(
        characteristic=phi,
        poles=poles,
        max_abs_pole=radius,
        stable=radius < 1.0 - STABILITY_MARGIN,
    )


def closed_loop_poles(law: RSTLaw, A: Poly, B: Poly) -> ComplexArray:
    """The roots of ``T A Δ + q^-1 B S`` (5.1.2), largest magnitude first."""
    return closed_loop(law, A, B).poles


# ------------------------------------------------------------------------------------------
# Transfer functions (2.3.15-2.3.16, 5.1.3).


def evaluate(p: Poly, omega: npt.ArrayLike) -> ComplexArray:
    """``X(e^{-jω}) = Σ_i x_i e^{-jωi}`` at normalised frequencies ``ω = ωT_s`` (5.1.4)."""
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    powers = np.exp(-1j * np.outer(w, np.arange(p.size)))
    return np.asarray(powers @ p.astype(complex), dtype=np.complex128)


@dataclass(frozen=True)
class TransferFunction:
    """``num(q^-1)/den(q^-1)``; ``den[0]`` is non-zero (it is ``t0`` for ``Φ``)."""

    num: Poly
    den: Poly

    def response(self, x: npt.ArrayLike) -> Poly:
        """The output for input sequence ``x`` from rest (``scipy.signal.lfilter``)."""
        return lfilter_ic(self.num, self.den, x)

    def step(self, n: int) -> Poly:
        """The first ``n`` samples of the response to a unit step applied at t = 0."""
        return self.response(np.ones(n))

    def frequency_response(self, omega: npt.ArrayLike) -> ComplexArray:
        """``G(e^{jω})`` at normalised frequencies ``ωT_s`` in ``[0, π]`` (5.1.4)."""
        return evaluate(self.num, omega) / evaluate(self.den, omega)

    def magnitude(self, omega: npt.ArrayLike) -> Poly:
        """``|G(e^{jω})|``."""
        return np.asarray(np.abs(self.frequency_response(omega)), dtype=float)

    @property
    def dc_gain(self) -> float:
        """``G(1) = num(1)/den(1)`` (nan when ``den(1) = 0``)."""
        den1 = at_one(self.den)
        return at_one(self.num) / den1 if den1 != 0.0 else math.nan


@dataclass(frozen=True)
class ClosedLoopTransferFunctions:
    """The closed-loop transfer functions of (2.3.15), (2.3.16) and (5.1.3).

    Attributes
    ----------
    servo, servo_u
        ``y/y_sp = q^-1 B R F_sp/Φ`` and ``u/y_sp = A R F_sp/Φ``.
    input_disturbance, input_disturbance_u
        ``G_ud = y/d_u = T Δ/Φ`` and ``u/d_u = -S/Φ``.
    output_disturbance, output_disturbance_u
        ``G_yd = y/d_y = T A Δ/Φ`` (dynamic control factor) and ``u/d_y = -S A/Φ``.
    """

    servo: TransferFunction
    servo_u: TransferFunction
    input_disturbance: TransferFunction
    input_disturbance_u: TransferFunction
    output_disturbance: TransferFunction
    output_disturbance_u: TransferFunction


def transfer_functions(
    law: RSTLaw,
    A: Poly,
    B: Poly,
    *,
    prefilter: tuple[Poly, Poly] | None = None,
) -> ClosedLoopTransferFunctions:
    """Closed-loop transfer functions of ``law`` on the true process ``A``, ``B``.

    Parameters
    ----------
    law
        ``T Δu = R w - S y`` (2.3.4); the feedforward ``V`` is not part of these paths.
    A, B
        The true process ``A y(t) = B u(t-1) + d_u(t) + A d_y(t)`` (5.1.1).
    prefilter
        ``(F_sp numerator, F_sp denominator)`` with ``w = F_sp y_sp`` (2.1.10).

    Notes
    -----
    ``y = [q^-1 B R w + T Δ d_u + T A Δ d_y]/Φ`` (5.1.3) and
    ``u = [A R w - S d_u - S A d_y]/Φ`` (2.3.16), ``Φ = T A Δ + q^-1 B S``.
    """
    A = as_poly(A, name='A')
    B = as_poly(B, name='B')
    phi = characteristic_polynomial(law, A, B)
    f_num, f_den = (np.array([1.0]), np.array([1.0])) if prefilter is None else prefilter
    f_num = as_poly(f_num, name='F_sp numerator')
    f_den = as_poly(f_den, name='F_sp denominator')
    servo_den = mul(phi, f_den)
    return ClosedLoopTransferFunctions(
        servo=TransferFunction(shift(mul(B, law.R, f_num), 1), servo_den),  # (2.3.15)
        servo_u=TransferFunction(mul(A, law.R, f_num), servo_den),  # (2.3.16)
        input_disturbance=TransferFunction(mul(law.T, DELTA), phi),  # G_ud (5.1.3)
        input_disturbance_u=TransferFunction(-law.S, phi),
        output_disturbance=TransferFunction(mul(law.T, A, DELTA), phi),  # G_yd (5.1.3)
        output_disturbance_u=TransferFunction(-mul(law.S, A), phi),
    )


@dataclass(frozen=True)
class FrequencyResponse:
    """Magnitudes over normalised frequency ``ωT_s`` in ``[0, π]`` (5.1.4, Figs 5.10)."""

    omega: Poly
    servo: Poly
    input_disturbance: Poly
    output_disturbance: Poly


def frequency_response(
    law: RSTLaw,
    A: Poly,
    B: Poly,
    *,
    omega: npt.ArrayLike | None = None,
    points: int = 256,
    prefilter: tuple[Poly, Poly] | None = None,
) -> FrequencyResponse:
    """``|y/y_sp|``, ``|G_ud|`` and ``|G_yd|`` at ``z = e^{jωT_s}`` (5.1.4).

    ``omega`` defaults to ``points`` log-spaced values from ``π/1000`` to ``π``.
    """
    if omega is None:
        w = np.logspace(math.log10(math.pi / 1000.0), math.log10(math.pi), points)
    else:
        w = np.atleast_1d(np.asarray(omega, dtype=float))
    if w.size == 0 or not np.all(np.isfinite(w)) or np.any(w < 0) or np.any(w > math.pi + 1e-12):
        msg = f'omega: normalised frequencies must lie in [0, π], got {w.tolist()!r}'
        raise ValueError(msg)
    tfs = transfer_functions(law, A, B, prefilter=prefilter)
    return FrequencyResponse(
        omega=w,
        servo=tfs.servo.magnitude(w),
        input_disturbance=tfs.input_disturbance.magnitude(w),
        output_disturbance=tfs.output_disturbance.magnitude(w),
    )


# ------------------------------------------------------------------------------------------
# Root loci and stability boundaries.


def _law_of(result: RSTLaw | HasLaw) -> RSTLaw:
    return result if isinstance(result, RSTLaw) else result.law


DesignFunction = Callable[..., RSTLaw | HasLaw]
"""Called as ``design(**{parameter: value})``; returns a law or a design with ``.law``."""


@dataclass(frozen=True)
class SweepPoint:
    """One point of a root locus; ``error`` says why no law exists for this value."""

    value: float
    law: RSTLaw | None
    loop: ClosedLoop | None
    error: str = ''

    @property
    def stable(self) -> bool:
        return self.loop is not None and self.loop.stable


@dataclass(frozen=True)
class Sweep:
    """A root locus: closed-loop poles for each value of one tuning parameter (5.1.3)."""

    parameter: str
    points: tuple[SweepPoint, ...]

    @property
    def values(self) -> Poly:
        return np.array([p.value for p in self.points])

    @property
    def pole_sets(self) -> list[ComplexArray]:
        """The poles of every point (empty where the design failed)."""
        empty = np.zeros(0, dtype=np.complex128)
        return [p.loop.poles if p.loop is not None else empty for p in self.points]


def _evaluate_point(
    design: DesignFunction, parameter: str, value: float, A: Poly, B: Poly
) -> SweepPoint:
    try:
        law = _law_of(design(**{parameter: value}))
    except ValueError as exc:  # DesignError is a ValueError
        return SweepPoint(value=value, law=None, loop=None, error=str(exc))
    return SweepPoint(value=value, law=law, loop=closed_loop(law, A, B))


def sweep(
    design: DesignFunction,
    parameter: str,
    values: Sequence[float] | npt.ArrayLike,
    *,
    A: Poly,
    B: Poly,
) -> Sweep:
    """Root locus of one tuning parameter on the true process ``A``, ``B`` (5.1.3).

    Parameters
    ----------
    design
        ``design(**{parameter: value})`` returns an :class:`RSTLaw` or a design with ``.law``
        (it may raise ``ValueError``/``DesignError``: that point is kept with its error).
    parameter
        Keyword passed to ``design``.
    values
        The parameter values, in the order given.
    """
    return Sweep(
        parameter=parameter,
        points=tuple(
            _evaluate_point(design, parameter, v, A, B) for v in np.asarray(values).tolist()
        ),
    )


@dataclass(frozen=True, slots=True)
class StabilityBoundary:
    """The bracket ``[lower, upper]`` around a change of stability, of width <= the tolerance.

    ``stable_at_lower`` tells on which side the loop is stable. For an integer parameter the
    bracket is two consecutive integers and :attr:`first_stable` is the stable one.
    """

    parameter: str
    lower: float
    upper: float
    stable_at_lower: bool
    integer: bool

    @property
    def value(self) -> float:
        """Midpoint of the bracket (the boundary estimate)."""
        return 0.5 * (self.lower + self.upper)

    @property
    def first_stable(self) -> float:
        """The end of the bracket where the loop is stable."""
        return self.lower if self.stable_at_lower else self.upper


def _is_stable(design: DesignFunction, parameter: str, value: float, A: Poly, B: Poly) -> bool:
    return _evaluate_point(design, parameter, value, A, B).stable


def stability_boundary(
    design: DesignFunction,
    parameter: str,
    lower: float,
    upper: float,
    *,
    A: Poly,
    B: Poly,
    tol: float = 1e-6,
    integer: bool = False,
    max_iter: int = 200,
) -> StabilityBoundary:
    """Bisect for the value of a monotone tuning parameter where the loop changes stability.

    Parameters
    ----------
    design, parameter
        As for :func:`sweep`.
    lower, upper
        A bracket whose ends differ in stability (a failed design counts as unstable).
    tol
        Width of the returned bracket (ignored for an integer parameter, whose bracket ends are
        consecutive integers).
    integer
        Bisect over integers (for example ``n2``).

    Raises
    ------
    ValueError
        If the bracket is empty, or its ends have the same stability.

    Notes
    -----
    The parameter must be monotone in the sense that stability changes once in the bracket,
    as for λ on Process D under LW (stable only below λ ≈ 299, section 5.2.2) or N2 on
    Process E under OH (stable for N2 >= 5).
    """
    if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
        msg = f'{parameter}: the bracket needs finite lower < upper, got [{lower}, {upper}]'
        raise ValueError(msg)
    if not (math.isfinite(tol) and tol > 0):
        msg = f'tol: must be positive, got {tol!r}'
        raise ValueError(msg)
    lo, hi = (float(math.ceil(lower)), float(math.floor(upper))) if integer else (lower, upper)
    stable_lo = _is_stable(design, parameter, _as_arg(lo, integer), A, B)
    stable_hi = _is_stable(design, parameter, _as_arg(hi, integer), A, B)
    if stable_lo == stable_hi:
        state = 'stable' if stable_lo else 'unstable'
        msg = (
            f'{parameter}: the loop is {state} at both ends of [{lower}, {upper}]; '
            f'no stability boundary to bisect'
        )
        raise ValueError(msg)
    for _ in range(max_iter):
        if (integer and hi - lo <= 1.0) or (not integer and hi - lo <= tol):
            break
        mid = float(math.floor(0.5 * (lo + hi))) if integer else 0.5 * (lo + hi)
        if _is_stable(design, parameter, _as_arg(mid, integer), A, B) == stable_lo:
            lo = mid
        else:
            hi = mid
    return StabilityBoundary(
        parameter=parameter, lower=lo, upper=hi, stable_at_lower=stable_lo, integer=integer
    )


def _as_arg(value: float, integer: bool) -> float:
    # Integer parameters (N1, N2, NU) are passed as int so frozen configs accept them.
    return int(value) if integer else value


# ------------------------------------------------------------------------------------------
# JSON-ready reports.


def _poly_list(p: Poly) -> list[JSONValue]:
    return [float(x) for x in p]


def poles_as_pairs(poles: ComplexArray) -> list[JSONValue]:
    """``[[re, im], ...]`` for JSON."""
    return [[float(z.real), float(z.imag)] for z in poles]


@dataclass(frozen=True)
class LawNames:
    """The thesis names of the three law polynomials (T/R/S for GPC and PID, G/H/F for PP)."""

    T: str = 'T'
    R: str = 'R'
    S: str = 'S'


RST_NAMES = LawNames()
PP_NAMES = LawNames(T='G', R='H', S='F')
"""Pole placement ``G Δu = H w - F y`` (3.1.1)."""


def design_report(
    law: RSTLaw,
    A: Poly,
    B: Poly,
    *,
    model: tuple[Poly, Poly] | None = None,
    names: LawNames = RST_NAMES,
    lam: float | None = None,
    lam_start: float | None = None,
    extra: Mapping[str, JSONValue] | None = None,
) -> dict[str, JSONValue]:
    """A JSON-ready summary of a design on the true process ``A``, ``B``.

    Parameters
    ----------
    law
        The design's law.
    A, B
        The true process (closed-loop poles from 5.1.2b).
    model
        The model the law was designed for (``N_min`` of 4.2.6 is computed from it); defaults
        to the process.
    names
        :data:`RST_NAMES` or :data:`PP_NAMES`.
    lam, lam_start
        λ used and the starting-value guide ``trace(G_rᵀG_r)/NU`` (4.3.10), for GPC.
    extra
        Further keys (copied last).

    Returns
    -------
    dict
        ``poles`` ([re, im] pairs, largest magnitude first), ``max_abs_pole``, ``stable``,
        ``characteristic``, the three law polynomials under their thesis names, ``lam``,
        ``lam_start``, ``n_min``.
    """
    loop = closed_loop(law, A, B)
    A_model, B_model = model if model is not None else (A, B)
    report: dict[str, JSONValue] = {
        'poles': poles_as_pairs(loop.poles),
        'max_abs_pole': loop.max_abs_pole,
        'stable': loop.stable,
        'characteristic': _poly_list(loop.characteristic),
        names.T: _poly_list(law.T),
        names.R: _poly_list(law.R),
        names.S: _poly_list(law.S),
        'lam': None if lam is None else float(lam),
        'lam_start': None if lam_start is None else float(lam_start),
        'n_min': minimum_horizon(as_poly(A_model, name='A'), as_poly(B_model, name='B')),
    }
    if extra:
        report.update(extra)
    return report


__all__ = [
    'PP_NAMES',
    'RST_NAMES',
    'STABILITY_MARGIN',
    'THESIS_PROCESSES',
    'ClosedLoop',
    'ClosedLoopTransferFunctions',
    'DesignFunction',
    'FrequencyResponse',
    'HasLaw',
    'LawNames',
    'StabilityBoundary',
    'Sweep',
    'SweepPoint',
    'TransferFunction',
    'characteristic_polynomial',
    'closed_loop',
    'closed_loop_poles',
    'design_report',
    'evaluate',
    'frequency_response',
    'poles_as_pairs',
    'stability_boundary',
    'sweep',
    'thesis_process',
    'transfer_functions',
]

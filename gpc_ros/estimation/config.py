"""The estimator's configuration: :class:`EstimatorConfig` (method, orders, forgetting,
inflation, the parameter-estimation supervisor's checks, 10.1.2.2) with its validation,
the order limits, and the stability test of a polynomial (:func:`schur_stable`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from gpc_ros.core.poly import Poly, max_abs_root

__all__ = ['NA_MAX', 'NB_MAX', 'NC_MAX', 'EstimatorConfig', 'schur_stable']

Method = Literal['rls', 'els']
Forgetting = Literal['constant_trace', 'fixed']
Residual = Literal['a_posteriori', 'a_priori']
GainCheck = Literal['static_gain', 'B1']

NA_MAX = 10
"""Largest accepted ``na``."""
NB_MAX = 30
"""Largest accepted ``nb`` (B may be overparameterised for an unknown dead time)."""
NC_MAX = 5
"""Largest accepted ``nc`` for extended least squares."""

_A1_ZERO = 1e-12  # |A(1)| below this: the static gain B(1)/A(1) has no defined sign
_HOLD_TAIL = 0.01  # the 1/C_e tail after a held sample is waited out to 1 % of its peak

FloatArray = npt.NDArray[np.float64]


def _readonly(values: Sequence[float] | FloatArray) -> FloatArray:
    array = np.array(values, dtype=float)
    array.flags.writeable = False
    return array


def schur_stable(p: Sequence[float], *, radius: float = 1.0) -> bool:
    """True when every z-plane root of ``p(q^-1)`` lies strictly inside ``|z| < radius``.

    Schur-Cohn (Jury) step-down recursion in pure Python, O(n^2): fast enough to run on every
    estimator update. ``p[0]`` must be non-zero.

    Notes
    -----
    With ``p_i <- p_i radius^-i`` the roots scale by ``1/radius``; then the reflection
    coefficients ``k = p_n/p_0`` of the step-down ``p_i <- (p_i - k p_{n-i})/(1 - k^2)`` all
    satisfy ``|k| < 1`` if and only if the roots are inside the unit circle.
    """
    a = [c / radius**i for i, c in enumerate(p)]  # roots of a are those of p divided by radius
    while len(a) > 1 and a[-1] == 0.0:
        a.pop()
    if not a or a[0] == 0.0:
        return False
    while len(a) > 1:
        k = a[-1] / a[0]  # reflection coefficient
        if not abs(k) < 1.0:
            return False
        m = len(a) - 1
        a = [(a[i] - k * a[m - i]) / (1.0 - k * k) for i in range(m)]  # step-down
    return True


def _hold_window(na: int, nb: int, nc: int, C_e: Sequence[float]) -> int:
    """Samples without learning after a held (substituted) input value.

    The regression rows that contain the held increment directly (``max(na, nb + 1) + nc + 2``)
    plus the samples until the impulse response of ``1/C_e`` falls below 1 % of its peak.
    """
    direct = max(na, nb + 1) + nc + 2
    if len(C_e) == 1:
        return direct
    impulse = np.zeros(2000)
    impulse[0] = 1.0
    h = np.zeros_like(impulse)
    for t in range(impulse.size):  # h = 1/C_e applied to a unit impulse
        acc = impulse[t]
        for i in range(1, len(C_e)):
            if t - i >= 0:
                acc -= C_e[i] * h[t - i]
        h[t] = acc
    peak = float(np.max(np.abs(h)))
    above = np.nonzero(np.abs(h) >= _HOLD_TAIL * peak)[0]
    return direct + int(above[-1]) + 1


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Settings of :class:`RecursiveEstimator`; validated on construction.

    Retune with ``dataclasses.replace(config, field=value)`` and
    :meth:`RecursiveEstimator.retune`.

    Parameters
    ----------
    na, nb
        Orders of ``A = 1 + a1 q^-1 + .. + a_na q^-na`` and ``B = b0 + .. + b_nb q^-nb``
        (``0 <= na <= NA_MAX``, ``0 <= nb <= NB_MAX``). ``nb`` includes the dead time.
    C_e
        Monic, stable regressor filter ``C_e(q^-1)`` (4.7.1), ascending powers of q^-1.
        Default ``1``; the thesis recommends ``(1 - 0.9q^-1)^2`` at start-up (L3794).
    method
        ``'rls'`` (the thesis estimator, default) or ``'els'`` (extended least squares,
        4.5.1-4.5.4), which also estimates ``C_hat`` of order ``nc``.
    nc
        Order of ``C_hat``: 0 for ``'rls'``, ``1 .. NC_MAX`` for ``'els'``.
    residual
        ELS noise proxy: ``'a_posteriori'`` ``e(t) = Δy^e - θ(t)ᵀφ`` (4.5.4, default, converges
        faster, L1964) or ``'a_priori'`` ``ε(t) = Δy^e - θ(t-1)ᵀφ`` (4.5.3).
    c_max_root
        ``C_hat`` published in the estimate has its z-plane roots projected radially to at most
        this radius (inverse stability, L1962); the internal θ is not modified.
    forgetting
        ``'constant_trace'``: μ(t) = tr P̄(t)/tr_target (digest 1.10, default);
        ``'fixed'``: μ = ``fixed_forgetting`` (1.0 is ordinary least squares).
    fixed_forgetting
        The forgetting factor of the ``'fixed'`` mode, in ``(0, 1]``.
    forgetting_min
        Lower bound on the constant-trace forgetting factor, in ``(0, 1]`` (default 0.5).
        While the bound is active the trace falls below its target (reported in ``reason``).
        The upper bound is 1 by construction (no anti-forgetting, so no blow-up without
        excitation).
    trace
        tr_0, the target trace of the covariance matrix (finite, > 0; default 1.0). The thesis
        used 0.02 to 80 on its plants and ``100 I`` in simulation (digest 1.10).
    theta0
        Initial estimate, length ``n_theta = na + nb + 1 + nc``. Default: ``b0 = gain_sign``
        (1 when the sign is unknown), everything else 0 (thesis Fig. 5.12, L2454).
    P0_diagonal
        Initial covariance ``P(0) = diag(P0_diagonal)`` (each > 0). Default: tr_0 spread equally,
        ``tr_0/n_theta`` each. In the constant-trace mode the first update scales it to the
        target trace (the shape is kept); in the fixed mode it is used as given.
    startup_samples, startup_factor
        Covariance inflation for the first samples (thesis 7.2.3: 25 samples, x10).
    setpoint_samples, setpoint_factor
        Inflation after each setpoint change, the change sample included (10 samples, x10).
    setpoint_threshold
        A setpoint change is ``|w(t) - w(t-1)| > setpoint_threshold`` (default 0).
    check_finite
        Reject a non-finite θ or P, or a P that is not positive definite.
    gain_sign
        Expected sign of the process gain: +1, -1 or 0 (unknown: check off).
    gain_check
        What ``gain_sign`` is compared with: ``'static_gain'`` ``B(1)/A(1)`` (default) or
        ``'B1'`` ``B(1)`` alone (for integrating processes).
    gain_min, gain_max
        Realistic magnitude of the process gain (thesis 10.1.2.2, L3835: "check if the gain
        and poles of the discrete-time process model are realistic"; the pre-tune test of
        10.1.1 gives the gain): reject an estimate whose ``|B(1)/A(1)|`` (``|B(1)|`` with
        ``gain_check = 'B1'``) lies below ``gain_min`` or above ``gain_max``. An ``A(1)`` of
        zero is an infinite static gain. None (default): no bound. This catches the collapse
        of b0 toward 0 under a bursting loop, which the sign check lets through.
    require_stable_A
        The process is declared open-loop stable: reject an estimate whose ``A`` has a root
        with ``|z| >= stable_radius``.
    stable_radius
        Radius of the stability check, in ``(0, 1]``.
    max_relative_change
        Reject a step with ``|θ(t) - θ(t-1)| / max(|θ(t-1)|, jump_floor)`` above this
        (2-norms); None (default) turns the check off.
    jump_floor
        Floor of the norm in the relative change (> 0).
    jump_check_during_inflation
        Apply the jump check while the covariance is inflated (default False: inflation exists to
        let the estimates move fast).
    max_condition
        Reject a step whose covariance has a condition number above this; None (default) off.
    hold_samples
        Samples without learning after a non-finite input (held by its last finite value) or a
        change of ``C_e`` by :meth:`RecursiveEstimator.retune`. Default None: the rows that
        contain the held increment plus the 1 % settling of ``1/C_e``.
    condition_every
        The eigenvalues of P (reported condition number and the positive-definiteness check)
        are computed every this many updates (default 10; they cost about 6 us, a third of an
        update); in between the last value is reported and only a positive diagonal is checked.
        With ``max_condition`` set they are computed at every update, since they gate it.
    """

    na: int = 1
    nb: int = 0
    C_e: Sequence[float] = (1.0,)
    method: Method = 'rls'
    nc: int = 0
    residual: Residual = 'a_posteriori'
    c_max_root: float = 0.99
    forgetting: Forgetting = 'constant_trace'
    fixed_forgetting: float = 1.0
    forgetting_min: float = 0.5
    trace: float = 1.0
    theta0: Sequence[float] | None = None
    P0_diagonal: Sequence[float] | None = None
    startup_samples: int = 25
    startup_factor: float = 10.0
    setpoint_samples: int = 10
    setpoint_factor: float = 10.0
    setpoint_threshold: float = 0.0
    check_finite: bool = True
    gain_sign: int = 0
    gain_check: GainCheck = 'static_gain'
    gain_min: float | None = None
    gain_max: float | None = None
    require_stable_A: bool = False
    stable_radius: float = 1.0
    max_relative_change: float | None = None
    jump_floor: float = 1e-3
    jump_check_during_inflation: bool = False
    max_condition: float | None = None
    hold_samples: int | None = None
    condition_every: int = 10

    def __post_init__(self) -> None:
        def fail(name: str, value: object, why: str) -> None:
            msg = f'EstimatorConfig.{name}: {why}, got {value!r}'
            raise ValueError(msg)

        def integer(name: str, lo: int, hi: int | None) -> None:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                fail(name, value, 'must be an integer')
            if value < lo or (hi is not None and value > hi):
                fail(name, value, f'must be in [{lo}, {"inf" if hi is None else hi}]')
            object.__setattr__(self, name, int(value))

        def real(name: str, lo: float, hi: float, *, lo_open: bool, hi_open: bool) -> None:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                fail(name, value, 'must be a real number')
            v = float(value)
            bad_lo = v <= lo if lo_open else v < lo
            bad_hi = v >= hi if hi_open else v > hi
            if not math.isfinite(v) or bad_lo or bad_hi:
                interval = f'{"(" if lo_open else "["}{lo}, {hi}{")" if hi_open else "]"}'
                fail(name, value, f'must be a finite number in {interval}')
            object.__setattr__(self, name, v)

        def choice(name: str, options: tuple[object, ...]) -> None:
            value = getattr(self, name)
            if value not in options:
                fail(name, value, f'must be one of {options}')

        def boolean(name: str) -> None:
            if not isinstance(getattr(self, name), bool | np.bool_):
                fail(name, getattr(self, name), 'must be True or False')
            object.__setattr__(self, name, bool(getattr(self, name)))

        def vector(name: str, length: int, *, positive: bool) -> None:
            value = getattr(self, name)
            if value is None:
                return
            try:
                arr = np.array(value, dtype=float)
            except (TypeError, ValueError):
                fail(name, value, 'must be a sequence of numbers')
            if arr.ndim != 1 or arr.size != length:
                fail(name, value, f'must hold n_theta = {length} numbers')
            if not np.all(np.isfinite(arr)) or (positive and not np.all(arr > 0)):
                fail(name, value, 'must be finite' + (' and > 0' if positive else ''))
            object.__setattr__(self, name, tuple(float(v) for v in arr))

        integer('na', 0, NA_MAX)
        integer('nb', 0, NB_MAX)
        choice('method', ('rls', 'els'))
        if self.method == 'rls':
            integer('nc', 0, 0)
        else:
            integer('nc', 1, NC_MAX)
        try:
            C_e = np.array(self.C_e, dtype=float).ravel()
        except (TypeError, ValueError):
            fail('C_e', self.C_e, 'must be a sequence of numbers')
        if C_e.size == 0 or not np.all(np.isfinite(C_e)):
            fail('C_e', self.C_e, 'must be a non-empty sequence of finite numbers')
        if abs(C_e[0] - 1.0) > 1e-12:
            fail('C_e', self.C_e, 'must be monic (leading coefficient 1)')
        if not schur_stable([float(c) for c in C_e], radius=1.0 - 1e-9):
            fail(
                'C_e',
                self.C_e,
                f'must be stable (roots inside |z| < 1), max |root| = {max_abs_root(C_e):.6g}',
            )
        while C_e.size > 1 and C_e[-1] == 0.0:
            C_e = C_e[:-1]
        object.__setattr__(self, 'C_e', tuple(float(c) for c in C_e))
        choice('residual', ('a_posteriori', 'a_priori'))
        real('c_max_root', 0.0, 1.0, lo_open=True, hi_open=True)
        choice('forgetting', ('constant_trace', 'fixed'))
        real('fixed_forgetting', 0.0, 1.0, lo_open=True, hi_open=False)
        real('forgetting_min', 0.0, 1.0, lo_open=True, hi_open=False)
        real('trace', 0.0, math.inf, lo_open=True, hi_open=True)
        n_theta = self.na + self.nb + 1 + self.nc
        vector('theta0', n_theta, positive=False)
        vector('P0_diagonal', n_theta, positive=True)
        integer('startup_samples', 0, None)
        real('startup_factor', 1.0, math.inf, lo_open=False, hi_open=True)
        integer('setpoint_samples', 0, None)
        real('setpoint_factor', 1.0, math.inf, lo_open=False, hi_open=True)
        real('setpoint_threshold', 0.0, math.inf, lo_open=False, hi_open=True)
        boolean('check_finite')
        if self.gain_sign not in (-1, 0, 1) or isinstance(self.gain_sign, bool):
            fail('gain_sign', self.gain_sign, 'must be +1, -1 or 0 (unknown)')
        object.__setattr__(self, 'gain_sign', int(self.gain_sign))
        choice('gain_check', ('static_gain', 'B1'))
        for name in ('gain_min', 'gain_max'):
            if getattr(self, name) is not None:
                real(name, 0.0, math.inf, lo_open=True, hi_open=True)
        if (
            self.gain_min is not None
            and self.gain_max is not None
            and not self.gain_min < self.gain_max
        ):
            fail('gain_max', self.gain_max, f'must exceed gain_min = {self.gain_min!r}')
        boolean('require_stable_A')
        real('stable_radius', 0.0, 1.0, lo_open=True, hi_open=False)
        if self.max_relative_change is not None:
            real('max_relative_change', 0.0, math.inf, lo_open=True, hi_open=True)
        real('jump_floor', 0.0, math.inf, lo_open=True, hi_open=True)
        boolean('jump_check_during_inflation')
        if self.max_condition is not None:
            real('max_condition', 1.0, math.inf, lo_open=False, hi_open=True)
        if self.hold_samples is not None:
            integer('hold_samples', 0, None)
        integer('condition_every', 1, None)

    @property
    def n_theta(self) -> int:
        """Number of estimated parameters ``na + nb + 1 + nc``."""
        return self.na + self.nb + 1 + self.nc

    @property
    def C_e_poly(self) -> Poly:
        """``C_e`` as a (new) polynomial array."""
        return np.array(self.C_e, dtype=float)

    def initial_theta(self) -> FloatArray:
        """θ(0): ``theta0``, or ``b0 = gain_sign`` (1 if unknown) and zeros (L2454)."""
        if self.theta0 is not None:
            return np.array(self.theta0, dtype=float)
        theta = np.zeros(self.n_theta)
        theta[self.na] = float(self.gain_sign) if self.gain_sign else 1.0  # b0(0)
        return theta

    def initial_P_diagonal(self) -> FloatArray:
        """diag P(0): ``P0_diagonal``, or tr_0/n_theta each."""
        if self.P0_diagonal is not None:
            return np.array(self.P0_diagonal, dtype=float)
        return np.full(self.n_theta, self.trace / self.n_theta)  # tr P(0) = tr_0

    def hold_window(self) -> int:
        """Samples without learning after a held input (``hold_samples`` or its default)."""
        if self.hold_samples is not None:
            return self.hold_samples
        return _hold_window(self.na, self.nb, self.nc, self.C_e)

    def structure(self) -> tuple[str, int, int, int]:
        """The structural settings; :meth:`RecursiveEstimator.retune` keeps them fixed."""
        return (self.method, self.na, self.nb, self.nc)

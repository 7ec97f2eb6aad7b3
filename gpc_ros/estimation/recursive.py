"""Recursive estimation of the incremental CARIMA model, with a parameter-estimation supervisor.

The estimator of the thesis (McIntosh 1988, 5.1.5 and 7.2.3) is recursive least squares with a
variable forgetting factor that keeps the trace of the covariance matrix constant (Sripada and
Fisher 1987), on the incremental model with the regressor filtered by ``1/C_e`` (4.7.1)::

    Δy^e(t) = θᵀ φ(t) + (C_0/C_e) ξ(t)                                           (4.7.1)
    θ    = [a1 .. a_na, b0 .. b_nb]                                               (4.5.1)
    φ(t) = [-Δy^e(t-1) .. -Δy^e(t-na), Δu^e(t-1) .. Δu^e(t-1-nb)]                 (4.5.2)
    x^e  = x / C_e                                                                (4.7.1)

so the input/output data are band-pass filtered by ``Δ/C_e`` (thesis L2487). Extended least
squares (4.5.1-4.5.4) appends ``c1 .. c_nc`` to θ and the residuals ``ξ(t-1) .. ξ(t-nc)`` to φ.

Polynomials follow :mod:`gpc_ros.core.poly` (ascending powers of q^-1, ``A y(t) = B u(t-1)``, dead
time as leading zeros of ``B``); the stepping contract is
:class:`gpc_ros.core.contracts.Estimator`:
at sample ``t`` call ``update(u_applied(t-1), y(t), setpoint=w(t))``.

This module does not import rclpy.

References
----------
McIntosh, A.R. (1988), Performance and tuning of adaptive Generalized Predictive Control,
M.Sc. thesis, University of Alberta: 4.5 (ELS), 4.7 (estimator structure), 5.1.5 (estimator),
5.3.2 (Tables 5.5-5.7), 7.2.3 (covariance inflation), 10.1.2.2 (estimation supervisor).

Sripada, N.R. and Fisher, D.G. (1987), Improved least squares identification, Int. J. Control
46(6). The update used here is the constant-trace form reconstructed in the project digest 1.10
(the thesis prints no equations); it has not been checked against the paper itself.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from gpc_ros.core.contracts import ModelEstimate
from gpc_ros.core.poly import Poly, format_poly, max_abs_root

__all__ = [
    'NA_MAX',
    'NB_MAX',
    'NC_MAX',
    'BatchFit',
    'EstimatorConfig',
    'EstimatorState',
    'Identification',
    'RecursiveEstimator',
    'batch_least_squares',
    'identify',
    'regression_data',
    'schur_stable',
]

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


@dataclass(frozen=True, slots=True)
class EstimatorState:
    """Read-only snapshot of a :class:`RecursiveEstimator` (arrays are copies).

    Attributes
    ----------
    theta
        Current (last accepted) θ = [a1..a_na, b0..b_nb, c1..c_nc].
    P
        Current covariance matrix.
    samples
        Calls to ``update`` since the last reset (finite or not).
    updates
        Accepted parameter updates.
    rejections
        Updates rejected by the supervisor.
    invalid_inputs
        Calls with a non-finite ``u`` or ``y``.
    target_trace
        The trace target of the last update (tr_0 times any inflation factor).
    inflation_left
        Samples of covariance inflation still to come.
    hold_left
        Samples without learning still to come after a held input.
    forgetting_bound_active
        The last constant-trace forgetting factor was clamped to ``forgetting_min``.
    """

    theta: FloatArray
    P: FloatArray
    samples: int
    updates: int
    rejections: int
    invalid_inputs: int
    target_trace: float
    inflation_left: int
    hold_left: int
    forgetting_bound_active: bool


class RecursiveEstimator:
    """Constant-trace RLS (or ELS) on the ``Δ/C_e``-filtered CARIMA model, supervised.

    Implements :class:`gpc_ros.core.contracts.Estimator`.

    Parameters
    ----------
    config
        The settings; default :class:`EstimatorConfig()`.

    Notes
    -----
    One update at sample ``t`` (``u = u_applied(t-1)``, ``y = y(t)``)::

        Δy^e(t) = Δy(t) - Σ_i ce_i Δy^e(t-i),  Δu^e(t-1) likewise               (4.7.1)
        ε(t)    = Δy^e(t) - θ(t-1)ᵀ φ(t)                                          (4.5.3)
        g       = P(t-1) φ(t),  K = g / (1 + φᵀ g)
        θ(t)    = θ(t-1) + K ε(t)
        P̄(t)    = P(t-1) - g gᵀ / (1 + φᵀ g)
        μ(t)    = clamp(tr P̄(t) / tr_target(t), forgetting_min, 1)   (digest 1.10 [RECON])
        P(t)    = P̄(t) / μ(t)

    ``P̄`` is computed on the upper triangle and mirrored, so ``P`` is exactly symmetric; the
    conventional (not Joseph, not UD) form is used for speed, and positive definiteness is
    checked through the eigenvalues of ``P`` that also give the reported condition number: an
    update that loses it is rejected (with ``check_finite``). Without excitation ``φ = 0``, so
    ``P̄ = P``, ``μ = 1`` and nothing drifts. In information form
    ``P(t)^-1 = μ(t) [P(t-1)^-1 + φ φᵀ]``: θ(t) is a weighted least-squares estimate (see
    :func:`batch_least_squares`).

    Covariance inflation (7.2.3): ``tr_target = tr_0 x startup_factor`` for the first
    ``startup_samples`` samples and ``x setpoint_factor`` for ``setpoint_samples`` samples after
    each setpoint change, else tr_0. When the target changes, P is rescaled: in the
    constant-trace mode to trace ``tr_target`` (shape kept), in the fixed mode by the ratio of
    the new to the old target.

    Supervisor (thesis 10.1.2.2): a candidate update is checked (non-finite or not positive
    definite, gain sign, stability of A, relative jump, condition number); a rejected update is
    discarded (θ and P stay at the last good values, the data history still advances) and the
    estimate is returned with ``accepted=False`` and a reason naming the check and the value.

    A non-finite ``u`` or ``y`` never reaches θ, P or the filters: it is replaced by its last
    finite value (a hold, which keeps the time alignment of the regressor), the call returns
    the last model with ``accepted=False``, and learning pauses for ``hold_window()`` samples
    because those regression rows contain the substituted increment.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self._config = config if config is not None else EstimatorConfig()
        self.reset()

    # -- public -------------------------------------------------------------------------------

    @property
    def config(self) -> EstimatorConfig:
        """The current settings."""
        return self._config

    @property
    def model(self) -> ModelEstimate:
        """The last returned estimate."""
        return self._last

    @property
    def state(self) -> EstimatorState:
        """A read-only snapshot (copies of θ and P, counters)."""
        return EstimatorState(
            theta=_readonly(self._theta),
            P=_readonly(np.array(self._P, dtype=float)),
            samples=self._samples,
            updates=self._updates,
            rejections=self._rejections,
            invalid_inputs=self._invalid,
            target_trace=self._target if self._target is not None else self._config.trace,
            inflation_left=max(self._config.startup_samples - self._samples, self._sp_left, 0),
            hold_left=self._hold_left,
            forgetting_bound_active=self._bound_active,
        )

    def reset(self) -> None:
        """Back to θ(0), P(0) and an empty data history."""
        cfg = self._config
        n = cfg.n_theta
        self._n = n
        self._theta: list[float] = [float(v) for v in cfg.initial_theta()]
        diag = cfg.initial_P_diagonal()
        self._P: list[list[float]] = [
            [float(diag[i]) if i == j else 0.0 for j in range(n)] for i in range(n)
        ]  # P(0) = diag(P0_diagonal)
        self._ce = list(cfg.C_e)
        self._C_rls = _readonly(self._ce)
        self._ye: list[float] = [0.0] * max(cfg.na, len(self._ce) - 1)  # Δy^e(t-1), ...
        self._ue: list[float] = [0.0] * max(cfg.nb + 1, len(self._ce) - 1)  # Δu^e(t-1), ...
        self._res: list[float] = [0.0] * cfg.nc  # ξ proxy (t-1), ...
        self._y_prev: float | None = None
        self._u_prev: float | None = None
        self._w_prev: float | None = None
        self._samples = 0
        self._updates = 0
        self._rejections = 0
        self._invalid = 0
        self._sp_left = 0
        self._hold_left = 0
        self._target: float | None = None
        self._bound_active = False
        self._hold_window = cfg.hold_window()
        self._condition = self._cond_of(self._P)
        self._since_cond = 0
        self._published: tuple[list[float], FloatArray, FloatArray, FloatArray] = (
            [math.nan],
            self._C_rls,
            self._C_rls,
            self._C_rls,
        )
        self._last = self._estimate(accepted=True, reason='initial estimate', error=0.0, mu=1.0)

    def retune(self, config: EstimatorConfig) -> None:
        """Apply new settings, keeping θ, P and the data history.

        Raises
        ------
        ValueError
            If ``method``, ``na``, ``nb`` or ``nc`` change: the structure of θ changes; build a
            new estimator (or reset with the new config by constructing it) instead.

        Notes
        -----
        A new ``trace`` rescales P to the new target at the next update (the constant-trace
        rule). A new ``C_e`` keeps the filtered history (it was filtered by the old ``C_e``)
        and pauses learning for ``hold_window()`` samples while the filter transient passes.
        ``theta0`` and ``P0_diagonal`` act at the next :meth:`reset`.
        """
        old = self._config
        if config.structure() != old.structure():
            names = ('method', 'na', 'nb', 'nc')
            changed = [
                f'{k}: {a!r} -> {b!r}'
                for k, a, b in zip(names, old.structure(), config.structure(), strict=True)
                if a != b
            ]
            msg = (
                f'retune: changing the model structure ({", ".join(changed)}) is not a retune; '
                'construct a new RecursiveEstimator with the new config'
            )
            raise ValueError(msg)
        self._config = config
        self._hold_window = config.hold_window()
        if list(config.C_e) != self._ce:
            m = len(config.C_e) - 1
            self._ye = (self._ye + [0.0] * m)[: max(config.na, m)]
            self._ue = (self._ue + [0.0] * m)[: max(config.nb + 1, m)]
            self._ce = list(config.C_e)
            self._C_rls = _readonly(self._ce)
            self._hold_left = max(self._hold_left, self._hold_window)
        if self._target is not None and config.trace != old.trace:
            self._target = self._target * config.trace / old.trace  # keep the inflation phase

    def update(self, u: float, y: float, *, setpoint: float | None = None) -> ModelEstimate:
        """One estimator step at sample t.

        Parameters
        ----------
        u
            ``u_applied(t-1)``, the control value held over the last sample.
        y
            ``y(t)``, the measurement now.
        setpoint
            ``w(t)``; a change starts covariance inflation. None (or non-finite): no detection.

        Returns
        -------
        ModelEstimate
            ``A = [1, a1..]``, ``B = [b0..b_nb]``; ``C`` is ``C_e`` for RLS and
            ``C_e C_hat`` (projected inverse-stable) for ELS; ``accepted`` is False when the
            update was rejected or the input was non-finite (the model is then the last good
            one); ``prediction_error`` is the a priori ε(t) of the filtered regression (4.5.3);
            ``trace``, ``forgetting_factor`` (μ(t)) and ``condition`` (of P) describe P(t).
        """
        cfg = self._config
        notes: list[str] = []
        t = self._samples
        self._samples += 1
        # -- setpoint change and trace target (7.2.3) --
        if setpoint is not None:
            w = float(setpoint)
            if not math.isfinite(w):
                notes.append(f'non-finite setpoint {w!r} ignored')
            else:
                if self._w_prev is not None and abs(w - self._w_prev) > cfg.setpoint_threshold:
                    self._sp_left = cfg.setpoint_samples
                self._w_prev = w
        factor = 1.0
        if t < cfg.startup_samples:
            factor = cfg.startup_factor
        if self._sp_left > 0:
            factor = max(factor, cfg.setpoint_factor)
            self._sp_left -= 1
        target = cfg.trace * factor  # tr_target(t)
        # -- input validation: a non-finite value is held, never used --
        u_f, y_f = float(u), float(y)
        bad: list[str] = []
        if not (math.isfinite(u_f) and math.isfinite(y_f)):
            bad = [f'{k}={v!r}' for k, v in (('u', u_f), ('y', y_f)) if not math.isfinite(v)]
            self._invalid += 1
            if (not math.isfinite(u_f) and self._u_prev is None) or (
                not math.isfinite(y_f) and self._y_prev is None
            ):
                reason = f'non-finite input {", ".join(bad)} before any finite sample: ignored'
                return self._repeat(False, reason, 0.0)
            u_f = u_f if math.isfinite(u_f) else float(self._u_prev)  # type: ignore[arg-type]
            y_f = y_f if math.isfinite(y_f) else float(self._y_prev)  # type: ignore[arg-type]
            self._hold_left = self._hold_window + 1  # +1: this sample does not learn either
            notes.insert(0, f'non-finite input {", ".join(bad)}: held at the last finite value')
        if not bad and target != self._target:
            self._rescale(target)
        if self._y_prev is None or self._u_prev is None:
            self._y_prev, self._u_prev = y_f, u_f
            return self._repeat(
                not bad, '; '.join(['first sample: data history started', *notes]), 0.0
            )
        # -- filtered increments (4.7.1) --
        ce = self._ce
        du = u_f - self._u_prev  # Δu(t-1)
        dy = y_f - self._y_prev  # Δy(t)
        self._u_prev, self._y_prev = u_f, y_f
        ue, ye = self._ue, self._ye
        for i in range(1, len(ce)):
            du -= ce[i] * ue[i - 1]  # Δu^e(t-1) = Δu(t-1) - Σ ce_i Δu^e(t-1-i)
            dy -= ce[i] * ye[i - 1]  # Δy^e(t) = Δy(t) - Σ ce_i Δy^e(t-i)
        if ue:
            ue.pop()
            ue.insert(0, du)
        na, nb = cfg.na, cfg.nb
        phi = [-v for v in ye[:na]] + ue[: nb + 1] + self._res  # φ(t) (4.5.2)
        theta = self._theta
        err = dy - sum(map(operator.mul, theta, phi))  # ε(t) = Δy^e(t) - θ(t-1)ᵀφ(t) (4.5.3)
        if ye:
            ye.pop()
            ye.insert(0, dy)
        if self._hold_left > 0:
            self._hold_left -= 1
            self._push_residual(err)
            if bad:
                return self._repeat(False, '; '.join(notes), err)
            notes.insert(0, f'learning paused after a held input ({self._hold_left} more)')
            return self._repeat(True, '; '.join(notes), err)
        n = self._n
        P = self._P
        # -- RLS step --
        g = [sum(map(operator.mul, row, phi)) for row in P]  # g = P(t-1) φ(t)
        denom = 1.0 + sum(map(operator.mul, phi, g))  # 1 + φᵀ P φ
        gain = err / denom
        theta_new = [
            th + gi * gain for th, gi in zip(theta, g, strict=True)
        ]  # θ(t) = θ(t-1) + K ε(t)
        if cfg.forgetting == 'constant_trace':
            tr_bar = sum([P[i][i] for i in range(n)]) - sum(map(operator.mul, g, g)) / denom
            # tr P̄(t) = tr P(t-1) - gᵀg/(1 + φᵀPφ)
            mu_raw = tr_bar / target  # μ(t) = tr P̄(t)/tr_target (digest 1.10)
            mu = min(1.0, max(cfg.forgetting_min, mu_raw))
            bound = mu_raw < cfg.forgetting_min
        else:
            mu, mu_raw, bound = cfg.fixed_forgetting, cfg.fixed_forgetting, False
        inv_mu = 1.0 / mu
        c = inv_mu / denom
        P_new = [
            [pij * inv_mu - gi * gj * c for pij, gj in zip(Pi, g, strict=True)]
            for Pi, gi in zip(P, g, strict=True)
        ]
        # P(t) = [P(t-1) - g gᵀ/(1 + φᵀPφ)]/μ(t); (gi*gj)*c == (gj*gi)*c bitwise, so P(t)
        # is exactly symmetric when P(t-1) is
        # -- supervisor (10.1.2.2) --
        self._since_cond += 1
        # With a condition gate the eigenvalues are needed every update; otherwise the
        # reported condition is refreshed every `condition_every` updates.
        if self._since_cond >= (1 if cfg.max_condition is not None else cfg.condition_every):
            condition = self._cond_of(P_new)
            self._since_cond = 0
        else:
            condition = self._condition
        verdict = self._check(theta_new, P_new, condition, inflated=factor > 1.0)
        if verdict:
            self._rejections += 1
            self._since_cond = cfg.condition_every  # P unchanged: recompute next time
            self._push_residual(err)  # with θ(t) = θ(t-1) both residuals are ε(t)
            notes.insert(0, f'rejected: {verdict}')
            return self._repeat(False, '; '.join(notes), err, mu=mu)
        self._theta, self._P, self._condition = theta_new, P_new, condition
        self._updates += 1
        self._bound_active = bound
        if self._res:
            if cfg.residual == 'a_posteriori':
                self._push_residual(dy - sum(map(operator.mul, theta_new, phi)))  # e(t) (4.5.4)
            else:
                self._push_residual(err)  # ε(t) (4.5.3)
        if bound:
            tr_now = sum(P_new[i][i] for i in range(n))
            notes.append(
                f'forgetting factor at its bound {cfg.forgetting_min:g} (unbounded '
                f'{mu_raw:.4g}): trace {tr_now:.6g} below the target {target:.6g}'
            )
        self._last = self._estimate(
            accepted=True, reason='; '.join(notes) if notes else '', error=err, mu=mu
        )
        return self._last

    # -- internals ----------------------------------------------------------------------------

    def _rescale(self, target: float) -> None:
        """Covariance inflation on/off (7.2.3): rescale P when the trace target changes."""
        P = self._P
        if self._config.forgetting == 'constant_trace':
            scale = target / sum(P[i][i] for i in range(self._n))  # tr P = tr_target, shape kept
        elif self._target is None:
            scale = target / self._config.trace  # fixed forgetting: P(0) x factor
        else:
            scale = target / self._target  # fixed forgetting: ratio of the targets
        self._P = [[v * scale for v in row] for row in P]
        self._condition = self._cond_of(self._P)
        self._target = target

    def _push_residual(self, e: float) -> None:
        if self._res:
            self._res.pop()
            self._res.insert(0, e)

    @staticmethod
    def _cond_of(P: list[list[float]]) -> float:
        try:
            eig = np.linalg.eigvalsh(np.array(P))  # symmetric: real eigenvalues, ascending
        except np.linalg.LinAlgError:
            return math.nan
        lo, hi = float(eig[0]), float(eig[-1])
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0.0:
            return math.inf if not (math.isnan(lo) or math.isnan(hi)) else math.nan
        return hi / lo  # cond_2(P) = λ_max/λ_min for symmetric positive definite P

    def _check(
        self, theta: list[float], P: list[list[float]], condition: float, *, inflated: bool
    ) -> str:
        """Return '' when the candidate update is plausible, else the reason."""
        cfg = self._config
        if cfg.check_finite:
            if not math.isfinite(sum(theta)):  # a nan or inf anywhere makes the sum non-finite
                return f'check_finite: theta not finite {theta!r}'
            if not math.isfinite(sum(map(sum, P))):
                return 'check_finite: P not finite'
            if not (condition >= 1.0 and math.isfinite(condition)):
                return f'check_finite: P not positive definite (cond(P) = {condition!r})'
            if min([P[i][i] for i in range(len(P))]) <= 0.0:
                return 'check_finite: P not positive definite (a diagonal element <= 0)'
        na, nb = cfg.na, cfg.nb
        if cfg.gain_sign:
            A1 = 1.0 + sum(theta[:na])  # A(1)
            B1 = sum(theta[na : na + nb + 1])  # B(1)
            if cfg.gain_check == 'B1' or abs(A1) <= _A1_ZERO:
                value, what = B1, 'B(1)'
            else:
                value, what = B1 / A1, 'static gain B(1)/A(1)'  # K_p = B(1)/A(1)
            sign = (value > 0.0) - (value < 0.0)
            if sign != cfg.gain_sign:
                return (
                    f'gain_sign: {what} = {value:.6g} has sign {sign:+d}, configured '
                    f'{cfg.gain_sign:+d}'
                )
        if cfg.gain_min is not None or cfg.gain_max is not None:
            A1 = 1.0 + sum(theta[:na])  # A(1)
            B1 = sum(theta[na : na + nb + 1])  # B(1)
            if cfg.gain_check == 'B1':
                size, what = abs(B1), '|B(1)|'
            else:
                size = abs(B1 / A1) if abs(A1) > _A1_ZERO else math.inf
                what = '|static gain B(1)/A(1)|'
            lo = cfg.gain_min if cfg.gain_min is not None else 0.0
            hi = cfg.gain_max if cfg.gain_max is not None else math.inf
            if not lo <= size <= hi:
                return f'gain range: {what} = {size:.6g} outside [{lo:g}, {hi:g}]'
        if cfg.require_stable_A and na > 0:
            A = [1.0, *theta[:na]]
            if not schur_stable(A, radius=cfg.stable_radius):
                return (
                    f'require_stable_A: A = {format_poly(np.array(A))} has max |root| '
                    f'{max_abs_root(np.array(A)):.6g} >= {cfg.stable_radius:g}'
                )
        if cfg.max_relative_change is not None and (
            cfg.jump_check_during_inflation or not inflated
        ):
            step = math.sqrt(sum((a - b) ** 2 for a, b in zip(theta, self._theta, strict=True)))
            size = max(math.sqrt(sum(v * v for v in self._theta)), cfg.jump_floor)
            rel = step / size  # |θ(t) - θ(t-1)| / max(|θ(t-1)|, floor)
            if rel > cfg.max_relative_change:
                return (
                    f'max_relative_change: |dtheta|/|theta| = {rel:.6g} > '
                    f'{cfg.max_relative_change:g}'
                )
        if cfg.max_condition is not None and condition > cfg.max_condition:
            return f'max_condition: cond(P) = {condition:.6g} > {cfg.max_condition:g}'
        return ''

    def _repeat(
        self, accepted: bool, reason: str, error: float, *, mu: float = 1.0
    ) -> ModelEstimate:
        """The last good model with new health and reason."""
        last = self._last
        tr = sum(self._P[i][i] for i in range(self._n))
        self._last = ModelEstimate(
            A=last.A,
            B=last.B,
            C=last.C,
            accepted=accepted,
            reason=reason,
            prediction_error=error,
            trace=tr,
            forgetting_factor=mu,
            condition=self._condition,
        )
        return self._last

    def _estimate(self, *, accepted: bool, reason: str, error: float, mu: float) -> ModelEstimate:
        cfg = self._config
        na, nb = cfg.na, cfg.nb
        theta = self._theta
        if theta != self._published[0]:  # new arrays only when θ changed
            C = self._C_rls  # RLS: the noise model of the filtered regression is C_e (4.7.1)
            if cfg.nc:
                C_hat = _project_monic([1.0, *theta[na + nb + 1 :]], cfg.c_max_root)
                C = _readonly(np.convolve(self._C_rls, C_hat))  # ELS noise model C_e C_hat
            A = _readonly([1.0, *theta[:na]])  # A = 1 + a1 q^-1 + ...
            B = _readonly(theta[na : na + nb + 1])  # B = b0 + b1 q^-1 + ...
            self._published = (list(theta), A, B, C)
        _, A, B, C = self._published
        return ModelEstimate(
            A=A,
            B=B,
            C=C,
            accepted=accepted,
            reason=reason,
            prediction_error=error,
            trace=sum([self._P[i][i] for i in range(self._n)]),
            forgetting_factor=mu,
            condition=self._condition,
        )


def _project_monic(c: list[float], radius: float) -> FloatArray:
    """Monic ``c`` with its z-plane roots moved radially to at most ``radius``.

    Roots with ``|z| > radius`` become ``radius z/|z|`` (conjugate pairs stay pairs); the rest
    are kept. Only done when the Schur-Cohn test fails, so the common case costs O(n^2).
    """
    if schur_stable(c, radius=radius):
        return np.array(c, dtype=float)
    z = np.roots(np.array(c, dtype=float))  # ascending q^-1 = descending z (gpc_ros.core.poly)
    big = np.abs(z) > radius
    z[big] = radius * z[big] / np.abs(z[big])
    return np.asarray(np.real(np.poly(z)), dtype=float)


# ---------------------------------------------------------------------------------------------
# Batch least squares over the same regression, and open-loop identification.


def _as_signal(x: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float).ravel()
    if not np.all(np.isfinite(arr)):
        index = int(np.argmin(np.isfinite(arr)))
        msg = f'{name}: must be finite, got {arr[index]!r} at index {index}'
        raise ValueError(msg)
    return arr


def _update_inputs(
    u: npt.ArrayLike, y: npt.ArrayLike, u_previous: float | None
) -> tuple[FloatArray, FloatArray]:
    """The ``(u_applied(t-1), y(t))`` pairs of an open-loop record ``u[t]``, ``y[t]``."""
    u_arr, y_arr = _as_signal(u, 'u'), _as_signal(y, 'y')
    if u_arr.size != y_arr.size or u_arr.size < 2:
        msg = f'u, y: need equal lengths >= 2, got {u_arr.size} and {y_arr.size}'
        raise ValueError(msg)
    first = float(u_arr[0]) if u_previous is None else float(u_previous)
    if not math.isfinite(first):
        msg = f'u_previous: must be finite, got {u_previous!r}'
        raise ValueError(msg)
    return np.concatenate([[first], u_arr[:-1]]), y_arr


def regression_data(
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    config: EstimatorConfig,
    *,
    u_previous: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The filtered regression (4.7.1) of an open-loop record, as :class:`RecursiveEstimator`
    sees it.

    Parameters
    ----------
    u, y
        ``u[t]`` is held over sample t, ``y[t]`` measured at t (the plant ``A y = B u(t-1)``).
    config
        RLS structure (``nc = 0``).
    u_previous
        ``u[-1]``; default ``u[0]`` (no step before the record). Use 0 for a plant from rest.

    Returns
    -------
    Phi, target
        ``Phi[k] = φ(k+1)`` and ``target[k] = Δy^e(k+1)`` for the samples ``t = 1 .. N-1`` (the
        first sample starts the data history); filters start from rest, as the recursion does.
    """

    from scipy import signal  # noqa: PLC0415 - lazy: 0.6 s at import, nodes start faster

    if config.nc:
        msg = f'regression_data: the batch regression needs nc = 0, got nc = {config.nc}'
        raise ValueError(msg)
    ua, ya = _update_inputs(u, y, u_previous)
    ce = np.array(config.C_e)
    due = np.asarray(signal.lfilter([1.0], ce, np.diff(ua)), dtype=float)  # Δu^e = Δu/C_e
    dye = np.asarray(signal.lfilter([1.0], ce, np.diff(ya)), dtype=float)  # Δy^e = Δy/C_e
    m = dye.size
    Phi = np.zeros((m, config.n_theta))
    for i in range(1, config.na + 1):
        Phi[i:, i - 1] = -dye[: m - i]  # -Δy^e(t-i)
    for j in range(config.nb + 1):
        Phi[j:, config.na + j] = due[: m - j]  # Δu^e(t-1-j)
    return Phi, dye


@dataclass(frozen=True, slots=True)
class BatchFit:
    """Result of :func:`batch_least_squares`.

    Attributes
    ----------
    theta
        θ = [a1..a_na, b0..b_nb].
    model
        The same as a :class:`ModelEstimate` (``C`` = ``C_e``; ``condition`` of the stacked
        weighted regressor, squared, i.e. of the normal matrix).
    residual_rms
        Root mean square of the (unweighted) residuals ``Δy^e - Φθ``.
    """

    theta: FloatArray
    model: ModelEstimate
    residual_rms: float


def batch_least_squares(
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    config: EstimatorConfig,
    *,
    u_previous: float | None = None,
    forgetting: npt.ArrayLike | None = None,
    prior: bool = False,
) -> BatchFit:
    """Weighted least squares over the regression of :func:`regression_data`.

    Parameters
    ----------
    u, y, config, u_previous
        As :func:`regression_data`.
    forgetting
        ``λ_k`` per regression row: the information before row k is multiplied by ``λ_k``
        before row k is added, ``R_k = λ_k R_{k-1} + φ_k φ_kᵀ``. Default all ones. The
        recursive estimator corresponds to ``λ_k = μ(t-1)`` of the previous update (1 for the
        first row).
    prior
        Include the prior ``(θ(0), P(0))`` of ``config`` as ``R_0 = P(0)^-1``,
        ``r_0 = P(0)^-1 θ(0)``; then the result equals the recursive estimate exactly (up to
        rounding) whenever the covariance was not rescaled by inflation.

    Returns
    -------
    BatchFit

    Notes
    -----
    Minimises ``Σ_k w_k (Δy^e_k - φ_kᵀθ)^2 + w_0 (θ - θ0)ᵀ P(0)^-1 (θ - θ0)`` with
    ``w_k = Π_{j>k} λ_j`` and ``w_0 = Π_j λ_j``, by ``lstsq`` on the rows scaled by
    ``sqrt(w_k)`` (no normal equations, no inverse; ``P(0)`` is diagonal).
    """
    Phi, target = regression_data(u, y, config, u_previous=u_previous)
    m = target.size
    lam = np.ones(m) if forgetting is None else np.asarray(forgetting, dtype=float).ravel()
    if lam.size != m or not np.all(np.isfinite(lam)) or not np.all(lam > 0):
        msg = f'forgetting: need {m} finite positive factors, got {lam.size} values'
        raise ValueError(msg)
    # w_k = Π_{j=k+1}^{m} λ_j (rows), w_0 = Π_{j=1}^{m} λ_j (prior)
    tail = np.concatenate([np.cumprod(lam[::-1])[::-1][1:], [1.0]])
    w0 = float(np.prod(lam))
    rows = Phi * np.sqrt(tail)[:, None]  # sqrt(w_k) φ_kᵀ
    rhs = target * np.sqrt(tail)  # sqrt(w_k) Δy^e_k
    if prior:
        p0 = config.initial_P_diagonal()
        scale = np.sqrt(w0 / p0)  # sqrt(w_0 P(0)^-1), P(0) diagonal
        rows = np.vstack([np.diag(scale), rows])
        rhs = np.concatenate([scale * config.initial_theta(), rhs])
    theta, _, _, sv = np.linalg.lstsq(rows, rhs, rcond=None)
    theta = np.asarray(theta, dtype=float)
    condition = float((sv[0] / sv[-1]) ** 2) if sv.size and sv[-1] > 0 else math.inf
    na = config.na
    model = ModelEstimate(
        A=_readonly([1.0, *theta[:na]]),
        B=_readonly(theta[na:]),
        C=_readonly(config.C_e),
        condition=condition,
    )
    res = target - Phi @ theta  # Δy^e - Φθ
    return BatchFit(
        theta=_readonly(theta),
        model=model,
        residual_rms=float(np.sqrt(np.mean(res**2))) if m else 0.0,
    )


@dataclass(frozen=True, slots=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    final
        The last estimate.
    estimates
        One :class:`ModelEstimate` per sample.
    theta
        θ after each sample, shape ``(N, n_theta)`` (the last accepted θ).
    state
        The estimator state at the end.
    """

    final: ModelEstimate
    estimates: tuple[ModelEstimate, ...]
    theta: FloatArray
    state: EstimatorState


def identify(
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    config: EstimatorConfig,
    *,
    u_previous: float | None = None,
    setpoint: npt.ArrayLike | None = None,
) -> Identification:
    """Open-loop identification: run :class:`RecursiveEstimator` over a record.

    Parameters
    ----------
    u, y
        ``u[t]`` held over sample t, ``y[t]`` measured at t; call t is
        ``update(u[t-1], y[t])`` with ``u[-1] = u_previous``.
    config
        Estimator settings.
    u_previous
        ``u[-1]``; default ``u[0]``. Use 0 for a plant that starts from rest at zero.
    setpoint
        Optional ``w[t]`` passed to each update (covariance inflation on changes).

    Returns
    -------
    Identification
    """
    ua, ya = _update_inputs(u, y, u_previous)
    w = None if setpoint is None else np.asarray(setpoint, dtype=float).ravel()
    if w is not None and w.size != ya.size:
        msg = f'setpoint: need {ya.size} values, got {w.size}'
        raise ValueError(msg)
    est = RecursiveEstimator(config)
    estimates: list[ModelEstimate] = []
    thetas = np.zeros((ya.size, config.n_theta))
    for t in range(ya.size):
        estimates.append(
            est.update(float(ua[t]), float(ya[t]), setpoint=None if w is None else float(w[t]))
        )
        thetas[t] = est._theta
    thetas.flags.writeable = False
    return Identification(
        final=estimates[-1], estimates=tuple(estimates), theta=thetas, state=est.state
    )

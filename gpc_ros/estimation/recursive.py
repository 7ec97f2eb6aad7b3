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
from dataclasses import dataclass

import numpy as np

from gpc_ros.core.contracts import ModelEstimate
from gpc_ros.core.poly import format_poly, max_abs_root
from gpc_ros.estimation.config import (
    _A1_ZERO,
    EstimatorConfig,
    FloatArray,
    _readonly,
    schur_stable,
)

__all__ = ['EstimatorState', 'RecursiveEstimator']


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

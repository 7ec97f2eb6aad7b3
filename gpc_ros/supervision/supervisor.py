"""Local real-time supervisor: performance tuner and operations supervisor (thesis chapter 10).

Two modules of the local supervisor of Fig. 10.1 live here, ROS-free:

- the **performance supervisor/tuner** (10.2, implemented in the thesis): it measures the
  63 % rise time and the overshoot after every setpoint change and the control-signal
  variance (10.3.2-10.3.3) or the error decay ratio during regulation, and moves one servo
  knob and one regulatory knob by the adjustment law (10.2.2)

      ``t_p(t) = t_p(t-1) ± k [P_m(t) - P_d]/P_d · t_p(t-1)``;

- the **operations supervisor** (10.1.2.1, proposed in the thesis, built here): an instability
  monitor on filtered ``|e|`` and ``|Δu|`` trends, detuning toward the safe end of the knobs,
  a bumpless switch to a backup PI and back, and measurement screening (velocity-limit filter,
  frozen and non-finite values).

Knobs (digest 1.12 table): OH ``N2``; LW ``λ_rel``; DMF and PP the continuous-time root
``τ_p = -T_s/ln p1`` of ``P = 1 - p1 q^-1``; regulatory ``τ_c = -T_s/ln c1`` of
``C_c = (1 - c1 q^-1)^na``. Signs of (10.2.2) [RECON, digest 1.12]: a measured rise time
below its target, an overshoot above its limit and a variance above its target all *increase*
the knob (slower, more detuned loop).

Contract (:mod:`gpc_ros.core.contracts`): ``observe(w(t), y(t), u(t))`` at the end of sample ``t``
returns controller settings changes (a Mapping for ``apply_changes``) that the loop applies
from ``t + 1``. The switch to the backup controller is the change ``{'active': 'backup'}``,
understood by :class:`SupervisedController`, whose ``config`` is the adaptive controller's
config extended by the field ``active``.

References
----------
McIntosh, A.R. (1988), Performance and tuning of adaptive Generalized Predictive Control,
M.Sc. thesis, University of Alberta, chapter 10 (10.1.2.1 operations supervisor, 10.2.1
specifications, 10.2.2 adjustment law, 10.3 simulations, 10.4 stirred tank heater), Appendix A.

Liu, G.P. and Gertler, J. (1987), filtered absolute error as instability indicator (as cited
in 10.1.2.1).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpc_ros.core.poly import Poly
from gpc_ros.supervision.config import (
    Active,
    Mode,
    SupervisorConfig,
    _c_c,
    _root_of_tau,
    _tau_of_root,
    knobs_from_config,
)
from gpc_ros.supervision.measurement_screen import MeasurementScreen
from gpc_ros.supervision.step_response import (
    ServoMeasurement,
    _fit_measures,
    decay_ratio,
    fit_step_response,
    raw_step_measures,
)

__all__ = ['Decision', 'Supervisor', 'SupervisorState']


_HISTORY = 16  # samples of y and u kept for the one-step model prediction


# ------------------------------------------------------------------------------------------
# The supervisor


@dataclass(frozen=True, slots=True)
class Decision:
    """One logged supervisor decision: what, why and the settings changes it commanded."""

    sample: int
    kind: str
    reason: str
    changes: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SupervisorState:
    """Read-only snapshot of :class:`Supervisor`.

    Knobs: ``servo_knob`` (N2 as commanded integer, λ_rel, or τ_p in seconds), its continuous
    value ``servo_value``, ``p1`` (tau_p knob only), ``tau_c_s`` and ``c1``. Measurements:
    ``variance`` S_u² (10.3.3), the last servo measurement, the last decay ratio, the one-step
    prediction RMS. Operations: ``mode``, ``active`` controller, ``returns`` used.
    """

    sample: int
    servo_knob: float
    servo_value: float
    p1: float
    tau_c_s: float
    c1: float
    variance: float
    u_mean: float
    last_servo: ServoMeasurement | None
    last_decay_ratio: float
    prediction_rms: float
    mode: Mode
    active: Active
    returns: int
    n_decisions: int


class Supervisor:
    """Performance tuner (10.2-10.3) and operations supervisor (10.1.2.1) of one loop.

    Parameters
    ----------
    config
        The supervisor settings.
    controller_config
        The controller's configuration at start: the knobs start from its ``n2``, ``lam_rel``
        or ``P``, and ``C_c`` (:func:`knobs_from_config`).

    Notes
    -----
    Per sample (:meth:`observe`): setpoint-change detection and the servo window; the
    exponential filters ``ū(t) = (1-λ_um)u(t) + λ_um ū(t-1)`` (10.3.2) and
    ``S_u²(t) = (1-λ_uv)[u(t) - ū(t)]² + λ_uv S_u²(t-1)`` (10.3.3), S_u² frozen during the
    transient after a setpoint change; the adjustment law (10.2.2) once per setpoint change
    (servo) and every ``regulatory_period`` regulatory samples (regulatory, P_m the mean of
    S_u² over the period); the instability monitor, detuning, backup and return.
    """

    def __init__(self, config: SupervisorConfig, controller_config: Any) -> None:
        self._config = config
        self._initial = knobs_from_config(controller_config, config)
        self.reset()

    # -- settings ----------------------------------------------------------------------------
    @property
    def config(self) -> SupervisorConfig:
        return self._config

    def retune(self, config: SupervisorConfig) -> None:
        """New settings from the next sample on; knobs are re-clamped, history kept."""
        if config.servo_knob != self._config.servo_knob or config.na != self._config.na:
            msg = 'servo_knob, na: structural settings; build a new Supervisor to change them'
            raise ValueError(msg)
        self._config = config
        self._screen.max_rate = config.max_rate
        self._screen.outlier_max_consecutive = config.outlier_max_consecutive
        self._screen.frozen_samples = config.frozen_samples

    def reset(self) -> None:
        """Back to the initial knobs with empty measurements and an empty decision log."""
        cfg = self._config
        self._servo, self._tau_c = self._initial
        self._t = 0
        self._w_prev: float | None = None
        self._u_prev: float | None = None
        self._u_mean = math.nan
        self._var = 0.0
        self._window: list[float] | None = None
        self._window_start = -1
        self._step = (0.0, 0.0)  # (w_old, w_new)
        self._transient_left = 0
        self._reg_count = 0
        self._reg_sum = 0.0
        self._reg_n = 0
        self._last_servo: ServoMeasurement | None = None
        self._servo_log: list[ServoMeasurement] = []
        self._variance_log: list[tuple[int, float]] = []
        self._load: list[float] | None = None
        self._e_fast = 0.0
        self._last_decay = math.nan
        self._decisions: list[Decision] = []
        self._screen = MeasurementScreen(
            max_rate=cfg.max_rate,
            outlier_max_consecutive=cfg.outlier_max_consecutive,
            frozen_samples=cfg.frozen_samples,
        )
        self._screen_bad = False
        # operations
        self._mode: Mode = 'normal'
        self._active: Active = 'adaptive'
        self._block_e: list[float] = []
        self._block_du: list[float] = []
        self._prev_block: tuple[float, float] | None = None
        self._blocks: list[tuple[float, float]] = []
        self._e_fast_m = 0.0
        self._du_fast_m = 0.0
        self._e_slow_m = 0.0
        self._du_slow_m = 0.0
        self._slow_n = 0
        self._level_armed = True
        self._settled = True  # no setpoint response is decaying
        self._last_block_e = 0.0
        self._block_transient = False  # the current block holds setpoint-transient samples
        self._last_block_clean = False  # the last completed block lies outside any transient
        self._detect_level = 0.0
        self._mode_since = 0
        self._returns = 0
        self._returned_at: int | None = None
        self._probation_servo = False
        self._good_model = 0
        self._model: tuple[list[float], list[float]] | None = None
        self._design_stable = True
        self._y_hist: deque[float] = deque(maxlen=_HISTORY)
        self._u_hist: deque[float] = deque(maxlen=_HISTORY)
        self._pred_ms = math.nan

    def reset_screen(self) -> None:
        """Reset only the measurement screen (called by :class:`ScreenedPlant.reset`)."""
        self._screen.reset()

    # -- read-only state -----------------------------------------------------------------------
    @property
    def decisions(self) -> tuple[Decision, ...]:
        """Every decision so far, oldest first (for logging and publishing)."""
        return tuple(self._decisions)

    @property
    def servo_measurements(self) -> tuple[ServoMeasurement, ...]:
        """Every servo measurement so far (also those before ``start_sample``)."""
        return tuple(self._servo_log)

    @property
    def variance_measurements(self) -> tuple[tuple[int, float], ...]:
        """``(sample, mean S_u²)`` of every completed regulatory period."""
        return tuple(self._variance_log)

    @property
    def state(self) -> SupervisorState:
        cfg = self._config
        return SupervisorState(
            sample=self._t,
            servo_knob=self._servo_command(),
            servo_value=self._servo,
            p1=_root_of_tau(self._servo, cfg.sample_time_s)
            if cfg.servo_knob == 'tau_p'
            else math.nan,
            tau_c_s=self._tau_c,
            c1=_root_of_tau(self._tau_c, cfg.sample_time_s),
            variance=self._var,
            u_mean=self._u_mean,
            last_servo=self._last_servo,
            last_decay_ratio=self._last_decay,
            prediction_rms=math.sqrt(self._pred_ms) if self._pred_ms >= 0 else math.nan,
            mode=self._mode,
            active=self._active,
            returns=self._returns,
            n_decisions=len(self._decisions),
        )

    # -- knobs -------------------------------------------------------------------------------
    def _servo_limits(self) -> tuple[float, float]:
        cfg = self._config
        if cfg.servo_knob == 'n2':
            return float(cfg.n2_bounds[0]), float(cfg.n2_bounds[1])
        if cfg.servo_knob == 'lam_rel':
            return cfg.lam_rel_bounds
        ts = cfg.sample_time_s
        return _tau_of_root(cfg.p1_bounds[0], ts), _tau_of_root(cfg.p1_bounds[1], ts)

    def _tau_c_limits(self) -> tuple[float, float]:
        cfg = self._config
        ts = cfg.sample_time_s
        return _tau_of_root(cfg.c1_bounds[0], ts), _tau_of_root(cfg.c1_bounds[1], ts)

    def _servo_command(self) -> float:
        if self._config.servo_knob == 'n2':
            return float(round(self._servo))
        return self._servo

    def _servo_changes(self) -> dict[str, object]:
        cfg = self._config
        if cfg.servo_knob == 'n2':
            n_lo, n_hi = cfg.n2_bounds
            return {'n2': min(max(round(self._servo), n_lo), n_hi)}
        if cfg.servo_knob == 'lam_rel':
            return {'lam_rel': self._servo}
        p1 = _root_of_tau(self._servo, cfg.sample_time_s)
        lo, hi = cfg.p1_bounds
        return {'P': np.array([1.0, -min(max(p1, lo), hi)])}

    def _regulatory_changes(self) -> dict[str, object]:
        cfg = self._config
        c1 = _root_of_tau(self._tau_c, cfg.sample_time_s)
        lo, hi = cfg.c1_bounds
        return {'C_c': _c_c(min(max(c1, lo), hi), cfg.na)}

    def _adjust(self, value: float, limits: tuple[float, float], rel: float) -> float:
        """(10.2.2) with the relative change bounded and the result clamped."""
        cfg = self._config
        rel = min(max(rel, -cfg.max_decrease), cfg.max_increase)
        start = min(max(value, limits[0]), limits[1])  # a knob outside its bounds starts at them
        return min(max(start * (1.0 + rel), limits[0]), limits[1])

    def _log(self, kind: str, reason: str, changes: Mapping[str, object] | None = None) -> None:
        self._decisions.append(Decision(self._t, kind, reason, dict(changes or {})))

    # -- measurement screening ---------------------------------------------------------------
    def check_measurement(self, y: float) -> tuple[bool, str]:
        """Screen the raw ``y(t)`` once per sample (velocity limit, frozen, non-finite).

        Returns ``(ok, reason)``; the loop (or the node) must pass a rejected value on as NaN
        so that the control is held and estimation suspended. Transitions are logged.
        """
        ok, reason = self._screen.check(y)
        if not ok and not self._screen_bad:
            self._log('measurement', f'measurement rejected: {reason}')
        elif ok and self._screen_bad:
            self._log('measurement', f'measurement accepted again {reason}'.strip())
        self._screen_bad = not ok
        return ok, reason

    # -- model (for the return to adaptive control) -------------------------------------------
    def observe_model(self, A: Poly, B: Poly, *, design_stable: bool = True) -> None:
        """The model in use and whether its nominal closed loop is stable.

        :class:`SupervisedController` calls this from ``set_model``; a node calls it on each
        accepted estimate. The one-step prediction error of this model decides when the
        model is good again (return from backup).
        """
        a = np.asarray(A, dtype=float)
        b = np.asarray(B, dtype=float)
        if a.size and b.size and np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
            self._model = (a.tolist(), b.tolist())
        self._design_stable = bool(design_stable)

    def _predict(self, y: float) -> None:
        """Update the filtered squared one-step prediction error of the incremental model.

        ``Δŷ(t) = -Σ a_i Δy(t-i) + Σ b_i Δu(t-1-i)``, ``ε = Δy(t) - Δŷ(t)`` (the model of
        4.5.1 without noise terms; the increments remove the unknown level).
        """
        model = self._model
        ys, us = self._y_hist, self._u_hist
        if model is None or len(ys) < 2:
            return
        a, b = model
        dy = [ys[-1 - i] - ys[-2 - i] for i in range(min(len(a), len(ys) - 1))]
        du = [us[-1 - i] - us[-2 - i] for i in range(min(len(b), len(us) - 1))]
        if len(dy) < len(a) or len(du) < len(b):
            return
        pred = -sum(a[i] * dy[i - 1] for i in range(1, len(a))) + sum(
            b[i] * du[i] for i in range(len(b))
        )
        eps = (y - ys[-1]) - pred
        if not math.isfinite(eps):
            return
        lam = self._config.prediction_forgetting
        sq = eps * eps
        self._pred_ms = sq if math.isnan(self._pred_ms) else lam * self._pred_ms + (1 - lam) * sq

    # -- the step ------------------------------------------------------------------------------
    def observe(self, w: float, y: float, u: float) -> Mapping[str, object] | None:
        """Take ``w(t)``, ``y(t)`` and ``u(t)`` at the end of sample ``t``.

        Returns
        -------
        Mapping or None
            Controller settings changes (``n2``, ``lam_rel`` or ``P``; ``C_c``; ``active``)
            to apply from ``t + 1``; None when nothing changes. Non-finite inputs are skipped.
        """
        t = self._t
        changes: dict[str, object] = {}
        try:
            values = (float(w), float(y), float(u))
        except (TypeError, ValueError):
            values = (math.nan, math.nan, math.nan)
        if all(math.isfinite(v) for v in values):
            self._sample(*values, changes)
        self._t = t + 1
        return changes or None

    def _sample(self, w: float, y: float, u: float, changes: dict[str, object]) -> None:
        cfg = self._config
        t = self._t
        # -- setpoint change: open the servo window and the transient --
        if self._w_prev is not None and abs(w - self._w_prev) > cfg.setpoint_threshold:
            if self._window is not None:
                self._log('servo', 'servo window interrupted by another setpoint change')
            self._step = (self._w_prev, w)
            self._window = []
            self._window_start = t
            self._transient_left = cfg.transient
            self._load = None
            self._settled = not cfg.settle_before_level
            # the trend analyser restarts: the step itself is not a growing error
            self._block_e.clear()
            self._block_du.clear()
            self._prev_block = None
            self._blocks = []
        self._w_prev = w
        # -- prediction error of the model (before y enters the history) --
        if self._u_hist and len(self._u_hist) == len(self._y_hist):
            self._predict(y)
        self._y_hist.append(y)
        self._u_hist.append(u)
        # -- control-signal variance (10.3.2-10.3.3) --
        du = 0.0 if self._u_prev is None else u - self._u_prev
        self._u_prev = u
        if math.isnan(self._u_mean):
            self._u_mean = u
        self._u_mean = (1 - cfg.lambda_um) * u + cfg.lambda_um * self._u_mean  # (10.3.2)
        in_transient = self._transient_left > 0
        if in_transient:
            self._transient_left -= 1
        else:
            dev = u - self._u_mean
            self._var = (1 - cfg.lambda_uv) * dev * dev + cfg.lambda_uv * self._var  # (10.3.3)
        # -- instability monitor --
        e = w - y
        if cfg.monitor and t >= cfg.monitor_start_sample:
            self._monitor(e, du, in_transient, changes)
        tuning = self._mode == 'normal' and t >= cfg.start_sample
        if self._on_probation():
            tuning = False  # probation after a return: keep the safe knobs
        # -- servo window --
        if self._window is not None:
            self._window.append(y)
            if len(self._window) > cfg.servo_window:
                self._servo_measure(tuning, changes)
        # -- regulatory measurement and adjustment --
        if not in_transient and self._window is None:
            self._regulatory(e, tuning, changes)
        # -- return to adaptive control --
        if self._mode == 'backup':
            self._consider_return(changes)

    # -- servo ---------------------------------------------------------------------------------
    def _servo_measure(self, tuning: bool, changes: dict[str, object]) -> None:
        cfg = self._config
        window = np.asarray(self._window, dtype=float)
        self._window = None
        w_old, w_new = self._step
        step = w_new - w_old
        if abs(step) <= max(cfg.min_servo_step, 1e-12):
            return
        k = np.arange(window.size, dtype=float)
        r = (window - w_old) / step
        ts = cfg.sample_time_s
        raw_rise, raw_ov = raw_step_measures(k, r)
        rise, ov, method, rms = raw_rise, raw_ov, 'peak', math.nan
        if cfg.overshoot_method == 'fit':
            fit = fit_step_response(k, r)
            if fit.ok:
                rise, ov = _fit_measures(fit, float(k[-1]))
                method, rms = 'fit', fit.rms
            else:
                method = 'peak (fit failed)'
        meas = ServoMeasurement(
            sample=self._window_start,
            step=step,
            rise_time_s=rise * ts,
            overshoot=ov,
            raw_rise_time_s=raw_rise * ts,
            raw_overshoot=raw_ov,
            method=method,
            fit_rms=rms,
        )
        self._last_servo = meas
        self._servo_log.append(meas)
        self._probation_servo = True
        if tuning and cfg.servo_objective != 'none':
            self._servo_adjust(meas, changes)

    def _servo_adjust(self, meas: ServoMeasurement, changes: dict[str, object]) -> None:
        cfg = self._config
        k = cfg.gain
        k_ov = cfg.gain if cfg.overshoot_gain is None else cfg.overshoot_gain
        window_s = cfg.servo_window * cfg.sample_time_s
        rel: float | None = None
        why = ''
        if cfg.servo_objective == 'rise_time' and cfg.rise_time_target_s is not None:
            # A rise time not reached in the window counts as the window length (a lower
            # bound of the true value): the loop is too slow, the knob decreases.
            rise = min(meas.rise_time_s, window_s) if math.isfinite(meas.rise_time_s) else window_s
            target = cfg.rise_time_target_s
            rel = -k * (rise - target) / target  # (10.2.2), "-": too fast -> increase
            why = f'τ63 = {rise:.4g} s vs target {target:.4g} s'
            lim = cfg.overshoot_limit
            if lim is not None and math.isfinite(meas.overshoot) and meas.overshoot > lim:
                rel_ov = k_ov * (meas.overshoot - lim) / lim  # (10.2.2), "+": overshoot too high
                if rel_ov > rel:
                    rel = rel_ov
                    why = f'overshoot {meas.overshoot:.3g} above the limit {lim:.3g}'
        elif (
            cfg.servo_objective == 'min_rise_time'
            and cfg.overshoot_limit is not None
            and math.isfinite(meas.overshoot)
        ):
            lim = cfg.overshoot_limit
            rel = k_ov * (meas.overshoot - lim) / lim  # (10.2.2), below the limit -> faster
            why = f'overshoot {meas.overshoot:.3g} vs limit {lim:.3g} (fastest response)'
        if rel is None or not math.isfinite(rel):
            return
        before = self._servo_command()
        self._servo = self._adjust(self._servo, self._servo_limits(), rel)
        new = self._servo_changes()
        changes.update(new)
        self._log(
            'servo',
            f'{why} ({meas.method}): {cfg.servo_knob} {before:.4g} -> '
            f'{self._servo_command():.4g} (relative change {rel:+.3g} before bounds)',
            new,
        )

    # -- regulatory ----------------------------------------------------------------------------
    def _regulatory(self, e: float, tuning: bool, changes: dict[str, object]) -> None:
        cfg = self._config
        self._reg_count += 1
        self._reg_sum += self._var
        self._reg_n += 1
        if cfg.regulatory_objective == 'decay_ratio':
            self._load_response(e, tuning, changes)
            return
        if self._reg_count < cfg.regulatory_period:
            return
        mean_var = self._reg_sum / self._reg_n
        self._reg_count, self._reg_sum, self._reg_n = 0, 0.0, 0
        self._variance_log.append((self._t, mean_var))
        target = cfg.variance_target
        if not tuning or cfg.regulatory_objective != 'variance' or target is None:
            return
        rel = cfg.gain * (mean_var - target) / target  # (10.2.2), "+": variance high -> τ_c up
        self._regulatory_adjust(rel, f'mean S_u² = {mean_var:.4g} vs target {target:.4g}', changes)

    def _regulatory_adjust(self, rel: float, why: str, changes: dict[str, object]) -> None:
        if not math.isfinite(rel):
            return
        before = _root_of_tau(self._tau_c, self._config.sample_time_s)
        self._tau_c = self._adjust(self._tau_c, self._tau_c_limits(), rel)
        new = self._regulatory_changes()
        changes.update(new)
        after = _root_of_tau(self._tau_c, self._config.sample_time_s)
        self._log(
            'regulatory', f'{why}: c1 {before:.4g} -> {after:.4g} (τ_c, rel {rel:+.3g})', new
        )

    def _load_response(self, e: float, tuning: bool, changes: dict[str, object]) -> None:
        cfg = self._config
        self._e_fast = 0.5 * abs(e) + 0.5 * self._e_fast
        if self._load is None:
            if cfg.load_threshold is not None and self._e_fast > cfg.load_threshold:
                self._load = [e]
            return
        self._load.append(e)
        if len(self._load) < cfg.load_window:
            return
        ratio = decay_ratio(self._load)
        self._load = None
        self._last_decay = ratio
        target = cfg.decay_ratio_target
        if tuning and target is not None and math.isfinite(ratio):
            rel = cfg.gain * (ratio - target) / target  # "+": too little damping -> detune
            self._regulatory_adjust(
                rel, f'decay ratio {ratio:.3g} vs target {target:.3g}', changes
            )

    # -- operations supervisor -----------------------------------------------------------------
    def _monitor(
        self, e: float, du: float, in_transient: bool, changes: dict[str, object]
    ) -> None:
        """Trend analyser on block means of ``|e|`` and ``|Δu|`` (Gertler and Chang 1986).

        Growth of the block mean by ``growth_ratio`` for ``growth_blocks`` consecutive blocks,
        above the noise floors, is a growing oscillation or a divergence; a setpoint step
        gives one large block followed by smaller ones and does not trigger it.
        """
        cfg = self._config
        t = self._t
        self._block_e.append(abs(e))
        self._block_transient = self._block_transient or in_transient
        self._block_du.append(abs(du))
        alarm = ''
        # two time scales of the filtered |e| and |Δu| (Liu and Gertler 1987b)
        lf, ls = cfg.fast_forgetting, cfg.slow_forgetting
        self._e_fast_m = lf * self._e_fast_m + (1 - lf) * abs(e)
        self._du_fast_m = lf * self._du_fast_m + (1 - lf) * abs(du)
        step = abs(self._step[1] - self._step[0])
        level = ''
        # a stable response keeps |e| within the step plus its overshoot
        bound = cfg.transient_error_factor * step + cfg.error_floor
        if in_transient:
            if abs(e) > bound:
                level = (
                    f'|e| = {abs(e):.4g} beyond {cfg.transient_error_factor:g} x the setpoint '
                    f'step {step:.4g} during its transient'
                )
        else:
            e_ref = max(self._e_slow_m, cfg.error_floor)
            du_ref = max(self._du_slow_m, cfg.du_floor)
            warm = self._slow_n >= 1.0 / (1.0 - cfg.slow_forgetting)
            if warm and self._e_fast_m > cfg.fast_slow_ratio * e_ref:
                level = (
                    f'filtered |e| {self._e_fast_m:.4g} above {cfg.fast_slow_ratio:g} x its '
                    f'slow level {e_ref:.4g}'
                )
            elif warm and self._du_fast_m > cfg.fast_slow_ratio * du_ref:
                level = (
                    f'filtered |Δu| {self._du_fast_m:.4g} above {cfg.fast_slow_ratio:g} x its '
                    f'slow level {du_ref:.4g}'
                )
            if level and not self._settled:
                # Just after a setpoint transient a slow or lightly damped response may still
                # hold |e| well above the noise level: not a burst. Until the filtered levels
                # are first back below their thresholds the transient's bound applies instead.
                level = ''
                if abs(e) > bound:
                    level = (
                        f'|e| = {abs(e):.4g} beyond {cfg.transient_error_factor:g} x the '
                        f'setpoint step {step:.4g} before the response settled'
                    )
            elif not level:
                self._settled = True
            if not level and self._settled:
                # the slow level learns only in settled regulation, not from alarm levels
                self._e_slow_m = ls * self._e_slow_m + (1 - ls) * abs(e)
                self._du_slow_m = ls * self._du_slow_m + (1 - ls) * abs(du)
                self._slow_n += 1
        # level tests fire on the rising edge only, and not while recovering from a detune
        if level and self._level_armed and self._mode == 'normal':
            alarm = level
            self._level_armed = False
        elif not level:
            self._level_armed = True
        if cfg.error_limit is not None and not in_transient and abs(e) > cfg.error_limit:
            alarm = f'|e| = {abs(e):.4g} beyond error_limit {cfg.error_limit:.4g}'
        if len(self._block_e) >= cfg.monitor_block:
            m_e = sum(self._block_e) / len(self._block_e)
            m_du = sum(self._block_du) / len(self._block_du)
            self._block_e.clear()
            self._block_du.clear()
            self._last_block_e = m_e
            self._last_block_clean = not self._block_transient
            self._block_transient = False
            if self._prev_block is not None:
                pe, pdu = self._prev_block
                self._blocks.append((m_e, m_du))
                n_hist = cfg.growth_blocks + 1
                del self._blocks[:-n_hist]
                if not alarm and len(self._blocks) == n_hist:
                    for i, floor in ((0, cfg.error_floor), (1, cfg.du_floor)):
                        seq = [b[i] for b in self._blocks]
                        grew = all(
                            b > floor and b > cfg.growth_ratio * a
                            for a, b in itertools.pairwise(seq)
                        )
                        if grew:
                            which = '|e|' if i == 0 else '|Δu|'
                            alarm = (
                                f'{which} block means grew x{cfg.growth_ratio:g} or more for '
                                f'{cfg.growth_blocks} blocks in a row (|e| {pe:.3g} -> '
                                f'{m_e:.3g}, |Δu| {pdu:.3g} -> {m_du:.3g})'
                            )
                            break
            else:
                self._blocks = [(m_e, m_du)]
            self._prev_block = (m_e, m_du)
        worse = cfg.growth_ratio**cfg.growth_blocks * self._detect_level
        # a block holding samples of a setpoint transient measures the step, not a growth
        recovering = self._mode == 'recovering' and self._last_block_clean
        if not alarm and recovering and self._last_block_e > worse:
            alarm = (
                f'block mean |e| {self._last_block_e:.3g} grew beyond '
                f'x{worse / self._detect_level:.3g} its level at detection while recovering'
            )
        if alarm:
            self._blocks = []
            self._on_instability(alarm, changes)
        elif self._mode == 'recovering' and t - self._mode_since >= cfg.recovery_samples:
            last = self._last_block_e
            if last <= max(cfg.restore_ratio * self._detect_level, cfg.error_floor):
                self._set_mode('normal')
                self._log(
                    'recovered',
                    f'stable after detuning: block mean |e| {last:.3g} '
                    f'(at detection {self._detect_level:.3g})',
                )
            elif cfg.detune_step is not None and not self._at_safe_end():
                self._log(
                    'instability',
                    f'not recovered within {cfg.recovery_samples} samples (block mean |e| '
                    f'{last:.3g}, at detection {self._detect_level:.3g}): detune further',
                )
                self._detune(changes)
            else:
                self._escalate(
                    f'detuning did not restore stability within {cfg.recovery_samples} '
                    f'samples (block mean |e| {last:.3g}, at detection {self._detect_level:.3g})',
                    changes,
                )

    def _set_mode(self, mode: Mode) -> None:
        self._mode = mode
        self._mode_since = self._t
        self._window = None  # a servo window spanning a mode change is not representative
        self._reg_count, self._reg_sum, self._reg_n = 0, 0.0, 0

    def _on_instability(self, why: str, changes: dict[str, object]) -> None:
        cfg = self._config
        self._detect_level = max(self._last_block_e, cfg.error_floor)
        self._log('instability', why)
        if self._mode == 'backup':
            self._log('alarm', 'instability under the backup controller: operator attention')
            return
        if self._on_probation():
            self._escalate('instability persists after detuning', changes)
            return
        if self._mode == 'recovering' and (cfg.detune_step is None or self._at_safe_end()):
            self._escalate('instability persists after detuning', changes)
            return
        self._detune(changes)

    def _at_safe_end(self) -> bool:
        """The servo knob (and c1, if detuned too) at the safe end of its bounds."""
        cfg = self._config
        servo_hi = self._servo_limits()[1]
        at = self._servo >= servo_hi * (1.0 - 1e-9)
        if cfg.servo_knob == 'n2':
            at = round(self._servo) >= cfg.n2_bounds[1]
        if cfg.detune_regulatory:
            at = at and self._tau_c >= self._tau_c_limits()[1] * (1.0 - 1e-9)
        return bool(at)

    def _detune(self, changes: dict[str, object]) -> None:
        """Move the knobs to (or one ``detune_step`` toward) their safe ends; mode recovering.

        The safe end: large N2 (Appendix A: OH tends to mean-level control), large λ_rel,
        slow P (10.1.2.1), c1 toward its upper bound.
        """
        cfg = self._config
        servo_hi, tau_c_hi = self._servo_limits()[1], self._tau_c_limits()[1]
        if cfg.detune_step is None:
            self._servo, how = servo_hi, 'to the safe end'
            if cfg.detune_regulatory:
                self._tau_c = tau_c_hi
        else:
            start = min(max(self._servo, self._servo_limits()[0]), servo_hi)
            servo = start * (1.0 + cfg.detune_step)
            if cfg.servo_knob == 'n2':
                servo = max(servo, round(start) + 1.0)
            self._servo = min(servo, servo_hi)
            if cfg.detune_regulatory:
                tau_c = min(max(self._tau_c, self._tau_c_limits()[0]), tau_c_hi)
                self._tau_c = min(tau_c * (1.0 + cfg.detune_step), tau_c_hi)
            how = f'one step (x{1.0 + cfg.detune_step:g}) toward the safe end'
        new = self._servo_changes()
        if cfg.detune_regulatory:
            new.update(self._regulatory_changes())
        changes.update(new)
        self._set_mode('recovering')
        self._log('detune', f'detuned {how} of the knobs ({cfg.servo_knob}, c1)', new)

    def _on_probation(self) -> bool:
        """After a return: until ``return_samples`` passed and a setpoint response was seen."""
        if self._returned_at is None:
            return False
        if self._t - self._returned_at >= self._config.return_samples and self._probation_servo:
            self._returned_at = None
            self._log('return', 'probation passed: the return to adaptive control is confirmed')
            return False
        return True

    def _escalate(self, why: str, changes: dict[str, object]) -> None:
        cfg = self._config
        if self._on_probation():
            self._returns += 1  # a failed return counts against max_returns
        self._returned_at = None
        if not cfg.backup:
            self._set_mode('normal')
            self._log('alarm', f'{why}; no backup controller configured: operator attention')
            return
        self._active = 'backup'
        self._set_mode('backup')
        self._good_model = 0
        changes['active'] = 'backup'
        self._log('backup', f'{why}: switched to the backup PI (bumpless)', {'active': 'backup'})

    def _consider_return(self, changes: dict[str, object]) -> None:
        cfg = self._config
        if self._returns >= cfg.max_returns:
            return
        rms = math.sqrt(self._pred_ms) if self._pred_ms >= 0 else math.nan
        good = self._design_stable and math.isfinite(rms) and rms < cfg.return_prediction_rms
        self._good_model = self._good_model + 1 if good else 0
        if self._good_model < cfg.return_samples:
            return
        self._active = 'adaptive'
        self._set_mode('normal')
        self._returned_at = self._t
        self._probation_servo = False
        self._good_model = 0
        self._blocks = []
        self._prev_block = None
        changes['active'] = 'adaptive'
        self._log(
            'return',
            f'model good for {cfg.return_samples} samples (prediction RMS {rms:.3g} < '
            f'{cfg.return_prediction_rms:.3g}, design stable): back to adaptive control',
            {'active': 'adaptive'},
        )

"""The performance tuner of the local supervisor (thesis 10.2, implemented in the thesis).

:class:`PerformanceTuner` holds the two knobs, their measurements and the decision log: it
measures the 63 % rise time and the overshoot after every setpoint change and the
control-signal variance (10.3.2-10.3.3) or the error decay ratio during regulation, and moves
one servo knob and one regulatory knob by the adjustment law (10.2.2)
``t_p(t) = t_p(t-1) ± k [P_m(t) - P_d]/P_d · t_p(t-1)``, holding the servo knob at the end of
its reachable range when the target is out of reach (:mod:`gpc_ros.supervision.reach`). Knobs
(digest 1.12 table): OH ``N2``; LW ``λ_rel``; DMF and PP the continuous-time root
``τ_p = -T_s/ln p1`` of ``P = 1 - p1 q^-1``; regulatory ``τ_c = -T_s/ln c1`` of
``C_c = (1 - c1 q^-1)^na``. Signs of (10.2.2) [RECON, digest 1.12]: a measured rise time below
its target, an overshoot above its limit and a variance above its target all *increase* the
knob (slower, more detuned loop). It is the base the operations supervisor
(:mod:`gpc_ros.supervision.operations`) extends and :class:`gpc_ros.supervision.supervisor.
Supervisor` drives sample by sample (the sample counter, the model and the settings are set
there). ROS-free; may import ``gpc_ros.core`` and the supervision modules ``config``,
``step_response`` and ``reach`` (so ``gpc_ros.control``), never ``operations`` or
``supervisor``.

References
----------
McIntosh, A.R. (1988), Performance and tuning of adaptive Generalized Predictive Control,
M.Sc. thesis, University of Alberta, chapter 10 (10.2.1 specifications, 10.2.2 adjustment law,
10.3 simulations), Appendix A.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpc_ros.supervision import reach
from gpc_ros.supervision.config import (
    SupervisorConfig,
    _c_c,
    _root_of_tau,
    _tau_of_root,
)
from gpc_ros.supervision.step_response import (
    ServoMeasurement,
    _fit_measures,
    decay_ratio,
    fit_step_response,
    raw_step_measures,
)

__all__ = ['Decision', 'PerformanceTuner']


@dataclass(frozen=True, slots=True)
class Decision:
    """One logged supervisor decision: what, why and the settings changes it commanded."""

    sample: int
    kind: str
    reason: str
    changes: Mapping[str, object] = field(default_factory=dict)


class PerformanceTuner:
    """The knobs, their measurements and the adjustment law (10.2-10.3) of one loop.

    Not used alone: :class:`gpc_ros.supervision.supervisor.Supervisor` sets the settings, the
    sample counter and the model, calls :meth:`_reset_tuner` from its ``reset`` and, per
    sample, :meth:`_servo_measure` when a servo window is full and :meth:`_regulatory` in
    regulation; the operations supervisor moves the same knobs when it detunes.
    """

    # set by the Supervisor (settings, knobs at start, the current sample t, the model in use)
    _config: SupervisorConfig
    _controller_config: Any
    _initial: tuple[float, float]
    _t: int
    _model: tuple[list[float], list[float]] | None

    def _reset_tuner(self) -> None:
        """The initial knobs, empty measurements and an empty decision log."""
        self._servo, self._tau_c = self._initial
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
        self._out_of_reach: str | None = None  # the last 'target out of reach' decision
        self._c1_held: str | None = None  # the bound of c1 a regulatory target is held at

    @property
    def servo_measurements(self) -> tuple[ServoMeasurement, ...]:
        """Every servo measurement so far (also those before ``start_sample``)."""
        return tuple(self._servo_log)

    @property
    def variance_measurements(self) -> tuple[tuple[int, float], ...]:
        """``(sample, mean S_u²)`` of every completed regulatory period."""
        return tuple(self._variance_log)

    # -- knobs -------------------------------------------------------------------------------
    def _n2_floor(self) -> int:
        """Lowest N2: ``max(n2_bounds low, N_min of 4.2.6, dead time + 1)`` on the model."""
        low = self._config.n2_bounds[0]
        if self._model is None:
            return low
        a, b = self._model
        return min(reach.n2_floor(np.array(a), np.array(b), low), self._config.n2_bounds[1])

    def knob_range(self) -> reach.KnobRange | None:
        """The servo knob's reachable rise times on the current model (OH only), or None.

        None without a model (:meth:`observe_model`), for other knobs, or when the
        controller's config is not a GPC config the range can be designed with.
        """
        cfg = self._config
        if cfg.servo_knob != 'n2' or self._model is None:
            return None
        if not all(hasattr(self._controller_config, f) for f in ('n1', 'nu', 'lam', 'C_c')):
            return None
        a, b = self._model
        try:
            return reach.oh_range(
                np.array(a), np.array(b), self._controller_config, cfg.n2_bounds, cfg.sample_time_s
            )
        except (ValueError, TypeError, np.linalg.LinAlgError):
            return None

    def _servo_limits(self) -> tuple[float, float]:
        cfg = self._config
        if cfg.servo_knob == 'n2':
            return float(self._n2_floor()), float(cfg.n2_bounds[1])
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
            n_lo, n_hi = self._n2_floor(), cfg.n2_bounds[1]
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

    # -- servo ---------------------------------------------------------------------------------
    def _servo_measure(self, tuning: bool, changes: dict[str, object]) -> ServoMeasurement | None:
        """Measure the full servo window (10.2.1), adjust the servo knob; None: no step."""
        cfg = self._config
        window = np.asarray(self._window, dtype=float)
        self._window = None
        w_old, w_new = self._step
        step = w_new - w_old
        if abs(step) <= max(cfg.min_servo_step, 1e-12):
            return None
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
        if tuning and cfg.servo_objective != 'none':
            self._servo_adjust(meas, changes)
        return meas

    def _servo_adjust(self, meas: ServoMeasurement, changes: dict[str, object]) -> None:
        cfg = self._config
        k = cfg.gain
        k_ov = cfg.gain if cfg.overshoot_gain is None else cfg.overshoot_gain
        window_s = cfg.window * cfg.sample_time_s
        rel: float | None = None
        why = ''
        rise = math.nan
        overshoot_high = False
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
                    overshoot_high = True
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
        proposed = self._adjust(self._servo, self._servo_limits(), rel)
        held = None
        if cfg.rise_time_target_s is not None and math.isfinite(rise) and not overshoot_high:
            held = self._out_of_reach_end(cfg.rise_time_target_s, rise, proposed)
        if held is not None:
            self._servo, reach_why = held
            new = self._servo_changes()
            if reach_why != self._out_of_reach or self._servo_command() != before:
                changes.update(new)
                self._log('servo', f'{reach_why} (measured τ63 {rise:.4g} s)', new)
            self._out_of_reach = reach_why
            return
        self._out_of_reach = None
        self._servo = proposed
        new = self._servo_changes()
        changes.update(new)
        self._log(
            'servo',
            f'{why} ({meas.method}): {cfg.servo_knob} {before:.4g} -> '
            f'{self._servo_command():.4g} (relative change {rel:+.3g} before bounds)',
            new,
        )

    def _out_of_reach_end(
        self, target_s: float, rise_s: float, proposed: float
    ) -> tuple[float, str] | None:
        """``(held knob, decision)`` when the law would walk the knob past the end of its range.

        The range is that of the current model (:meth:`knob_range`, OH only); the target is
        out of reach when it lies outside it and the model explains the measurement
        (:meth:`gpc_ros.supervision.reach.KnobRange.hold`). The knob is then held at the
        nearest end instead of following (10.2.2) beyond it: a proposal that stays inside the
        range is left to the law (an immature early model is thus never enforced), and an
        overshoot above its limit still detunes (the caller skips this then).
        """
        span = self.knob_range()
        held = None if span is None else span.hold(target_s, rise_s)
        if held is None or span is None:
            return None
        value, why = held
        beyond_slow = value == span.slow_knob and proposed >= value
        beyond_fast = value == span.fast_knob and proposed <= value
        return (value, why) if beyond_slow or beyond_fast else None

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
        lo, hi = self._tau_c_limits()
        # at a bound the law left it at (a knob that starts outside its bounds is moved in)
        side = 'upper' if rel > 0 and self._tau_c == hi else None
        side = 'lower' if rel < 0 and self._tau_c == lo else side
        if side is not None:
            # c1 at the end of c1_bounds (10.2.2.2: c1 <= 0.95) and the law pushing past it:
            # the target is out of the regulatory knob's reach. Said (and c1 commanded at the
            # bound, as a servo knob held at its end is) once per stay at the bound.
            if side != self._c1_held:
                new = self._regulatory_changes()
                changes.update(new)
                self._log(
                    'regulatory',
                    f'target out of reach: {why} with c1 at its {side} bound {before:.4g} '
                    '(c1_bounds); holding c1',
                    new,
                )
            self._c1_held = side
            return
        self._c1_held = None
        self._tau_c = self._adjust(self._tau_c, (lo, hi), rel)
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

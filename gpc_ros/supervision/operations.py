"""The operations supervisor of the local supervisor (thesis 10.1.2.1, proposed there, built here).

:class:`OperationsSupervisor` extends the performance tuner
(:class:`gpc_ros.supervision.tuner.PerformanceTuner`) by what keeps the loop safe: an
instability monitor on filtered ``|e|`` and ``|Δu|`` trends (two time scales, Liu and Gertler
1987, and the growth of block means, Gertler and Chang 1986) above noise floors measured on the
loop (:mod:`gpc_ros.supervision.noise_floor`), detuning of the tuner's knobs toward their safe
ends, the bumpless switch to a backup PI (the settings change ``{'active': 'backup'}``) and the
return to adaptive control once the one-step prediction error of the model in use is small
again, with a probation after it. :class:`gpc_ros.supervision.supervisor.Supervisor` drives it
sample by sample. ROS-free; may import ``gpc_ros.core`` and the supervision modules ``config``,
``noise_floor`` and ``tuner``, never ``supervisor``.

References
----------
McIntosh, A.R. (1988), Performance and tuning of adaptive Generalized Predictive Control,
M.Sc. thesis, University of Alberta, 10.1.2.1 (operations supervisor), Appendix A.

Liu, G.P. and Gertler, J. (1987), filtered absolute error as instability indicator (as cited
in 10.1.2.1).
"""

from __future__ import annotations

import itertools
import math
from collections import deque

from gpc_ros.supervision.config import Active, Mode
from gpc_ros.supervision.noise_floor import NoiseLevel, block_probability
from gpc_ros.supervision.tuner import PerformanceTuner

__all__ = ['OperationsSupervisor']


_HISTORY = 16  # samples of y and u kept for the one-step model prediction


class OperationsSupervisor(PerformanceTuner):
    """Instability monitor, detuning, backup and return (10.1.2.1) on top of the tuner.

    Not used alone: :class:`gpc_ros.supervision.supervisor.Supervisor` calls
    :meth:`_reset_operations` from its ``reset`` and, per sample, :meth:`_predict`,
    :meth:`_monitor` and (under the backup) :meth:`_consider_return`.
    """

    def _reset_operations(self) -> None:
        """Normal mode under the adaptive controller, an empty trend and unmeasured noise."""
        cfg = self._config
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
        self._disturbed = False  # a disturbance event's response has not settled yet
        self._disturbance_left = 0  # samples after a disturbance event before it may settle
        self._last_block_e = 0.0
        self._noise_e = NoiseLevel()
        self._noise_du = NoiseLevel()
        self._floors = (cfg.error_floor, cfg.du_floor)
        self._block_level = False  # a level alarm condition held in the current block
        self._pending_noise: deque[tuple[list[float], list[float]]] = deque()
        self._block_transient = False  # the current block holds setpoint-transient samples
        self._last_block_clean = False  # the last completed block lies outside any transient
        self._detect_level = 0.0
        self._mode_since = 0
        self._returns = 0
        self._returned_at: int | None = None
        self._probation_servo = False
        self._good_model = 0
        self._design_stable = True
        self._y_hist: deque[float] = deque(maxlen=_HISTORY)
        self._u_hist: deque[float] = deque(maxlen=_HISTORY)
        self._pred_ms = math.nan

    @property
    def monitor_floors(self) -> tuple[float, float]:
        """The floors of ``|e|`` and ``|Δu|`` block means in use (measured or configured)."""
        return self._floors

    @property
    def measured_noise(self) -> tuple[float, float, int]:
        """``(σ of e, σ of Δu, samples)`` measured in settled regulation."""
        return self._noise_e.sigma, self._noise_du.sigma, self._noise_e.samples

    def note_disturbance(self) -> None:
        """A scenario disturbance event (a load step): the trend analyser restarts.

        As after a setpoint step, the block history is cleared and the level test waits
        until the response has settled; the noise floors learn nothing until then. Unlike a
        setpoint step, the event shows in ``e`` only once the plant responds (a sample or
        more later, through its dead time and lag), so the response counts as settled no
        sooner than ``transient`` samples (the servo window) after the event: settled at
        once, the level test armed again before the response came and took the load
        response for a burst (Process C, load steps of 0.1: 9-10 instability decisions in an
        hour of a stable loop, 0 with the hold).
        """
        self._restart_trend()
        self._settled = False
        self._disturbed = True
        self._block_transient = True
        self._disturbance_left = self._config.transient

    def _restart_trend(self) -> None:
        self._block_e.clear()
        self._block_du.clear()
        self._prev_block = None
        self._blocks = []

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
        holding = self._disturbance_left > 0  # a disturbance event's response still to come
        if holding:
            self._disturbance_left -= 1
        # two time scales of the filtered |e| and |Δu| (Liu and Gertler 1987b)
        lf, ls = cfg.fast_forgetting, cfg.slow_forgetting
        self._e_fast_m = lf * self._e_fast_m + (1 - lf) * abs(e)
        self._du_fast_m = lf * self._du_fast_m + (1 - lf) * abs(du)
        step = abs(self._step[1] - self._step[0])
        level = ''
        e_floor, du_floor = self._floors
        # a stable response keeps |e| within the step plus its overshoot
        bound = cfg.transient_error_factor * step + e_floor
        if in_transient:
            if abs(e) > bound:
                level = (
                    f'|e| = {abs(e):.4g} beyond {cfg.transient_error_factor:g} x the setpoint '
                    f'step {step:.4g} during its transient'
                )
        else:
            e_ref = max(self._e_slow_m, e_floor)
            du_ref = max(self._du_slow_m, du_floor)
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
                # are first back below their thresholds the transient's bound applies instead
                # (after a disturbance event, whose size is unknown, no bound).
                level = ''
                if abs(e) > bound and not self._disturbed:
                    level = (
                        f'|e| = {abs(e):.4g} beyond {cfg.transient_error_factor:g} x the '
                        f'setpoint step {step:.4g} before the response settled'
                    )
            elif not level and not holding:
                self._settled = True
                self._disturbed = False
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
        self._block_level = self._block_level or bool(level) or not self._settled
        if cfg.error_limit is not None and not in_transient and abs(e) > cfg.error_limit:
            alarm = f'|e| = {abs(e):.4g} beyond error_limit {cfg.error_limit:.4g}'
        if len(self._block_e) >= cfg.monitor_block:
            m_e = sum(self._block_e) / len(self._block_e)
            m_du = sum(self._block_du) / len(self._block_du)
            if not (self._block_transient or self._block_level) and self._mode == 'normal':
                self._pending_noise.append((list(self._block_e), list(self._block_du)))
                if len(self._pending_noise) > cfg.growth_blocks + 1:
                    self._learn_noise(*self._pending_noise.popleft())
                elif self._noise_e.samples == 0:
                    self._provisional_floors()
            self._block_e.clear()
            self._block_du.clear()
            self._last_block_e = m_e
            self._last_block_clean = not self._block_transient
            self._block_transient = False
            self._block_level = False
            if self._prev_block is not None:
                pe, pdu = self._prev_block
                self._blocks.append((m_e, m_du))
                n_hist = cfg.growth_blocks + 1
                del self._blocks[:-n_hist]
                if not alarm and len(self._blocks) == n_hist:
                    for i, floor in ((0, e_floor), (1, du_floor)):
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
                                f'{m_e:.3g}, |Δu| {pdu:.3g} -> {m_du:.3g}; floors |e| '
                                f'{e_floor:.3g}, |Δu| {du_floor:.3g})'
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
            self._pending_noise.clear()
            self._on_instability(alarm, changes)
        elif self._mode == 'recovering' and t - self._mode_since >= cfg.recovery_samples:
            last = self._last_block_e
            if last <= max(cfg.restore_ratio * self._detect_level, e_floor):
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

    def _learn_noise(self, block_e: list[float], block_du: list[float]) -> None:
        """Add a settled block to the noise measurements and update the floors in use.

        A block is learned only once ``growth_blocks + 1`` later blocks have passed without
        an alarm (an alarm drops the blocks still waiting): a growing oscillation is never
        learned as noise before the growth test has had its chance to see it.
        """
        self._noise_e.add_block(block_e)
        self._noise_du.add_block(block_du)
        self._update_floors(self._noise_e, self._noise_du)

    def _provisional_floors(self) -> None:
        """Before any block is learned: the floors of the first settled block alone.

        One block of ``n`` samples gives the upper confidence bound of σ a large factor
        (``sqrt(n/χ²_n(p_block))``, about 6 for n = 8 at p_block = 2e-7): safe against noise,
        and 0 on a noise-free loop (Rohrs' example), whose growth is then seen at once.
        """
        first_e, first_du = self._pending_noise[0]
        level_e, level_du = NoiseLevel(), NoiseLevel()
        level_e.add_block(first_e)
        level_du.add_block(first_du)
        self._update_floors(level_e, level_du)

    def _update_floors(self, level_e: NoiseLevel, level_du: NoiseLevel) -> None:
        cfg = self._config
        if cfg.false_alarm_per_hour is None:
            return
        n = cfg.monitor_block
        p = block_probability(cfg.false_alarm_per_hour, n, cfg.sample_time_s)
        e_floor = level_e.floor(n, p)
        du_floor = level_du.floor(n, p)
        self._floors = (
            cfg.error_floor if e_floor is None else max(cfg.error_floor, e_floor),
            cfg.du_floor if du_floor is None else max(cfg.du_floor, du_floor),
        )

    def _set_mode(self, mode: Mode) -> None:
        self._mode = mode
        self._mode_since = self._t
        self._window = None  # a servo window spanning a mode change is not representative
        self._reg_count, self._reg_sum, self._reg_n = 0, 0.0, 0

    def _on_instability(self, why: str, changes: dict[str, object]) -> None:
        cfg = self._config
        self._detect_level = max(self._last_block_e, self._floors[0])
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

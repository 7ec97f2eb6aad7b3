"""The supervisor's configuration (thesis chapter 10): :class:`SupervisorConfig`, the
specifications and knobs of the performance tuner and the operations supervisor, and the
knob conversions (``τ = -T_s/ln r``, 10.3.1) between a controller config and the knobs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np

from gpc_ros.core.poly import Poly
from gpc_ros.supervision.step_response import DEFAULT_STEP_MEASURE, StepMeasure

__all__ = [
    'RegulatoryObjective',
    'ServoKnob',
    'ServoObjective',
    'SupervisorConfig',
    'knobs_from_config',
]

ServoKnob = Literal['n2', 'lam_rel', 'tau_p']
ServoObjective = Literal['rise_time', 'min_rise_time', 'none']
RegulatoryObjective = Literal['variance', 'decay_ratio', 'none']
OvershootMethod = StepMeasure
Mode = Literal['normal', 'recovering', 'backup']
Active = Literal['adaptive', 'backup']

# ------------------------------------------------------------------------------------------
# Configuration


SERVO_WINDOW = 20
"""The default servo window, samples (the thesis' simulations: 20 samples, L3943)."""

MIN_SERVO_WINDOW = 3
"""The shortest servo window a second-order step-response fit can use."""

WINDOW_PER_TARGET = 2.0
"""The derived servo window spans this many rise-time targets: a first-order response has
risen to 86 % at twice its 63 % time, so the window measures rise times up to twice the
target (a slower response counts as the window's length, 10.2.2 then tightens the knob)."""


@dataclass(frozen=True)
class SupervisorConfig:
    """Settings of :class:`Supervisor`; validated on construction, retuned with ``replace``.

    Times are in samples unless the name ends in ``_s`` (seconds, with ``sample_time_s``).

    Attributes
    ----------
    sample_time_s
        Sample time T_s; converts the continuous-time roots τ = -T_s/ln r (10.3.1).
    servo_knob
        ``'n2'`` (GPC-OH), ``'lam_rel'`` (GPC-LW) or ``'tau_p'`` (GPC-DMF and PP, first-order
        ``P = 1 - p1 q^-1``), table of 10.2.2.1.
    servo_objective
        ``'rise_time'``: reach ``rise_time_target_s`` (optional ``overshoot_limit``);
        ``'min_rise_time'``: fastest response with overshoot at ``overshoot_limit`` (10.2.1.1,
        EXACT-like); ``'none'``: servo knob fixed.
    rise_time_target_s
        Target 63 % rise time (closed-loop time constant) in seconds.
    overshoot_limit
        Maximum overshoot as a fraction of the setpoint step (0.2 = 20 %).
    regulatory_objective
        ``'variance'`` (S_u² of 10.3.3 at ``variance_target``), ``'decay_ratio'`` (error
        damping after load steps at ``decay_ratio_target``) or ``'none'``.
    variance_target, decay_ratio_target
        Regulatory targets P_d.
    na
        Order of ``C_c = (1 - c1 q^-1)^na`` (1.11).
    gain
        k of (10.2.2), default 1.
    overshoot_gain
        k of (10.2.2) for the overshoot terms; None: ``gain``. The overshoot of a loop near
        its 20 % point changes by about 1 per unit relative change of the knob (Process C
        with a first-order model: 0 at N2 = 11, 0.2 at N2 = 9), so the relative error
        ``(P_m - P_d)/P_d`` is multiplied by about 5 on its way round the tuning loop: with
        k = 1 every adjustment overshoots the fixed point four times over and the knob
        oscillates with growing amplitude into the unstable region. A gain below
        ``2 P_d/|∂P_m/∂ln t_p|`` (0.4 there) makes the iteration converge.
    max_increase, max_decrease
        Bounds on one relative change ``(t_p(t) - t_p(t-1))/t_p(t-1)`` of (10.2.3): at most
        ``+max_increase`` and at least ``-max_decrease``. (10.2.2) with k = 1 sends a knob to
        0 when the measured overshoot is 0 (``min_rise_time``) or the rise time is twice its
        target, so a decrease (tightening) is bounded by default (0.5: at most halved); an
        increase (detuning, the safe direction) is not (inf), as in the thesis.
    start_sample
        The tuner adjusts from this sample on (100 in simulation, 500 s/T_s experiments).
    servo_window
        Samples observed after a setpoint change before the servo measurement (20 simulated,
        100 s experiments). 0 (default): :data:`SERVO_WINDOW` samples, or longer when the
        rise-time target asks for it (:attr:`window`: at least
        :data:`WINDOW_PER_TARGET` times ``rise_time_target_s``). An explicit window no
        longer than the rise-time target is refused: the tuner caps a rise time at its
        window (a response still rising counts as the window's length), so no measurement
        could reach the target.
    transient_samples
        Samples after a setpoint change excluded from the variance and from the regulatory
        time (10.3, 10.4); None: the servo window (:attr:`window`).
    min_servo_step
        Setpoint steps smaller than this (absolute) are not measured.
    regulatory_period
        Regulatory samples between regulatory adjustments (30 simulated, 120 s experiments).
    lambda_um, lambda_uv
        Forgetting factors of (10.3.2) and (10.3.3), in ``[0, 0.9)`` as the thesis asks.
    overshoot_method
        The step-response measure of the rise time and the overshoot
        (:mod:`gpc_ros.supervision.step_response`, the same as the results table's):
        ``'fit'`` (default): a least-squares second-order step-response fit
        (:func:`fit_step_response`), the curve fitting the thesis proposes against the noise
        of the first peak (10.3.2, L3969); ``'peak'``: the thesis' own measurement, first
        63 % crossing and first peak after the first crossing of the new setpoint, after a
        3-sample centred moving average, the peak ending 2 σ below its running maximum or
        after 4 samples without a new one (the filter: ``first_peak_measures``).
    n2_bounds, lam_rel_bounds, p1_bounds, c1_bounds
        Clamps of the knobs; the regulatory clamp defaults to 0.5 <= c1 <= 0.95 (10.2.2.2).
    load_threshold, load_window
        Decay-ratio measurement: a load response starts when the smoothed ``|e|`` exceeds
        ``load_threshold`` in regulation and is observed for ``load_window`` samples.
    monitor
        Run the instability monitor.
    monitor_start_sample
        The monitor runs from this sample on (after an open-loop start-up, 7.2.3).
    monitor_block
        Samples per block of the trend analyser.
    growth_ratio, growth_blocks
        Instability when the block means of ``|e|`` (or of ``|Δu|``) grow by more than
        ``growth_ratio`` for ``growth_blocks`` consecutive blocks, above the floors; while
        recovering from a detune, a block mean above ``growth_ratio^growth_blocks`` times the
        level at detection (outside setpoint transients) escalates at once.
    fast_forgetting, slow_forgetting, fast_slow_ratio
        Second test, in regulation: ``|e|`` and ``|Δu|`` filtered on two time scales
        (forgetting factors); the fast level above ``fast_slow_ratio`` times the slow level
        (floored) is an instability. The slow level learns only in regulation.
    transient_error_factor
        During a setpoint transient: ``|e| > transient_error_factor·|Δw| + error_floor`` is an
        instability (a stable response stays within the step plus its overshoot).
    error_floor, du_floor
        Least levels of ``|e|`` and ``|Δu|`` that are noise, never a growing oscillation
        (block means below them do not count as growth; the slow levels are floored at
        them). With ``false_alarm_per_hour`` the floors in use are the larger of these and
        the floors measured on the loop (:mod:`gpc_ros.supervision.noise_floor`); the
        defaults (1e-6) only keep numerical dust of a noise-free loop from counting.
    false_alarm_per_hour
        The floors are measured in settled regulation (outside setpoint transients and
        disturbance events, in normal mode, no level alarm in the block) so that white noise
        of the measured σ gives a growth alarm with probability below this per hour of
        operation (:mod:`gpc_ros.supervision.noise_floor`); None: ``error_floor`` and
        ``du_floor`` only.
    settle_before_level
        After a setpoint transient, keep the level test (fast against slow ``|e|``, ``|Δu|``)
        off until the filtered levels have first come back below their thresholds, and apply
        the transient's bound ``|e| > transient_error_factor·|Δw| + error_floor`` meanwhile: a
        slow or lightly damped response still decaying after the servo window is not a burst
        (on the noisy stirred tank, 10.4, most level alarms of a stable loop came from there).
        Default False: the level test arms as soon as the transient ends, which catches a
        slowly growing oscillation after a step earlier (Rohrs' example, test_supervisor).
    error_limit
        Optional hard band: ``|w - y| > error_limit`` outside a setpoint transient is an
        instability at once.
    detune_regulatory
        On an instability, also move c1 toward its upper bound (besides the servo knob).
    detune_step
        None: a detection moves the knobs straight to their safe ends. A number (default 0.5,
        the incremental detuning the thesis proposes): each detection
        moves them one step toward the safe end, ``t_p <- t_p (1 + detune_step)`` (N2 by at least
        1), and a detection or a failed recovery while recovering takes a further step; only
        with every knob at its safe end does the supervisor escalate (backup or alarm). This is
        the incremental detuning of Liu and Gertler (10.1.2.1, L3825: "moving the desired
        closed-loop poles towards the model poles incrementally until stability is restored"):
        the tuner then resumes near the stability limit instead of from the safe end.
    recovery_samples
        After detuning, samples allowed for the loop to recover before the backup controller.
    restore_ratio
        Recovered when the last block mean of ``|e|`` is below ``restore_ratio`` times the
        block mean at detection (or below ``error_floor``).
    backup
        The loop controller is a :class:`SupervisedController`: the supervisor may emit
        ``{'active': ...}`` (in the node stack the controller's parameter ``active``, with
        ``backup.enabled`` on the controller, :mod:`gpc_ros.supervision.backup`). False: a failed
        recovery
        raises an alarm decision only.
    return_samples
        Samples of good model and stable design needed before returning to adaptive control;
        also the least probation time after a return (probation lasts until a setpoint
        response has also been measured; an instability on probation is a failed return).
    return_prediction_rms
        "Model good": RMS of the one-step prediction error of the current model (in units
        of y, exponentially filtered with ``prediction_forgetting``) below this.
    prediction_forgetting
        Forgetting factor of that filter.
    max_returns
        Returns to adaptive control allowed; after that many failed returns the loop stays
        on the backup controller (alarm).
    max_rate
        Velocity-limit filter: ``|y(t) - y_last_good| > max_rate`` is an outlier; None off.
    outlier_max_consecutive
        That many consecutive outliers are accepted as a real jump of the measurement.
    frozen_samples
        A measurement unchanged (bit for bit) for this many samples is frozen; None off.
    setpoint_threshold
        A setpoint change is ``|w(t) - w(t-1)| > setpoint_threshold``.
    """

    sample_time_s: float = 1.0
    servo_knob: ServoKnob = 'n2'
    servo_objective: ServoObjective = 'rise_time'
    rise_time_target_s: float | None = None
    overshoot_limit: float | None = None
    regulatory_objective: RegulatoryObjective = 'variance'
    variance_target: float | None = None
    decay_ratio_target: float | None = None
    na: int = 1
    gain: float = 1.0
    overshoot_gain: float | None = None
    max_increase: float = math.inf
    max_decrease: float = 0.5
    start_sample: int = 100
    servo_window: int = 0
    transient_samples: int | None = None
    min_servo_step: float = 0.0
    regulatory_period: int = 30
    lambda_um: float = 0.5
    lambda_uv: float = 0.5
    overshoot_method: OvershootMethod = DEFAULT_STEP_MEASURE
    n2_bounds: tuple[int, int] = (2, 50)
    lam_rel_bounds: tuple[float, float] = (1e-3, 1e4)
    p1_bounds: tuple[float, float] = (0.5, 0.98)
    c1_bounds: tuple[float, float] = (0.5, 0.95)
    load_threshold: float | None = None
    load_window: int = 60
    monitor: bool = True
    monitor_start_sample: int = 0
    monitor_block: int = 8
    growth_ratio: float = 1.3
    growth_blocks: int = 3
    fast_forgetting: float = 0.7
    slow_forgetting: float = 0.98
    fast_slow_ratio: float = 4.0
    transient_error_factor: float = 1.5
    error_floor: float = 1e-6
    du_floor: float = 1e-6
    false_alarm_per_hour: float | None = 1e-4
    settle_before_level: bool = False
    error_limit: float | None = None
    detune_regulatory: bool = True
    detune_step: float | None = 0.5
    recovery_samples: int = 60
    restore_ratio: float = 0.5
    backup: bool = False
    return_samples: int = 100
    return_prediction_rms: float = 0.1
    prediction_forgetting: float = 0.95
    max_returns: int = 3
    max_rate: float | None = None
    outlier_max_consecutive: int = 3
    frozen_samples: int | None = None
    setpoint_threshold: float = 1e-12

    def __post_init__(self) -> None:
        def fail(name: str, why: str) -> None:
            msg = f'SupervisorConfig.{name}: {why}, got {getattr(self, name)!r}'
            raise ValueError(msg)

        def number(name: str, *, lo: float = -math.inf, hi: float = math.inf) -> float:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                fail(name, 'must be a number')
            if not (math.isfinite(value) or (value == math.inf and hi == math.inf)):
                fail(name, 'must be finite')
            if not lo <= value <= hi:
                fail(name, f'must be in [{lo:g}, {hi:g}]')
            return float(value)

        def positive(name: str, *, optional: bool = False, inf_ok: bool = False) -> None:
            value = getattr(self, name)
            if value is None and optional:
                return
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                fail(name, 'must be a positive number')
            if not (value > 0 and (math.isfinite(value) or (inf_ok and value == math.inf))):
                fail(name, 'must be a positive finite number')

        def integer(name: str, lo: int, *, optional: bool = False) -> None:
            value = getattr(self, name)
            if value is None and optional:
                return
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                fail(name, 'must be an integer')
            if value < lo:
                fail(name, f'must be >= {lo}')
            object.__setattr__(self, name, int(value))

        def choice(name: str, options: tuple[str, ...]) -> None:
            if getattr(self, name) not in options:
                fail(name, f'must be one of {", ".join(map(repr, options))}')

        def bounds(name: str, lo: float, hi: float, *, as_int: bool = False) -> None:
            value = getattr(self, name)
            try:
                a, b = value
            except (TypeError, ValueError):
                fail(name, 'must be a pair (low, high)')
            ok = all(
                not isinstance(v, bool) and isinstance(v, int | float | np.number) for v in (a, b)
            )
            if not ok or not (math.isfinite(a) and math.isfinite(b)):
                fail(name, 'must hold two finite numbers')
            if as_int and not all(isinstance(v, int | np.integer) for v in (a, b)):
                fail(name, 'must hold two integers')
            if not lo <= a <= b <= hi:
                fail(name, f'must satisfy {lo:g} <= low <= high <= {hi:g}')
            object.__setattr__(self, name, (int(a), int(b)) if as_int else (float(a), float(b)))

        positive('sample_time_s')
        choice('servo_knob', get_args(ServoKnob))
        choice('servo_objective', get_args(ServoObjective))
        choice('regulatory_objective', get_args(RegulatoryObjective))
        choice('overshoot_method', get_args(OvershootMethod))
        positive('rise_time_target_s', optional=True)
        positive('overshoot_limit', optional=True)
        positive('variance_target', optional=True)
        positive('decay_ratio_target', optional=True)
        if self.overshoot_limit is not None and self.overshoot_limit >= 1.0:
            fail('overshoot_limit', 'must be a fraction below 1')
        if self.servo_objective == 'rise_time' and self.rise_time_target_s is None:
            fail('rise_time_target_s', "servo_objective 'rise_time' needs a target")
        if self.servo_objective == 'min_rise_time' and self.overshoot_limit is None:
            fail('overshoot_limit', "servo_objective 'min_rise_time' needs an overshoot limit")
        if self.regulatory_objective == 'variance' and self.variance_target is None:
            fail('variance_target', "regulatory_objective 'variance' needs a target")
        if self.regulatory_objective == 'decay_ratio':
            if self.decay_ratio_target is None:
                fail('decay_ratio_target', "regulatory_objective 'decay_ratio' needs a target")
            if self.load_threshold is None:
                fail('load_threshold', "regulatory_objective 'decay_ratio' needs a threshold")
        integer('na', 1)
        positive('gain')
        positive('overshoot_gain', optional=True)
        positive('max_increase', inf_ok=True)
        number('max_decrease', lo=0.0, hi=0.95)
        integer('start_sample', 0)
        integer('servo_window', 0)
        if 0 < self.servo_window < MIN_SERVO_WINDOW:
            fail('servo_window', f'0 (from the rise-time target) or at least {MIN_SERVO_WINDOW}')
        target = self.rise_time_target_s
        window_s = self.servo_window * self.sample_time_s
        if self.servo_window and target is not None and window_s <= target:
            fail(
                'servo_window',
                f'{self.servo_window} samples x {self.sample_time_s:g} s = {window_s:g} s is not '
                f'longer than rise_time_target_s = {target:g} s: a response is measured over the '
                f'window, so no measurement could reach the target (0 derives the window from '
                'the target)',
            )
        integer('transient_samples', 0, optional=True)
        number('min_servo_step', lo=0.0)
        integer('regulatory_period', 1)
        for name in ('lambda_um', 'lambda_uv'):
            number(name, lo=0.0, hi=0.9)
            if getattr(self, name) >= 0.9:
                fail(name, 'must be below 0.9 (10.3: only high-frequency variation counts)')
        bounds('n2_bounds', 1, 500, as_int=True)
        bounds('lam_rel_bounds', 1e-12, 1e12)
        bounds('p1_bounds', 1e-6, 0.999999)
        bounds('c1_bounds', 1e-6, 0.999999)
        positive('load_threshold', optional=True)
        integer('load_window', 6)
        if not isinstance(self.monitor, bool):
            fail('monitor', 'must be a bool')
        if not isinstance(self.detune_regulatory, bool):
            fail('detune_regulatory', 'must be a bool')
        if not isinstance(self.backup, bool):
            fail('backup', 'must be a bool')
        if not isinstance(self.settle_before_level, bool):
            fail('settle_before_level', 'must be a bool')
        integer('monitor_start_sample', 0)
        integer('monitor_block', 2)
        number('growth_ratio', lo=1.0)
        if self.growth_ratio <= 1.0:
            fail('growth_ratio', 'must be above 1')
        integer('growth_blocks', 1)
        number('fast_forgetting', lo=0.0, hi=0.999)
        number('slow_forgetting', lo=0.0, hi=0.9999)
        if self.slow_forgetting <= self.fast_forgetting:
            fail('slow_forgetting', f'must exceed fast_forgetting = {self.fast_forgetting}')
        number('fast_slow_ratio', lo=1.0)
        positive('transient_error_factor')
        positive('error_floor')
        positive('du_floor', inf_ok=True)
        positive('false_alarm_per_hour', optional=True)
        if self.false_alarm_per_hour is not None and self.false_alarm_per_hour >= 1.0:
            fail('false_alarm_per_hour', 'must be a probability below 1')
        positive('error_limit', optional=True)
        positive('detune_step', optional=True)
        integer('recovery_samples', 1)
        number('restore_ratio', lo=0.0, hi=1.0)
        integer('return_samples', 1)
        positive('return_prediction_rms')
        number('prediction_forgetting', lo=0.0, hi=0.9999)
        integer('max_returns', 0)
        positive('max_rate', optional=True)
        integer('outlier_max_consecutive', 1)
        integer('frozen_samples', 2, optional=True)
        number('setpoint_threshold', lo=0.0)

    @property
    def window(self) -> int:
        """The servo window in samples: ``servo_window``, or with 0 :data:`SERVO_WINDOW` (the
        thesis' 20 simulated samples) lengthened to :data:`WINDOW_PER_TARGET` rise-time
        targets (the tanks' 180 s at T_s = 8 s: 45 samples)."""
        if self.servo_window:
            return self.servo_window
        target = self.rise_time_target_s
        if target is None:
            return SERVO_WINDOW
        return max(SERVO_WINDOW, math.ceil(WINDOW_PER_TARGET * target / self.sample_time_s))

    @property
    def transient(self) -> int:
        """Samples excluded from regulation after a setpoint change."""
        return self.window if self.transient_samples is None else self.transient_samples


# ------------------------------------------------------------------------------------------
# Knob conversions


def _tau_of_root(root: float, sample_time_s: float) -> float:
    """``τ = -T_s/ln r`` (10.3.1); 0 for r <= 0 (an instantaneous root)."""
    if root <= 0.0:
        return 0.0
    return -sample_time_s / math.log(root)


def _root_of_tau(tau_s: float, sample_time_s: float) -> float:
    """``r = exp(-T_s/τ)``, the inverse of :func:`_tau_of_root`."""
    if tau_s <= 0.0:
        return 0.0
    return math.exp(-sample_time_s / tau_s)


def _c_c(c1: float, na: int) -> Poly:
    """``C_c = (1 - c1 q^-1)^na`` (1.11, 10.2.2.2)."""
    out: Poly = np.array([1.0])
    for _ in range(na):
        out = np.convolve(out, [1.0, -c1])
    return out


def knobs_from_config(controller_config: Any, config: SupervisorConfig) -> tuple[float, float]:
    """The servo knob and ``τ_c`` (seconds) of a controller configuration.

    Reads ``n2`` (OH), ``lam_rel`` (LW) or the root of a first-order ``P`` (DMF, PP; P may be
    normalised to P(1) = 1, ``p1 = -P[1]/P[0]``), and ``c1 = -C_c[1]/na`` of ``C_c``.

    Raises
    ------
    ValueError
        If the configuration has no such field or the knob cannot be read from it.
    """
    ts = config.sample_time_s
    knob = config.servo_knob
    try:
        if knob == 'n2':
            servo = float(controller_config.n2)
        elif knob == 'lam_rel':
            if controller_config.lam_rel is None:
                msg = 'lam_rel: the controller has no λ_rel (not the LW configuration)'
                raise ValueError(msg)
            servo = float(controller_config.lam_rel)
        else:
            P = np.asarray(controller_config.P, dtype=float)
            if P.size != 2 or P[0] == 0.0:
                msg = f'P: the tau_p knob needs a first-order P = 1 - p1 q^-1, got {P.tolist()}'
                raise ValueError(msg)
            servo = _tau_of_root(-float(P[1] / P[0]), ts)
        C_c = np.asarray(controller_config.C_c, dtype=float)
    except AttributeError as exc:
        msg = f'controller_config: has no setting for the knob {knob!r} or C_c ({exc})'
        raise ValueError(msg) from None
    c1 = -float(C_c[1]) / config.na if C_c.size > 1 else 0.0
    return servo, _tau_of_root(c1, ts)

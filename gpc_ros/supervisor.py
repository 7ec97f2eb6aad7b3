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

Contract (:mod:`gpc_ros.contracts`): ``observe(w(t), y(t), u(t))`` at the end of sample ``t``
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
from dataclasses import dataclass, field, fields, is_dataclass, make_dataclass
from typing import Any, Literal, Protocol, get_args

import numpy as np
import numpy.typing as npt

from gpc_ros import reach
from gpc_ros.contracts import Plant, PlantSample
from gpc_ros.noise_floor import NoiseLevel, block_probability
from gpc_ros.poly import Poly, max_abs_root

__all__ = [
    'Decision',
    'MeasurementScreen',
    'ModelObserver',
    'RegulatoryObjective',
    'Screen',
    'ScreenedPlant',
    'ServoKnob',
    'ServoMeasurement',
    'ServoObjective',
    'StepFit',
    'SupervisedController',
    'Supervisor',
    'SupervisorConfig',
    'SupervisorState',
    'adaptive_config',
    'decay_ratio',
    'fit_step_response',
    'knobs_from_config',
    'raw_step_measures',
    'second_order_step',
    'supervised_config',
]

ServoKnob = Literal['n2', 'lam_rel', 'tau_p']
ServoObjective = Literal['rise_time', 'min_rise_time', 'none']
RegulatoryObjective = Literal['variance', 'decay_ratio', 'none']
OvershootMethod = Literal['fit', 'peak']
Mode = Literal['normal', 'recovering', 'backup']
Active = Literal['adaptive', 'backup']

_HISTORY = 16  # samples of y and u kept for the one-step model prediction


# ------------------------------------------------------------------------------------------
# Configuration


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
        100 s experiments).
    transient_samples
        Samples after a setpoint change excluded from the variance and from the regulatory
        time (10.3, 10.4); None: ``servo_window``.
    min_servo_step
        Setpoint steps smaller than this (absolute) are not measured.
    regulatory_period
        Regulatory samples between regulatory adjustments (30 simulated, 120 s experiments).
    lambda_um, lambda_uv
        Forgetting factors of (10.3.2) and (10.3.3), in ``[0, 0.9)`` as the thesis asks.
    overshoot_method
        ``'fit'``: rise time and overshoot from a least-squares second-order step-response fit
        (:func:`fit_step_response`); ``'peak'``: first-peak value and first 63 % crossing, the
        thesis measurement.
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
        the floors measured on the loop (:mod:`gpc_ros.noise_floor`); the defaults (1e-6)
        only keep numerical dust of a noise-free loop from counting.
    false_alarm_per_hour
        The floors are measured in settled regulation (outside setpoint transients and
        disturbance events, in normal mode, no level alarm in the block) so that white noise
        of the measured σ gives a growth alarm with probability below this per hour of
        operation (:mod:`gpc_ros.noise_floor`); None: ``error_floor`` and ``du_floor`` only.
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
        ``backup.enabled`` on the controller, :mod:`gpc_ros.backup`). False: a failed recovery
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
    servo_window: int = 20
    transient_samples: int | None = None
    min_servo_step: float = 0.0
    regulatory_period: int = 30
    lambda_um: float = 0.5
    lambda_uv: float = 0.5
    overshoot_method: OvershootMethod = 'fit'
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
        integer('servo_window', 3)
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
    def transient(self) -> int:
        """Samples excluded from regulation after a setpoint change."""
        return self.servo_window if self.transient_samples is None else self.transient_samples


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


# ------------------------------------------------------------------------------------------
# Servo measurement: rise time and overshoot


def second_order_step(
    k: npt.ArrayLike, gain: float, zeta: float, omega: float, delay: float
) -> npt.NDArray[np.float64]:
    """Unit-step response ``K s(k - θ)`` of ``K ω²/(s² + 2ζωs + ω²) e^{-θs}`` (time in samples).

    Underdamped ``1 - e^{-ζωτ}(cos ω_d τ + ζ/sqrt(1-ζ²) sin ω_d τ)``, critically damped
    ``1 - e^{-ωτ}(1 + ωτ)`` and overdamped ``1 + (r2 e^{r1τ} - r1 e^{r2τ})/(r1 - r2)``.
    """
    tau = np.maximum(np.asarray(k, dtype=float) - delay, 0.0)
    if abs(zeta - 1.0) < 1e-6:
        s = 1.0 - np.exp(-omega * tau) * (1.0 + omega * tau)
    elif zeta < 1.0:
        wd = omega * math.sqrt(1.0 - zeta * zeta)
        s = 1.0 - np.exp(-zeta * omega * tau) * (
            np.cos(wd * tau) + zeta / math.sqrt(1.0 - zeta * zeta) * np.sin(wd * tau)
        )
    else:
        root = math.sqrt(zeta * zeta - 1.0)
        r1, r2 = -omega * (zeta - root), -omega * (zeta + root)
        s = 1.0 + (r2 * np.exp(r1 * tau) - r1 * np.exp(r2 * tau)) / (r1 - r2)
    return np.asarray(gain * s, dtype=float)


@dataclass(frozen=True, slots=True)
class StepFit:
    """A second-order-plus-delay fit of a normalised step response.

    ``gain``, ``zeta``, ``omega`` (rad/sample), ``delay`` (samples); ``rms`` residual in units of
    the normalised response; ``ok`` False when the fit failed (non-finite or no convergence).
    """

    gain: float
    zeta: float
    omega: float
    delay: float
    rms: float
    ok: bool


def fit_step_response(k: npt.ArrayLike, r: npt.ArrayLike) -> StepFit:
    """Least-squares fit of :func:`second_order_step` to a normalised step response.

    Parameters
    ----------
    k
        Sample times since the setpoint step.
    r
        Normalised response ``(y - w_old)/(w_new - w_old)``; non-finite entries are ignored.

    Notes
    -----
    The thesis measured the overshoot at the first peak and found it noise-sensitive; it
    proposed "fitting a curve" (10.3.2, L3969). The peak of a noisy response is biased upward
    (the largest of several noisy samples near the peak) and scatters with the full noise
    σ. A fit of the four parameters ``(K, ζ, ω, θ)`` to every sample of the window averages
    the noise over the whole transient, and a second-order model is the form the thesis
    itself uses to relate overshoot and rise time (4.4.5-4.4.9). Multi-start (three damping
    values) because the cost has local minima in ζ.
    """
    kk = np.asarray(k, dtype=float)
    rr = np.asarray(r, dtype=float)
    good = np.isfinite(kk) & np.isfinite(rr)
    kk, rr = kk[good], rr[good]
    bad = StepFit(math.nan, math.nan, math.nan, math.nan, math.nan, ok=False)
    if kk.size < 6 or not np.all(np.abs(rr) < 1e6):
        return bad
    span = float(kk.max())

    def residual(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = second_order_step(kk, x[0], x[1], x[2], x[3]) - rr
        return out

    from scipy.optimize import least_squares  # noqa: PLC0415 - lazy: 0.5 s at import, nodes start faster

    lo = np.array([0.2, 0.05, 0.02, 0.0])
    hi = np.array([3.0, 3.0, 3.0, max(span / 2.0, 1.0)])
    best: Any = None
    for zeta0 in (0.4, 0.7, 1.5):
        x0 = np.array([1.0, zeta0, 3.0 / max(span / 3.0, 1.0), 0.5])
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        try:
            res = least_squares(residual, x0, bounds=(lo, hi), method='trf', max_nfev=400)
        except (ValueError, FloatingPointError):
            continue
        if np.all(np.isfinite(res.x)) and (best is None or res.cost < best.cost):
            best = res
    if best is None:
        return bad
    rms = math.sqrt(2.0 * best.cost / kk.size)
    g, z, om, d = (float(v) for v in best.x)
    return StepFit(gain=g, zeta=z, omega=om, delay=d, rms=rms, ok=math.isfinite(rms))


def raw_step_measures(k: npt.ArrayLike, r: npt.ArrayLike) -> tuple[float, float]:
    """Rise time (samples) at the first 63 % crossing and the first-peak overshoot.

    The thesis measurement [RECON, digest 1.12]: the crossing is interpolated linearly
    between samples (inf when not reached); the overshoot is ``max(r) - 1`` (0 if negative).
    """
    kk = np.asarray(k, dtype=float)
    rr = np.asarray(r, dtype=float)
    good = np.isfinite(kk) & np.isfinite(rr)
    kk, rr = kk[good], rr[good]
    if kk.size < 2:
        return math.inf, math.nan
    rise = math.inf
    above = np.nonzero(rr >= 0.63)[0]
    if above.size:
        i = int(above[0])
        if i == 0:
            rise = float(kk[0])
        else:
            r0, r1 = rr[i - 1], rr[i]
            rise = float(kk[i - 1] + (0.63 - r0) / (r1 - r0) * (kk[i] - kk[i - 1]))
    return rise, max(0.0, float(rr.max()) - 1.0)


def _fit_measures(fit: StepFit, span: float) -> tuple[float, float]:
    """Rise time and overshoot of the fitted curve within ``[0, span]`` samples."""
    grid = np.linspace(0.0, span, int(span * 50) + 1)
    curve = second_order_step(grid, fit.gain, fit.zeta, fit.omega, fit.delay)
    above = np.nonzero(curve >= 0.63)[0]
    rise = float(grid[above[0]]) if above.size else math.inf
    return rise, max(0.0, float(curve.max()) - 1.0)


@dataclass(frozen=True, slots=True)
class ServoMeasurement:
    """Performance measured over the window after one setpoint change.

    ``rise_time_s`` and ``overshoot`` are the values the tuner uses (fitted or raw, as
    configured); the ``raw_`` values are the thesis' first-crossing and first-peak values.
    A rise time of inf means the 63 % level was not reached within the window.
    """

    sample: int
    step: float
    rise_time_s: float
    overshoot: float
    raw_rise_time_s: float
    raw_overshoot: float
    method: str
    fit_rms: float


def decay_ratio(e: npt.ArrayLike, *, smooth: int = 3) -> float:
    """Error decay ratio of a load response (10.2.1.2), [RECON].

    The error is smoothed by a centred moving average of ``smooth`` samples; p1 is the largest
    ``|e|``, p2 the next extremum of opposite sign and p3 the next of the same sign as p1.
    Returns ``|p3|/|p1|`` (the quarter-decay definition), ``(|p2|/|p1|)²`` if p3 is missing,
    and 0 for a response that does not cross zero (overdamped).
    """
    x = np.asarray(e, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 3:
        return math.nan
    if smooth > 1 and x.size > smooth:
        x = np.convolve(x, np.ones(smooth) / smooth, mode='valid')
    i1 = int(np.argmax(np.abs(x)))
    p1 = float(x[i1])
    if p1 == 0.0:
        return 0.0
    sign = math.copysign(1.0, p1)
    rest = x[i1 + 1 :] * sign  # positive for the sign of p1
    cross = np.nonzero(rest < 0.0)[0]
    if cross.size == 0:
        return 0.0
    after = rest[cross[0] :]
    i2 = int(np.argmin(after))
    p2 = float(after[i2])
    tail = after[i2 + 1 :]
    back = np.nonzero(tail > 0.0)[0]
    if back.size:
        p3 = float(tail[back[0] :].max())
        return max(0.0, p3 / abs(p1))
    return (p2 / p1) ** 2


# ------------------------------------------------------------------------------------------
# Measurement screening (10.1.2.1: "detecting and eliminating erroneous measurements")


class MeasurementScreen:
    """Velocity-limit filter, frozen and non-finite detection for the measurement.

    ``check(y)`` is called once per sample with the raw measurement and returns
    ``(ok, reason)``. A rejected value must not be acted on: the loop passes NaN instead, so
    the controller holds its output and the estimator holds and pauses learning
    (:class:`ScreenedPlant` does exactly that).
    """

    def __init__(
        self,
        *,
        max_rate: float | None = None,
        outlier_max_consecutive: int = 3,
        frozen_samples: int | None = None,
    ) -> None:
        self.max_rate = max_rate
        self.outlier_max_consecutive = outlier_max_consecutive
        self.frozen_samples = frozen_samples
        self.reset()

    def reset(self) -> None:
        self._last_good: float | None = None
        self._outliers = 0
        self._last_raw: float | None = None
        self._same = 0
        self.rejected = 0

    def check(self, y: float) -> tuple[bool, str]:
        """Screen ``y(t)``; ``(False, reason)`` for a value that must not be used."""
        try:
            value = float(y)
        except (TypeError, ValueError):
            self.rejected += 1
            return False, f'not a number: {y!r}'
        if not math.isfinite(value):
            self.rejected += 1
            return False, f'non-finite measurement {value!r}'
        if self.frozen_samples is not None:
            self._same = self._same + 1 if value == self._last_raw else 1
            self._last_raw = value
            if self._same >= self.frozen_samples:
                self.rejected += 1
                return False, f'frozen measurement: {value!r} unchanged for {self._same} samples'
        if self.max_rate is not None and self._last_good is not None:
            jump = abs(value - self._last_good)
            if jump > self.max_rate:
                self._outliers += 1
                if self._outliers < self.outlier_max_consecutive:
                    self.rejected += 1
                    return False, (
                        f'outlier: |Δy| = {jump:.4g} > max_rate {self.max_rate:.4g} '
                        f'(velocity limit, {self._outliers} in a row)'
                    )
                self._outliers = 0
                self._last_good = value
                return True, f'accepted a jump of {jump:.4g} after repeated outliers'
        self._outliers = 0
        self._last_good = value
        return True, ''

    def check_measurement(self, y: float) -> tuple[bool, str]:
        """Alias of :meth:`check` (the :class:`Screen` protocol)."""
        return self.check(y)

    def reset_screen(self) -> None:
        """Alias of :meth:`reset` (the :class:`Screen` protocol)."""
        self.reset()


class Screen(Protocol):
    """What :class:`ScreenedPlant` needs: a per-sample check and a reset."""

    def check_measurement(self, y: float) -> tuple[bool, str]: ...

    def reset_screen(self) -> None: ...


class ScreenedPlant:
    """A plant whose measurement passes a screen; rejected values reach the loop as NaN.

    The raw value is kept in the signal ``y_raw`` and ``y_rejected`` is 1.0 for a rejected
    sample, so the loop holds the control and the estimator suspends learning
    (:meth:`gpc_ros.control_law.IncrementalController.step`, :mod:`gpc_ros.estimation`).
    ``screen`` is a :class:`MeasurementScreen` or a :class:`Supervisor`.
    """

    def __init__(self, plant: Plant, screen: Screen) -> None:
        self.plant = plant
        self.screen = screen
        self.reasons: list[tuple[int, str]] = []
        self._t = 0

    @property
    def sample_time_s(self) -> float:
        return self.plant.sample_time_s

    def _screened(self, sample: PlantSample) -> PlantSample:
        ok, reason = self.screen.check_measurement(sample.y)
        signals = {**sample.signals, 'y_raw': sample.y, 'y_rejected': 0.0 if ok else 1.0}
        if not ok:
            self.reasons.append((self._t, reason))
        self._t += 1
        y = sample.y if ok else math.nan
        return PlantSample(y=y, u_applied=sample.u_applied, signals=signals)

    def reset(self) -> PlantSample:
        self._t = 0
        self.reasons.clear()
        self.screen.reset_screen()
        return self._screened(self.plant.reset())

    def step(self, u: float) -> PlantSample:
        return self._screened(self.plant.step(u))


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
        self._controller_config = controller_config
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
        self._disturbed = False  # a disturbance event's response has not settled yet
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
        self._model: tuple[list[float], list[float]] | None = None
        self._design_stable = True
        self._y_hist: deque[float] = deque(maxlen=_HISTORY)
        self._u_hist: deque[float] = deque(maxlen=_HISTORY)
        self._pred_ms = math.nan
        self._out_of_reach: str | None = None  # the last 'target out of reach' decision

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
        until the response has settled; the noise floors learn nothing until then.
        """
        self._restart_trend()
        self._settled = False
        self._disturbed = True
        self._block_transient = True

    def _restart_trend(self) -> None:
        self._block_e.clear()
        self._block_du.clear()
        self._prev_block = None
        self._blocks = []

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
            self._restart_trend()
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
        (:meth:`gpc_ros.reach.KnobRange.hold`). The knob is then held at the nearest end
        instead of following (10.2.2) beyond it: a proposal that stays inside the range is
        left to the law (an immature early model is thus never enforced), and an overshoot
        above its limit still detunes (the caller skips this then).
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
            elif not level:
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


# ------------------------------------------------------------------------------------------
# The supervised controller: adaptive controller plus backup PI behind one contract


_SUPERVISED_TYPES: dict[type, type] = {}
_BASE_TYPES: dict[type, type] = {}


def _supervised_type(base: type) -> type:
    """``base`` extended by the field ``active`` ('adaptive' or 'backup')."""
    if base in _BASE_TYPES:
        return base
    cached = _SUPERVISED_TYPES.get(base)
    if cached is not None:
        return cached
    base_post_init = getattr(base, '__post_init__', None)

    def post_init(self: Any) -> None:
        if base_post_init is not None:
            base_post_init(self)
        if self.active not in get_args(Active):
            msg = f"active: must be 'adaptive' or 'backup', got {self.active!r}"
            raise ValueError(msg)

    doc = "controller in use: 'adaptive' or 'backup' (the backup PI; switched bumplessly)"
    cls = make_dataclass(
        f'Supervised{base.__name__}',
        [('active', 'str', field(default='adaptive', metadata={'doc': doc}))],
        bases=(base,),
        frozen=True,
        namespace={'__post_init__': post_init},
    )
    _SUPERVISED_TYPES[base] = cls
    _BASE_TYPES[cls] = base
    return cls


def supervised_config(config: Any, active: Active | None = None) -> Any:
    """``config`` extended by the field ``active`` (the config of a
    :class:`SupervisedController`); an extended config keeps its ``active`` unless given."""
    cls = _supervised_type(type(config))
    values = {f.name: getattr(config, f.name) for f in fields(config) if f.init}
    if active is not None or 'active' not in values:
        values['active'] = active or 'adaptive'
    return cls(**values)


def adaptive_config(config: Any) -> Any:
    """The adaptive controller's own config of a :func:`supervised_config` (``active``
    dropped); any other config unchanged."""
    base = _BASE_TYPES.get(type(config))
    if base is None:
        return config
    return base(**{f.name: getattr(config, f.name) for f in fields(base) if f.init})


class ModelObserver(Protocol):
    """What :class:`SupervisedController` tells on each ``set_model`` (a :class:`Supervisor`,
    or the controller node's report of it, :class:`gpc_ros.backup.ModelReport`)."""

    def observe_model(self, A: Poly, B: Poly, *, design_stable: bool = True) -> None: ...


def _closed_loop_stable(law: Any, A: Poly, B: Poly) -> bool:
    """Nominal stability: roots of ``T A Δ + q^-1 B S`` inside the unit circle (2.3.4)."""
    if law is None:
        return False
    left = np.convolve(np.convolve(np.asarray(law.T, float), A), [1.0, -1.0])
    right = np.concatenate([[0.0], np.convolve(B, np.asarray(law.S, float))])
    n = max(left.size, right.size)
    char = np.zeros(n)
    char[: left.size] += left
    char[: right.size] += right
    try:
        return max_abs_root(char) < 1.0
    except (np.linalg.LinAlgError, ValueError):
        return False


class SupervisedController:
    """An adaptive controller and a backup PI behind the one controller contract.

    Both controllers are stepped every sample with the *applied* value of the last sample
    (``u_applied``), so the inactive one tracks the actuator through the velocity-form
    anti-windup of :class:`gpc_ros.control_law.IncrementalController`: its output and its
    Δu history equal what was applied, and a switch in either direction is bumpless (the
    first move of the new controller is its own increment from the current u).

    ``config`` is the adaptive controller's config extended by ``active``; ``retune`` with
    such a config (``apply_changes(ctrl.config, {'n2': 12, 'active': 'backup'})``) retunes the
    adaptive controller and selects the active one. ``set_model`` redesigns the adaptive
    controller, and tells a linked :class:`Supervisor` the model and whether its nominal
    closed loop is stable.

    ``start_from='mean'`` restarts the newly active controller at the exponentially filtered
    output (forgetting factor ``mean_forgetting``) instead of the current one: a deliberate
    step to the mean level, for switching out of a large oscillation whose current output may
    be at an extreme. The default ``'current'`` is the exactly bumpless transfer.
    """

    def __init__(
        self,
        adaptive: Any,
        backup: Any,
        *,
        supervisor: ModelObserver | None = None,
        active: Active = 'adaptive',
        start_from: Literal['current', 'mean'] = 'current',
        mean_forgetting: float = 0.9,
    ) -> None:
        if not is_dataclass(adaptive.config):
            msg = 'adaptive: its config must be a dataclass'
            raise TypeError(msg)
        self.adaptive = adaptive
        self.backup = backup
        self.supervisor = supervisor
        self._base_type: type[Any] = type(adaptive.config)
        if active not in get_args(Active):
            msg = f"active: must be 'adaptive' or 'backup', got {active!r}"
            raise ValueError(msg)
        if start_from not in ('current', 'mean'):
            msg = f"start_from: must be 'current' or 'mean', got {start_from!r}"
            raise ValueError(msg)
        if not 0.0 <= mean_forgetting < 1.0:
            msg = f'mean_forgetting: must be in [0, 1), got {mean_forgetting!r}'
            raise ValueError(msg)
        self.start_from = start_from
        self.mean_forgetting = mean_forgetting
        self._active: Active = active
        self._u_last: float | None = None
        self._u_mean: float | None = None
        self._y_last = 0.0
        self._restart: Any = None
        self.switches: list[tuple[int, Active]] = []
        self._t = 0

    @property
    def active(self) -> Active:
        return self._active

    @property
    def config(self) -> Any:
        return supervised_config(self.adaptive.config, self._active)

    @property
    def diagnostics(self) -> Any:
        """The active controller's diagnostics."""
        return (self.backup if self._active == 'backup' else self.adaptive).diagnostics

    @property
    def runtime(self) -> Any:
        return (self.backup if self._active == 'backup' else self.adaptive).runtime

    def retune(self, config: Any) -> None:
        values = {f.name: getattr(config, f.name) for f in fields(self._base_type) if f.init}
        self.adaptive.retune(self._base_type(**values))
        active = getattr(config, 'active', self._active)
        if active != self._active:
            self._active = active
            self.switches.append((self._t, active))
            if self.start_from == 'mean' and self._u_mean is not None:
                # restart the new controller at the recent mean output, not at an extreme of
                # an oscillation; its first step then does not track the last output
                self._restart = self.backup if active == 'backup' else self.adaptive
                self._restart.reset(self._u_mean, self._y_last)

    def reset(self, u: float | None = None, y: float = 0.0) -> None:
        self.adaptive.reset(u, y)
        self.backup.reset(u, y)
        self._u_last = None

    def set_model(self, A: Poly, B: Poly) -> bool:
        ok = bool(self.adaptive.set_model(A, B))
        if self.supervisor is not None:
            law = getattr(self.adaptive.runtime, 'law', None)
            a, b = np.asarray(A, float), np.asarray(B, float)
            self.supervisor.observe_model(a, b, design_stable=_closed_loop_stable(law, a, b))
        return ok

    def set_mode(self, mode: Any, manual_output: float | None = None) -> None:
        self.adaptive.set_mode(mode, manual_output)
        self.backup.set_mode(mode, manual_output)

    def step(self, w: float, y: float, *, u_applied: float | None = None) -> float:
        applied = u_applied if u_applied is not None else self._u_last
        restart, self._restart = self._restart, None
        a_applied = None if restart is self.adaptive else applied
        b_applied = None if restart is self.backup else applied
        u_a = float(self.adaptive.step(w, y, u_applied=a_applied))
        u_b = float(self.backup.step(w, y, u_applied=b_applied))
        u = u_b if self._active == 'backup' else u_a
        self._u_last = u
        if math.isfinite(y):
            self._y_last = y
        lam = self.mean_forgetting
        if math.isfinite(u):
            self._u_mean = u if self._u_mean is None else lam * self._u_mean + (1 - lam) * u
        self._t += 1
        return u

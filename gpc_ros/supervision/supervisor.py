"""Local real-time supervisor of one loop (thesis chapter 10, Fig. 10.1): :class:`Supervisor`.

It runs the two modules of the local supervisor on the same sample state, ROS-free: the
**performance supervisor/tuner** (10.2, :mod:`gpc_ros.supervision.tuner`: the knobs, the servo
and regulatory measurements and the adjustment law 10.2.2) and the **operations supervisor**
(10.1.2.1, :mod:`gpc_ros.supervision.operations`: instability monitor, detuning, backup
switching and the return), which extends the tuner; here are the step that drives both each
sample, the measurement screening (velocity-limit filter, frozen and non-finite values,
:mod:`gpc_ros.supervision.measurement_screen`), the model observation and the read-only state.
Contract (:mod:`gpc_ros.core.contracts`): ``observe(w(t), y(t), u(t))`` at the end of sample
``t`` returns controller settings changes (a Mapping for ``apply_changes``) that the loop
applies from ``t + 1``. The switch to the backup controller is the change
``{'active': 'backup'}``, understood by :class:`gpc_ros.supervision.supervised.
SupervisedController`, whose ``config`` is the adaptive controller's config extended by the
field ``active``. ROS-free; may import ``gpc_ros.core`` and the supervision modules ``config``,
``measurement_screen``, ``step_response``, ``tuner`` and ``operations``.

References
----------
McIntosh, A.R. (1988), Performance and tuning of adaptive Generalized Predictive Control,
M.Sc. thesis, University of Alberta, chapter 10 (10.1.2.1 operations supervisor, 10.2.1
specifications, 10.2.2 adjustment law, 10.3 simulations, 10.4 stirred tank heater), Appendix A.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpc_ros.core.poly import Poly
from gpc_ros.supervision.config import (
    Active,
    Mode,
    SupervisorConfig,
    _root_of_tau,
    knobs_from_config,
)
from gpc_ros.supervision.measurement_screen import MeasurementScreen
from gpc_ros.supervision.operations import OperationsSupervisor
from gpc_ros.supervision.step_response import ServoMeasurement
from gpc_ros.supervision.tuner import Decision

__all__ = ['Decision', 'Supervisor', 'SupervisorState']  # Decision: the type of decisions


# ------------------------------------------------------------------------------------------
# The supervisor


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


class Supervisor(OperationsSupervisor):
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
        self._t = 0
        self._w_prev: float | None = None
        self._model = None
        self._screen = MeasurementScreen(
            max_rate=cfg.max_rate,
            outlier_max_consecutive=cfg.outlier_max_consecutive,
            frozen_samples=cfg.frozen_samples,
        )
        self._screen_bad = False
        self._reset_tuner()
        self._reset_operations()

    def reset_screen(self) -> None:
        """Reset only the measurement screen (called by :class:`ScreenedPlant.reset`)."""
        self._screen.reset()

    # -- read-only state -----------------------------------------------------------------------
    @property
    def decisions(self) -> tuple[Decision, ...]:
        """Every decision so far, oldest first (for logging and publishing)."""
        return tuple(self._decisions)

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
            if len(self._window) > cfg.window:
                measured = self._servo_measure(tuning, changes)
                if measured is not None:
                    self._probation_servo = True  # a setpoint response seen after a return
        # -- regulatory measurement and adjustment --
        if not in_transient and self._window is None:
            self._regulatory(e, tuning, changes)
        # -- return to adaptive control --
        if self._mode == 'backup':
            self._consider_return(changes)

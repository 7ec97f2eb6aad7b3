"""Velocity-form PID, the comparison controller of the experiments (2.4, 3.3; Figs 7.14, 7.21).

The discrete velocity PID (2.4.1, 3.3.4) with ``e = w - y``, ``a = T_s/τ_I`` and
``b = τ_D/T_s`` is

    ``Δu(t) = K_c (1 + a + b) e(t) - K_c (1 + 2b) e(t-1) + K_c b e(t-2)``,

that is the incremental law ``T Δu = R w - S y`` with ``T = 1`` and

    ``S = K_c [1 + a + b, -(1 + 2b), b]``.

The four forms differ only in ``R``, the action on the setpoint:

- ``'error'`` and ``'pid_on_sp'``: ``R = S``, everything on the error (2.4.1, 3.3.4; the
  thesis calls the PP-equivalent of this form "PID on SP", 3.3.7a);
- ``'pi_on_sp'``: ``R = K_c [1 + a, -1]``, no derivative on the setpoint (3.3.5, 3.3.7b);
- ``'i_on_sp'``: ``R = K_c a``, only the integral acts on the setpoint (2.4.2, 3.3.6, 3.3.7c),
  so a setpoint step gives no proportional or derivative kick.

``R(1) = S(1) = K_c a`` in every form, so the steady state is offset-free and the response to
a load disturbance (setpoint constant) is the same for all forms. The law runs in
:class:`gpc_ros.control.control_law.IncrementalController`, which gives the velocity form its
natural
anti-windup (the next increment starts from the *applied* value, 7.2.2) and a bumpless
manual-to-automatic transfer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

from gpc_ros.control.control_law import (
    ActuatorLimits,
    IncrementalController,
    LawController,
    RSTLaw,
)
from gpc_ros.control.gpc import PIDGains
from gpc_ros.core.poly import Poly

PIDForm = Literal['error', 'i_on_sp', 'pi_on_sp', 'pid_on_sp']
_FORMS: tuple[str, ...] = get_args(PIDForm)


@dataclass(frozen=True)
class PIDConfig:
    """Constants of the velocity PID; validated on construction, retuned with ``replace``.

    Attributes
    ----------
    K_c
        Controller gain, finite and non-zero; its sign is the sign of the process gain
        (negative for a reverse-acting loop such as the interacting tanks).
    tau_i_s
        Integral (reset) time τ_I in seconds, positive and finite.
    tau_d_s
        Derivative time τ_D in seconds, ``>= 0`` (0 gives a PI controller).
    form
        Which terms act on the setpoint: ``'error'`` (= ``'pid_on_sp'``), ``'pi_on_sp'`` or
        ``'i_on_sp'`` (module docstring).
    sample_time_s
        Sample time T_s in seconds.
    limits
        Actuator limits (saturation, rate).
    """

    K_c: float
    tau_i_s: float
    tau_d_s: float = 0.0
    form: PIDForm = 'error'
    sample_time_s: float = 1.0
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)

    def __post_init__(self) -> None:
        for name in ('K_c', 'tau_i_s', 'tau_d_s', 'sample_time_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                msg = f'{name}: must be a number, got {value!r}'
                raise ValueError(msg)
        if not (math.isfinite(self.K_c) and self.K_c != 0.0):
            msg = f'K_c: the controller gain must be a finite non-zero number, got {self.K_c!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.tau_i_s) and self.tau_i_s > 0.0):
            msg = f'tau_i_s: the integral time must be positive and finite, got {self.tau_i_s!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.tau_d_s) and self.tau_d_s >= 0.0):
            msg = f'tau_d_s: the derivative time must be finite and >= 0, got {self.tau_d_s!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.sample_time_s) and self.sample_time_s > 0.0):
            msg = f'sample_time_s: must be a positive finite number, got {self.sample_time_s!r}'
            raise ValueError(msg)
        if self.form not in _FORMS:
            msg = f'form: must be one of {", ".join(map(repr, _FORMS))}, got {self.form!r}'
            raise ValueError(msg)
        if not isinstance(self.limits, ActuatorLimits):
            msg = f'limits: must be an ActuatorLimits, got {self.limits!r}'
            raise ValueError(msg)
        # Each constant finite, yet K_c (1 + T_s/τ_I + τ_D/T_s) may overflow (2.4.5-2.4.8).
        a, b = self.sample_time_s / self.tau_i_s, self.tau_d_s / self.sample_time_s
        if not all(math.isfinite(x) for x in (a, b, self.K_c * (1.0 + a + b))):
            msg = (
                f'K_c: K_c = {self.K_c!r} with tau_i_s = {self.tau_i_s!r}, '
                f'tau_d_s = {self.tau_d_s!r} gives a velocity law with non-finite coefficients'
            )
            raise ValueError(msg)

    @classmethod
    def from_gains(
        cls,
        gains: PIDGains,
        *,
        form: PIDForm = 'error',
        sample_time_s: float = 1.0,
        limits: ActuatorLimits | None = None,
    ) -> PIDConfig:
        """The configuration for constants found by a design (2.4.10, 3.3.12, 3.3.17).

        Raises
        ------
        ValueError
            If the constants are not a valid PID (for example a negative τ_D, which a
            pole-placement or GPC law can imply for some models).
        """
        return cls(
            K_c=gains.K_c,
            tau_i_s=gains.tau_i_s,
            tau_d_s=gains.tau_d_s,
            form=form,
            sample_time_s=sample_time_s,
            limits=limits if limits is not None else ActuatorLimits(),
        )

    @property
    def gains(self) -> PIDGains:
        return PIDGains(K_c=self.K_c, tau_i_s=self.tau_i_s, tau_d_s=self.tau_d_s)


def pid_law(config: PIDConfig) -> RSTLaw:
    """The velocity PID as ``T Δu = R w - S y`` with ``T = 1`` (2.4.1-2.4.2, 3.3.4-3.3.6).

    Parameters
    ----------
    config
        The PID constants and the form.

    Returns
    -------
    RSTLaw
        ``T = 1``, ``S = K_c [1 + a + b, -(1 + 2b), b]`` (trailing zero dropped when
        τ_D = 0) and ``R`` of the form (module docstring), with ``a = T_s/τ_I`` and
        ``b = τ_D/T_s``.

    Notes
    -----
    Inverting the matching of coefficients gives back the constants: ``K_c = -(s1 + 2 s2)``,
    ``τ_I = -T_s (s1 + 2 s2)/(s0 + s1 + s2)``, ``τ_D = -T_s s2/(s1 + 2 s2)`` (2.4.10),
    which :func:`gpc_ros.control.gpc.pid_equivalent` implements.
    """
    k = config.K_c
    a = config.sample_time_s / config.tau_i_s  # T_s/τ_I
    b = config.tau_d_s / config.sample_time_s  # τ_D/T_s
    s = [k * (1.0 + a + b), -k * (1.0 + 2.0 * b)]  # s0, s1 (2.4.5-2.4.7)
    if b != 0.0:
        s.append(k * b)  # s2 (2.4.8)
    if config.form == 'i_on_sp':
        r = [k * a]  # r0 = K_c T_s/τ_I (2.4.2, 2.4.5)
    elif config.form == 'pi_on_sp':
        r = [k * (1.0 + a), -k]  # h0 = f0 - f2, h1 = f1 + 2 f2 (3.3.5, 3.3.7b)
    else:
        r = list(s)  # R = S, all terms on the error (2.4.1, 3.3.4, 3.3.7a)
    return RSTLaw(T=np.array([1.0]), R=np.array(r), S=np.array(s))


@dataclass(frozen=True, slots=True)
class PIDDiagnostics:
    """What the PID controller reports: its constants and the law it runs."""

    K_c: float
    tau_i_s: float
    tau_d_s: float
    form: str
    design_error: str
    T: tuple[float, ...]
    R: tuple[float, ...]
    S: tuple[float, ...]


class PIDController(LawController):
    """Velocity PID with the controller contract of :class:`gpc_ros.control.gpc.GPCController`.

    ``set_model`` is a no-op that returns True, so the PID can sit in the same adaptive loop as
    GPC and pole placement for comparison runs.
    """

    def __init__(self, config: PIDConfig, *, u0: float = 0.0) -> None:
        self._config = config
        self._law = pid_law(config)
        self._runtime = IncrementalController(self._law, limits=config.limits, u0=u0)

    # -- contract -------------------------------------------------------------------------
    @property
    def config(self) -> PIDConfig:
        return self._config

    @property
    def law(self) -> RSTLaw:
        return self._law

    def set_model(self, A: Poly, B: Poly) -> bool:
        """Accept and ignore a model: a fixed PID does not adapt."""
        return True

    def retune(self, config: PIDConfig) -> None:
        """Use new constants from the next sample on, keeping the signal history (bumpless)."""
        law = pid_law(config)
        self._config = config
        self._law = law
        self._runtime.set_law(law)
        self._runtime.set_limits(config.limits)

    def step(
        self,
        w: float,
        y: float,
        *,
        u_applied: float | None = None,
        v: float | None = None,
    ) -> float:
        """``u(t)`` for setpoint ``w(t)`` and measurement ``y(t)``.

        ``v`` (measured disturbance) is accepted for the common contract; the PID has no
        feedforward, so it is ignored.
        """
        return self._runtime.step(w, y, u_applied=u_applied)

    # -- operator interface ---------------------------------------------------------------

    @property
    def diagnostics(self) -> PIDDiagnostics:
        cfg, law = self._config, self._law
        return PIDDiagnostics(
            K_c=cfg.K_c,
            tau_i_s=cfg.tau_i_s,
            tau_d_s=cfg.tau_d_s,
            form=cfg.form,
            design_error='',
            T=tuple(law.T.tolist()),
            R=tuple(law.R.tolist()),
            S=tuple(law.S.tolist()),
        )


__all__ = ['PIDConfig', 'PIDController', 'PIDDiagnostics', 'PIDForm', 'pid_law']

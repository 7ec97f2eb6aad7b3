"""The incremental control law every controller runs: ``T Δu(t) = R w(t) - S y(t) - V Δv(t)``.

GPC (thesis 2.3.4/2.3.14), pole placement (``G Δu = H w - F y``, 3.1.1, 3.1.21) and the
velocity PID (2.4.1-2.4.2) are all this law with different polynomials, so one runtime does
what a real controller must: actuator saturation and rate limits, anti-windup by using the
*applied* increment in the next sample (7.2.2, 7.2.3), a setpoint prefilter
``w = F_sp y_sp`` (2.1.10), manual/automatic mode with a bumpless transfer, holding the output
on a non-finite measurement, and retuning while running without resetting the signal history.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from gpc_ros.core.poly import Poly, as_poly, format_poly

HISTORY = 64
"""Samples of signal history kept; the longest law polynomial may have this many terms."""


class DesignError(ValueError):
    """The model makes the control law undefined (for example ``B(1) = 0`` in pole placement)."""


def _finite(value: float, name: str) -> float:
    if not math.isfinite(value):
        msg = f'{name}: must be a finite number, got {value!r}'
        raise ValueError(msg)
    return float(value)


@dataclass(frozen=True, slots=True)
class ActuatorLimits:
    """Absolute limits ``u_min <= u <= u_max`` and a rate limit ``|Δu| <= du_max`` per sample."""

    u_min: float = -math.inf
    u_max: float = math.inf
    du_max: float = math.inf

    def __post_init__(self) -> None:
        for name in ('u_min', 'u_max', 'du_max'):
            if math.isnan(getattr(self, name)):
                msg = f'{name}: must be a number, got nan'
                raise ValueError(msg)
        if not self.u_min < self.u_max:
            msg = f'u_min: must be below u_max={self.u_max!r}, got {self.u_min!r}'
            raise ValueError(msg)
        if not self.du_max > 0:
            msg = f'du_max: must be positive, got {self.du_max!r}'
            raise ValueError(msg)

    def clamp(self, u: float) -> float:
        return min(max(u, self.u_min), self.u_max)


@dataclass(frozen=True, slots=True)
class RSTLaw:
    """``T(q^-1) Δu(t) = R(q^-1) w(t) - S(q^-1) y(t) - V(q^-1) Δv(t)`` (thesis 2.3.4).

    ``t0 = T[0]`` must be non-zero. ``R`` acts on the (prefiltered) setpoint sequence, ``S`` on
    the measurement, ``V`` on increments of a measured disturbance (feedforward).
    """

    T: Poly
    R: Poly
    S: Poly
    V: Poly = field(default_factory=lambda: np.zeros(1))

    def __post_init__(self) -> None:
        for name in ('T', 'R', 'S', 'V'):
            p = as_poly(getattr(self, name), name=name)
            if p.size > HISTORY:
                msg = f'{name}: at most {HISTORY} coefficients, got {p.size}'
                raise ValueError(msg)
            object.__setattr__(self, name, p)
        if self.T[0] == 0.0:
            msg = f'T: leading coefficient must be non-zero, got {format_poly(self.T)}'
            raise DesignError(msg)


Mode = Literal['auto', 'manual']


def validate_prefilter(num: Poly, den: Poly) -> None:
    """Check a setpoint prefilter ``F_sp = num/den``: ``F_sp(1) = 1``, stable (2.1.10, 4.6).

    Raises
    ------
    ValueError
        Naming ``fsp_num/fsp_den`` and the polynomials.
    """
    den1 = float(np.sum(den))
    if (
        den[0] == 0.0
        or den1 == 0.0
        or not math.isclose(float(np.sum(num)) / den1, 1.0, rel_tol=1e-6)
    ):
        msg = (
            f'fsp_num/fsp_den: the prefilter must have F_sp(1) = 1 and a non-zero leading '
            f'denominator, got ({format_poly(num)})/({format_poly(den)})'
        )
        raise ValueError(msg)
    if den.size > 1 and float(np.max(np.abs(np.roots(den)))) >= 1.0:
        msg = f'fsp_den: the prefilter must be stable, got {format_poly(den)}'
        raise ValueError(msg)


class IncrementalController:
    """Runs an :class:`RSTLaw` sample by sample.

    Histories are kept most-recent-first: ``w[0] = w(t)``, ``du[0] = Δu(t-1)`` (applied).
    """

    def __init__(
        self,
        law: RSTLaw | None,
        *,
        limits: ActuatorLimits | None = None,
        prefilter: tuple[Poly, Poly] | None = None,
        u0: float = 0.0,
    ) -> None:
        self._limits = limits or ActuatorLimits()
        self._law: RSTLaw | None = None
        self._raw: tuple[tuple[float, ...], ...] | None = None
        self._coeffs: tuple[list[float], list[float], list[float], list[float], float] | None
        self._coeffs = None
        self._prefilter: tuple[list[float], list[float]] | None = None
        self._u0 = _finite(u0, 'u0')
        self.mode: Mode = 'auto'
        self.manual_output = self._u0
        self.last_event = ''
        self.planner: Callable[[float], float] | None = None
        """Maps the law's increment to the one applied (constrained GPC); None: the law's."""
        if law is not None:
            self.set_law(law)
        self.set_prefilter(prefilter)
        self.reset()

    # -- configuration --------------------------------------------------------------------
    @property
    def law(self) -> RSTLaw | None:
        """The law in use (built on demand when it was set from coefficients)."""
        if self._law is None and self._raw is not None:
            T, R, S, V = self._raw
            self._law = RSTLaw(T=np.array(T), R=np.array(R), S=np.array(S), V=np.array(V))
        return self._law

    @property
    def limits(self) -> ActuatorLimits:
        return self._limits

    def set_law(self, law: RSTLaw) -> None:
        """Use ``law`` from the next sample on; the signal history is kept (bumpless retune)."""
        self.set_coefficients(law.T.tolist(), law.R.tolist(), law.S.tolist(), law.V.tolist())
        self._law = law

    def set_coefficients(
        self,
        T: list[float] | tuple[float, ...],
        R: list[float] | tuple[float, ...],
        S: list[float] | tuple[float, ...],
        V: list[float] | tuple[float, ...] = (0.0,),
    ) -> None:
        """:meth:`set_law` for coefficients a design already checked (the per-sample path)."""
        t0 = float(T[0])
        if t0 == 0.0 or max(len(T), len(R), len(S), len(V)) > HISTORY:
            msg = f'T: leading coefficient must be non-zero and lengths <= {HISTORY}, got {T!r}'
            raise DesignError(msg)
        self._law = None
        self._raw = (tuple(T), tuple(R), tuple(S), tuple(V))
        self._coeffs = (
            [c / t0 for c in R],
            [c / t0 for c in S],
            [c / t0 for c in V],
            [c / t0 for c in T[1:]],
            t0,
        )

    def set_limits(self, limits: ActuatorLimits) -> None:
        self._limits = limits

    def set_prefilter(self, prefilter: tuple[Poly, Poly] | None) -> None:
        """Setpoint prefilter ``F_sp = num/den`` with ``F_sp(1) = 1`` (thesis 2.1.10, 4.6)."""
        if prefilter is None:
            self._prefilter = None
            return
        num = as_poly(prefilter[0], name='F_sp numerator')
        den = as_poly(prefilter[1], name='F_sp denominator')
        if den[0] == 0.0:
            msg = f'F_sp denominator: leading coefficient must be non-zero, got {den.tolist()}'
            raise ValueError(msg)
        gain = float(np.sum(num) / np.sum(den)) if np.sum(den) != 0 else math.inf
        if not math.isclose(gain, 1.0, rel_tol=1e-6):
            msg = f'F_sp: steady-state gain F_sp(1) must be 1, got {gain:.6g}'
            raise ValueError(msg)
        d0 = float(den[0])
        self._prefilter = ([c / d0 for c in num.tolist()], [c / d0 for c in den.tolist()[1:]])

    # -- state ----------------------------------------------------------------------------
    def reset(self, u: float | None = None, y: float = 0.0) -> None:
        """Start from rest at output ``u`` (default ``u0``) with ``y``, ``w`` at ``y``."""
        u_start = self._u0 if u is None else _finite(u, 'u')
        y_start = _finite(y, 'y')
        self._u = u_start
        self._y = [y_start] * HISTORY
        self._w = [y_start] * HISTORY
        self._ysp = [y_start] * HISTORY
        self._du = [0.0] * HISTORY
        self._dv = [0.0] * HISTORY
        self._v_last: float | None = None
        self.last_event = ''

    @property
    def u(self) -> float:
        """The control value applied last (after limits, or as reported by the actuator)."""
        return self._u

    @property
    def w(self) -> float:
        """The prefiltered setpoint used at the last sample."""
        return self._w[0]

    @property
    def last_y(self) -> float:
        """The measurement stored at the last sample (a repeat when it was held)."""
        return self._y[0]

    @property
    def last_du(self) -> float:
        """The last applied increment (``Δu(t-1)`` before the step of sample t)."""
        return self._du[0]

    @property
    def last_dv(self) -> float:
        """The measured-disturbance increment stored at the last sample."""
        return self._dv[0]

    def histories(self) -> tuple[list[float], list[float], list[float]]:
        """Copies of the y, applied Δu and Δv histories, most recent first."""
        return list(self._y), list(self._du), list(self._dv)

    def set_mode(self, mode: Mode, manual_output: float | None = None) -> None:
        """Switch between automatic and manual; manual holds ``manual_output`` (default: the
        current output). The return to automatic is bumpless (setpoint tracking in manual)."""
        if mode not in ('auto', 'manual'):
            msg = f"mode: must be 'auto' or 'manual', got {mode!r}"
            raise ValueError(msg)
        if manual_output is not None:
            if not math.isfinite(manual_output):
                msg = f'manual_output: must be finite, got {manual_output!r}'
                raise ValueError(msg)
            self.manual_output = manual_output
        elif mode == 'manual':
            self.manual_output = self._u
        self.mode = mode

    def track(self, u_applied: float) -> None:
        """Report what the actuator actually applied at ``t-1`` (anti-windup, 7.2.2)."""
        if not math.isfinite(u_applied):
            return
        self._du[0] += u_applied - self._u
        self._u = u_applied

    # -- the step ---------------------------------------------------------------------
    def step(
        self,
        w: float,
        y: float,
        *,
        u_applied: float | None = None,
        v: float | None = None,
        w_eff: float | None = None,
    ) -> float:
        """Return ``u(t)``.

        Parameters
        ----------
        w
            Setpoint ``y_sp(t)`` (before the prefilter).
        y
            Measurement ``y(t)``. A non-finite value holds the output and is not stored.
        u_applied
            The value the actuator applied at ``t-1`` if it differs from the last output.
        v
            Measured disturbance ``v(t)`` for feedforward.
        w_eff
            Replaces the prefiltered setpoint at ``t`` (GPC with known future setpoints).
        """
        if u_applied is not None:
            self.track(u_applied)
        if not (math.isfinite(y) and math.isfinite(w)):
            # Hold: the sample is stored as a repeat of the last good one, so the histories
            # stay aligned and nothing non-finite enters them.
            self.last_event = f'held output: non-finite input (w={w!r}, y={y!r})'
            for history in (self._y, self._w, self._ysp):
                self._push(history, history[0])
            self._push(self._dv, 0.0)
            self._push(self._du, 0.0)
            return self._u
        dv = 0.0
        if v is not None and math.isfinite(v):
            dv = 0.0 if self._v_last is None else v - self._v_last
            self._v_last = v
        self._push(self._ysp, w)
        w_f = self._filter_setpoint(self._prefilter) if self._prefilter is not None else w
        if w_eff is not None and math.isfinite(w_eff):
            w_f = w_eff
        self._push(self._y, y)
        self._push(self._dv, dv)
        if self.mode == 'manual' or self._coeffs is None:
            # Setpoint tracking keeps the transfer to automatic bumpless (thesis 7.2.3).
            self._push(self._w, y)
            target = self.manual_output if self.mode == 'manual' else self._u
            self.last_event = '' if self._coeffs is not None else 'held output: no control law'
            return self._apply(target - self._u)
        self._push(self._w, w_f)
        R, S, V, T_tail, _ = self._coeffs
        acc = 0.0
        w_hist, y_hist, dv_hist, du_hist = self._w, self._y, self._dv, self._du
        for i, c in enumerate(R):
            acc += c * w_hist[i]
        for i, c in enumerate(S):
            acc -= c * y_hist[i]
        for i, c in enumerate(V):
            acc -= c * dv_hist[i]
        for i, c in enumerate(T_tail):
            acc -= c * du_hist[i]  # T_i Δu(t-i), i >= 1
        self.last_event = ''
        if self.planner is not None:
            acc = self.planner(acc)
        return self._apply(acc)

    def _apply(self, du: float) -> float:
        lim = self._limits
        if not math.isfinite(self._u + du):
            # A law accepted with finite coefficients can still overflow: K_c = 1e307 with
            # T_s/tau_I = 10 (S = [1.1e308, -1e307]) passes u = 1.99e308 in two samples, and
            # with the default limits (+-inf) nothing clamps it. Hold the output (no
            # increment), as for a non-finite input, so no inf or nan ever leaves the law.
            self.last_event = f'held output: the increment {du!r} takes u past the float range'
            du = 0.0
        du = min(max(du, -lim.du_max), lim.du_max)
        u = lim.clamp(self._u + du)
        if u != self._u + du:
            self.last_event = f'saturated at {u:.6g}'
        # Anti-windup: the next increment uses what was applied (thesis 7.2.2).
        self._push(self._du, u - self._u)
        self._u = u
        return u

    def _filter_setpoint(self, prefilter: tuple[list[float], list[float]]) -> float:
        num, den_tail = prefilter
        acc = 0.0
        for i, c in enumerate(num):
            acc += c * self._ysp[i]
        for i, c in enumerate(den_tail):
            acc -= c * self._w[i]  # w(t-1-i) is still at index i before the push
        return acc

    @staticmethod
    def _push(history: list[float], value: float) -> None:
        history.pop()
        history.insert(0, value)


class LawController:
    """What the GPC, pole-placement and PID controllers share: the law runtime they drive and
    the operator interface on it. Subclasses set ``self._runtime``."""

    _runtime: IncrementalController

    @property
    def runtime(self) -> IncrementalController:
        return self._runtime

    def reset(self, u: float | None = None, y: float = 0.0) -> None:
        """Start from rest at output ``u`` with measurement ``y`` (see the runtime's reset)."""
        self._runtime.reset(u, y)

    def set_mode(self, mode: Mode, manual_output: float | None = None) -> None:
        """Manual/automatic (see :meth:`IncrementalController.set_mode`)."""
        self._runtime.set_mode(mode, manual_output)

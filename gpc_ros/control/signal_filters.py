"""The constrained GPC's signal filters: y/(C P_d), y/C, Δu/C and Δv/C kept sample by sample.

It holds :class:`SignalFilters`, the filtered histories the constrained GPC's free responses
(2.2.12) read each sample, and builds the planner's inputs from them (its ``z`` vector and its
:class:`~gpc_ros.control.constrained_gpc.SignalState`); the controller wrapper
(:mod:`gpc_ros.control.gpc_controller`) keeps one. It may import
:mod:`gpc_ros.control.constrained_gpc` (the state it fills) and NumPy; not the controller.
"""

from __future__ import annotations

import math

import numpy as np

from gpc_ros.control.constrained_gpc import Array, SignalState


class SignalFilters:
    """``y/(C P_d)``, ``y/C``, ``Δu/C`` and ``Δv/C`` kept sample by sample (most recent first).

    They depend on the tuning (C_c, P_d) only, not on the model, so a model update every sample
    does not disturb them. ``push_du`` takes Δu(t-1) at the start of sample t (after the
    actuator's report), ``push_y``/``push_dv`` take y(t) and Δv(t) at its end. Plain lists:
    the filters have a few terms, numpy's call overhead would dominate.
    """

    def __init__(self, c: list[float], pd: list[float], *, length: int) -> None:
        cpd = np.convolve(c, pd).tolist()
        self._c_tail = [float(x) for x in c[1:]]
        self._cpd_tail = [float(x) for x in cpd[1:]]
        self._c1 = math.fsum(c)
        self._cpd1 = math.fsum(cpd)
        self.length = max(length, len(self._cpd_tail) + 1)
        self.yf = [0.0] * self.length
        self.y1f = [0.0] * self.length
        self.duf = [0.0] * self.length
        self.dvf = [0.0] * self.length

    def reset(self, y: float) -> None:
        """At rest at ``y``: the filtered y at their steady values, the increments zero."""
        n = self.length
        self.yf = [y / self._cpd1] * n
        self.y1f = [y / self._c1] * n
        self.duf = [0.0] * n
        self.dvf = [0.0] * n

    def refilter(self, y: list[float], du: list[float], dv: list[float]) -> None:
        """Rebuild after sample t from raw histories, most recent first, at rest before them.

        ``y[0]`` = y(t), ``dv[0]`` = Δv(t), ``du[0]`` = Δu(t): that one is left for the
        ``push_du`` of sample t+1, as in the sample-by-sample order.
        """
        self.reset(y[-1])
        for k in range(len(y) - 1, -1, -1):
            self.push_du(du[k + 1] if k + 1 < len(du) else 0.0)
            self.push_y(y[k])
            self.push_dv(dv[k])

    @staticmethod
    def _filtered(value: float, tail: list[float], history: list[float]) -> float:
        """``x/D`` at t from x(t): ``x(t) - Σ_i d_i (x/D)(t-i)``."""
        for d_i, h_i in zip(tail, history, strict=False):
            value -= d_i * h_i
        return value

    def peek_y(self, y: float) -> tuple[float, float]:
        """``(y/(C P_d), y/C)`` at t for a new y(t), not yet stored."""
        return self._filtered(y, self._cpd_tail, self.yf), self._filtered(
            y, self._c_tail, self.y1f
        )

    def push_y(self, y: float) -> None:
        yf, y1f = self.peek_y(y)
        _shift_in(self.yf, yf)
        _shift_in(self.y1f, y1f)

    def push_du(self, du: float) -> None:
        _shift_in(self.duf, self._filtered(du, self._c_tail, self.duf))

    def push_dv(self, dv: float) -> None:
        _shift_in(self.dvf, self._filtered(dv, self._c_tail, self.dvf))

    def vector(self, y: float, *, dv: float, w: float, layout: tuple[int, ...]) -> Array:
        """``z`` of :meth:`ConstrainedPlanner.solve_vector` for a new y(t), Δv(t) and the
        setpoint w held over the horizon: the first ``layout`` entries of y^f (from t), Δu^f
        (from t-1) and, with a third width, Δv(t) and Δv^f (from t-1), then w; the values of
        :meth:`state`, in one array."""
        n_f, n_g, *n_d = layout
        yf = self._filtered(y, self._cpd_tail, self.yf)
        values = [yf, *self.yf[: n_f - 1], *self.duf[:n_g]]
        if n_d:
            values += [dv, *self.dvf[: n_d[0]]]
        values.append(w)
        return np.array(values)

    def state(
        self, y: float, *, dv: float, u_prev: float, w: Array, columns: int | None = None
    ) -> SignalState:
        """The :class:`SignalState` of sample t for y(t), Δv(t), u(t-1) and the setpoints;
        ``columns`` histories' entries (all by default)."""
        n = self.length if columns is None else min(columns, self.length)
        yf, y1f = self.peek_y(y)
        return SignalState(
            yf=np.array([yf, *self.yf[: n - 1]]),
            y1f=np.array([y1f, *self.y1f[: n - 1]]),
            duf=np.array(self.duf[:n]),
            dv=dv,
            dvf=np.array(self.dvf[:n]),
            u_prev=u_prev,
            w=w,
        )


def _shift_in(history: list[float], value: float) -> None:
    history.pop()
    history.insert(0, value)

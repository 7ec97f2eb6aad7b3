"""Constrained GPC: the GPC cost minimised over the NU future moves under limits, a QP a sample.

The predictions are those of :mod:`gpc_ros.gpc` (thesis 2.2.16-2.2.32). For j = N1..N2,

    ψ̂(t+j) = Σ_k g̃_{j-1-k} Δu(t+k) + f_j                                       (2.2.20)
    f_j = F_j y^f(t) + Ḡ_j Δu^f(t-1) + d̃_{j-1} Δv(t) + D̄_j Δv^f(t-1)          (2.2.12)

with ``y^f = y/(C P_d)``, ``Δu^f = Δu/C``, ``Δv^f = Δv/C`` and ψ = P y. Written with
``x = [Δu(t) .. Δu(t+NU-1)]`` and ``G_r`` of (2.1.20), the GPC cost (2.1.12)

    J = |G_r x + f - w|² + λ |x|² = xᵀ H x - 2 (G_rᵀ(w - f))ᵀ x + const,  H = G_rᵀG_r + λI

is minimised subject to, for k = 0..NU-1 (beyond NU the moves are zero, 2.1.19):

- ``-du_max <= Δu(t+k) <= du_max``  (rate),
- ``u_min <= u(t-1) + Σ_{i<=k} Δu(t+i) <= u_max``  (amplitude), and
- ``y_min <= ŷ(t+j) <= y_max`` for j = N1..N2, soft: when no plan meets it, a second QP adds
  one slack ε >= 0 to both sides with the cost ``slack_weight ε²``. ŷ is predicted with P = 1
  (the same recursion with ``P_n = P_d = 1``), so the limit is on y, not on ψ = P y.

The first move is applied (receding horizon). When the unconstrained plan
``x* = H^-1 G_rᵀ(w - f)`` meets every limit, the unconstrained law's own move is kept (the same
u, not a nearby one: no QP is solved); otherwise the QP is solved by DAQP (a dual active-set
solver for small dense QPs), whose workspace holds the factorisation of H and the last active set
(warm start) and is set up again only when the design changes. When the output of the plant
starts outside the amplitude range, the bounds of step k are widened to what the rate limit can
reach, so the hard part is always feasible. If the solver fails, the unconstrained move clipped
to the limits is used and the sample is reported (:attr:`PlanResult.status` ``'fallback'``).
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import daqp
import numpy as np
import numpy.typing as npt

from gpc_ros.core.lazy import lazy_module

_lapack = lazy_module('scipy.linalg.lapack', globals(), '_lapack')

Array = npt.NDArray[np.float64]

Status = Literal['unconstrained', 'optimal', 'softened', 'fallback']

_ITER_LIMIT = 1000
_SETTINGS: dict[str, float] = {'iter_limit': _ITER_LIMIT, 'primal_tol': 1e-10, 'eps_prox': 0.0}
"""DAQP's settings, the same for a one-shot solve and a workspace."""


@dataclass(frozen=True, slots=True)
class GPCConstraints:
    """Limits the constrained GPC plans with; all at their defaults = the unconstrained law.

    Attributes
    ----------
    u_min, u_max
        Amplitude limits on u over the control horizon (hard).
    du_max
        Rate limit ``|Δu| <= du_max`` per sample over the control horizon (hard).
    y_min, y_max
        Output limits on the predicted y over N1..N2 (soft, with a weighted slack).
    slack_weight
        Weight of ε² when the output limits cannot be met (larger: softer the violation).
    """

    u_min: float = field(default=-math.inf, metadata={'doc': 'planned u >= u_min (hard)'})
    u_max: float = field(default=math.inf, metadata={'doc': 'planned u <= u_max (hard)'})
    du_max: float = field(
        default=math.inf, metadata={'doc': 'planned |Δu| <= du_max per sample (hard)'}
    )
    y_min: float = field(default=-math.inf, metadata={'doc': 'predicted y >= y_min (soft)'})
    y_max: float = field(default=math.inf, metadata={'doc': 'predicted y <= y_max (soft)'})
    slack_weight: float = field(
        default=1e4,
        metadata={
            'doc': 'weight of the squared output-limit slack ε² (used when y limits conflict)',
            'range': (1e-6, 1e12),
        },
    )

    def __post_init__(self) -> None:
        for name in ('u_min', 'u_max', 'du_max', 'y_min', 'y_max', 'slack_weight'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                msg = f'constraints.{name}: must be a number, got {value!r}'
                raise ValueError(msg)
            if math.isnan(value):
                msg = f'constraints.{name}: must be a number, got nan'
                raise ValueError(msg)
        if not self.u_min < self.u_max:
            msg = f'constraints.u_min: must be below u_max={self.u_max!r}, got {self.u_min!r}'
            raise ValueError(msg)
        if not self.du_max > 0:
            msg = f'constraints.du_max: must be positive, got {self.du_max!r}'
            raise ValueError(msg)
        if not self.y_min < self.y_max:
            msg = f'constraints.y_min: must be below y_max={self.y_max!r}, got {self.y_min!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.slack_weight) and self.slack_weight > 0):
            msg = (
                f'constraints.slack_weight: must be a positive finite number, '
                f'got {self.slack_weight!r}'
            )
            raise ValueError(msg)

    @property
    def active(self) -> bool:
        """True when any limit is set (finite)."""
        return self.has_input or self.has_output

    @property
    def has_input(self) -> bool:
        return math.isfinite(self.du_max) or self.has_amplitude

    @property
    def has_amplitude(self) -> bool:
        return math.isfinite(self.u_min) or math.isfinite(self.u_max)

    @property
    def has_output(self) -> bool:
        return math.isfinite(self.y_min) or math.isfinite(self.y_max)


@dataclass(frozen=True, slots=True)
class Predictions:
    """The prediction of rows j = N1..N2 as matrices (see the module docstring).

    ``G`` is G_r (rows x NU); ``F``, ``Gbar``, ``Dbar`` hold the coefficients of F_j, Ḡ_j,
    D̄_j by row; ``d0`` holds d̃_{j-1} (``d0`` and ``Dbar`` are None without feedforward).
    ``M`` (when given) is ``[F | Ḡ | d̃ | D̄ | -1]``, of which the others are views: ``M z``
    = f - w for ``z`` = [y^f, Δu^f, Δv(t), Δv^f, w] (:meth:`SignalFilters.vector`).
    """

    G: Array
    F: Array
    Gbar: Array
    d0: Array | None
    Dbar: Array | None
    M: Array | None = None

    def free_response(self, yf: Array, duf: Array, dv: float, dvf: Array) -> Array:
        """``f_j`` for j = N1..N2 from histories most-recent-first (2.2.12, 2.2.20)."""
        f: Array = self.F @ yf[: self.F.shape[1]] + self.Gbar @ duf[: self.Gbar.shape[1]]
        if self.d0 is not None and self.Dbar is not None:
            f = f + self.d0 * dv + self.Dbar @ dvf[: self.Dbar.shape[1]]
        return f


def step_matrix(g: npt.ArrayLike, n1: int, n2: int, nu: int) -> Array:
    """G_r of (2.1.20): row j - N1 holds g̃_{j-1-k} for k = 0..NU-1 (zero below index 0)."""
    g0 = np.concatenate(([0.0], np.asarray(g, dtype=float)))  # g0[i + 1] = g̃_i, g0[0] = 0
    index = np.arange(n1, n2 + 1)[:, None] - np.arange(nu)[None, :]  # j - k = (j-1-k) + 1
    G: Array = g0[np.maximum(index, 0)]
    return G


def predictions(
    g: list[float],
    F_list: list[list[float]],
    Gbar_list: list[list[float]],
    *,
    n1: int,
    n2: int,
    nu: int,
    d_tilde: list[float] | None = None,
    Dbar_list: list[list[float]] | None = None,
    G: Array | None = None,
) -> Predictions:
    """The matrices of rows N1..N2 from the Diophantine recursion's output (j = 1..N2 lists).

    ``G`` is G_r when the design has already built it. All of them are views of ``M``, built
    in one pass over the lists (one numpy call: the adaptive loop builds them every sample).
    """
    n_f, n_g = len(F_list[0]), len(Gbar_list[0])
    flat: list[float] = []  # row j of M: F_j, Ḡ_j (, d̃_{j-1}, D̄_j), -1
    if d_tilde is None or Dbar_list is None:
        widths = [n_f, n_g, 1]
        for F_j, G_j in zip(F_list[n1 - 1 : n2], Gbar_list[n1 - 1 : n2], strict=True):
            flat += F_j
            flat += G_j
            flat.append(-1.0)
    else:
        widths = [n_f, n_g, 1, len(Dbar_list[0]), 1]
        rows = zip(
            F_list[n1 - 1 : n2],
            Gbar_list[n1 - 1 : n2],
            d_tilde[n1 - 1 : n2],
            Dbar_list[n1 - 1 : n2],
            strict=True,
        )
        for F_j, G_j, d_j, D_j in rows:
            flat += F_j
            flat += G_j
            flat.append(d_j)
            flat += D_j
            flat.append(-1.0)
    # fromiter: a list of floats without np.array's type and shape discovery (half the time)
    M = np.fromiter(flat, np.float64, len(flat)).reshape(n2 - n1 + 1, sum(widths))
    n_f, n_fg = widths[0], widths[0] + widths[1]
    d0 = Dbar = None
    if len(widths) == 5:
        d0, Dbar = M[:, n_fg], M[:, n_fg + 1 : -1]
    return Predictions(
        G=step_matrix(g, n1, n2, nu) if G is None else G,
        F=M[:, :n_f],
        Gbar=M[:, n_f:n_fg],
        d0=d0,
        Dbar=Dbar,
        M=M,
    )


@dataclass(frozen=True, slots=True)
class PlanResult:
    """One sample of the constrained law.

    ``du`` is the first move Δu(t); ``plan`` all NU moves; ``active`` the number of limits
    in the QP's active set (non-zero multiplier; 0 when the unconstrained plan is inside);
    ``slack`` the output-limit slack ε; ``detail`` says why on a fallback.
    """

    du: float
    plan: tuple[float, ...]
    status: Status
    active: int
    slack: float = 0.0
    iterations: int = 0
    detail: str = ''
    predicted_first: float = math.nan
    """The first move of the unconstrained plan x* = H^-1 G_rᵀ(w - f) from the predictions."""


@dataclass(frozen=True, slots=True)
class SignalState:
    """What the plan needs at time t (histories most recent first).

    ``yf`` = y^f(t), y^f(t-1), ... (cost predictor), ``y1f`` the same for the output
    predictor (y/C), ``duf`` = Δu^f(t-1), ..., ``dv`` = Δv(t), ``dvf`` = Δv^f(t-1), ...,
    ``u_prev`` = u(t-1), ``w`` = w(t+N1) .. w(t+N2).
    """

    yf: Array
    y1f: Array
    duf: Array
    dv: float
    dvf: Array
    u_prev: float
    w: Array


class ConstrainedPlanner:
    """The QP of one design (model + tuning); :meth:`solve` runs a sample.

    The matrices depend on the design only; the DAQP workspace (factorisation of H, active
    set) is built at the first sample that needs a QP and reused while the design is the same.
    """

    def __init__(
        self,
        cost: Predictions,
        output: Predictions,
        *,
        lam: float,
        constraints: GPCConstraints,
        cholesky: Array | None = None,
        hessian: Array | None = None,
    ) -> None:
        self.cost = cost
        self.output = output
        self.constraints = constraints
        G = cost.G
        nu = G.shape[1]
        self.nu = nu
        if hessian is None:
            hessian = G.T @ G  # G_rᵀG_r + λI                                       (2.1.21)
            hessian.flat[:: nu + 1] += lam
        self.H: Array = hessian
        # The design's Cholesky factor of H is reused when it has one (NU > 1).
        self._L: Array = np.asarray(np.linalg.cholesky(hessian) if cholesky is None else cholesky)
        # The cost's free response and setpoints as one product M z = f - w, z = [y^f, Δu^f,
        # Δv(t), Δv^f, w] (SignalFilters.vector), so the unconstrained plan x* = K (w - f) is
        # one small product per sample, x* = -(K M) z, while no limit binds; K M = H^-1 G_rᵀM
        # by one LAPACK solve on the design's factor.
        M = cost.M
        if M is None:
            blocks = [cost.F, cost.Gbar]
            if cost.d0 is not None and cost.Dbar is not None:
                blocks += [cost.d0[:, None], cost.Dbar]
            M = np.hstack([*blocks, np.full((G.shape[0], 1), -1.0)])
        self._M: Array = M
        self._GtM: Array = G.T @ M  # G_rᵀM: the QP's gradient is G_rᵀ(f - w) = G_rᵀM z
        self._plan_matrix: Array = self._solve_h(self._GtM)  # K M
        widths = (cost.F.shape[1], cost.Gbar.shape[1])
        self.layout: tuple[int, ...] = (
            widths if cost.Dbar is None else (*widths, cost.Dbar.shape[1])
        )
        """Widths of ``z``'s history parts: F_j, Ḡ_j (and D̄_j with feedforward)."""
        columns = max(*widths, output.F.shape[1], output.Gbar.shape[1], *self.layout[2:])
        if output.Dbar is not None:
            columns = max(columns, output.Dbar.shape[1])
        self.columns = columns
        """History entries the free responses use (:meth:`SignalFilters.state`)."""
        self._limits = _input_limits(constraints, nu)
        """The u and Δu rows of the QP: they depend on the limits and NU, not on the model."""
        self._hard: daqp.Model | None = None
        self._soft: daqp.Model | None = None
        self._matrices: dict[str, tuple[Array, Array]] = {}
        """H and A of the 'hard' and 'soft' QPs, built at their first solve."""
        self._one_shot: set[str] = set()
        """The QPs solved once without a workspace (the next one builds it)."""

    def __deepcopy__(self, memo: dict[int, Any]) -> ConstrainedPlanner:
        """A copy with its own (not yet built) DAQP workspaces: the solver's model is a C
        object that cannot be copied, and a copy's first QP builds its own (the controller
        node retunes a copy to check a new tuning)."""
        new = object.__new__(ConstrainedPlanner)
        memo[id(self)] = new
        for name, value in vars(self).items():
            fresh = None if name in ('_hard', '_soft') else copy.deepcopy(value, memo)
            setattr(new, name, fresh)
        return new

    def _solve_h(self, rhs: Array) -> Array:
        """``H^-1 rhs`` by the Cholesky factor (LAPACK potrs)."""
        out, info = _lapack.dpotrs(self._L, rhs, lower=1)
        if info != 0:
            msg = f'H: the Cholesky solve failed (LAPACK info {info})'
            raise ValueError(msg)
        result: Array = out
        return result

    @property
    def law_row(self) -> list[float]:
        """The first row of K M: ``Σ_j h_j [F_j | Ḡ_j (| d̃_{j-1} | D̄_j) | -1]``, the sums
        the law's S, T (and V) are made of (2.3.14), h the first row of K."""
        row: list[float] = self._plan_matrix[0].tolist()
        return row

    @functools.cached_property
    def K(self) -> Array:
        """``K = H^-1 G_rᵀ``: x* = K (w - f); its first row is the law's h (2.3.3)."""
        return self._solve_h(np.ascontiguousarray(self.cost.G.T))

    # -- the sample ----------------------------------------------------------------------
    def unconstrained(self, s: SignalState) -> tuple[Array, Array]:
        """The unconstrained plan ``x*`` and the cost predictor's free response f."""
        f = self.cost.free_response(s.yf, s.duf, s.dv, s.dvf)
        return self.K @ (s.w - f), f

    def vector(self, s: SignalState) -> Array:
        """``z`` of :meth:`solve_vector` from a :class:`SignalState` (its w not in it: 0)."""
        n_f, n_g, *n_d = self.layout
        parts = [s.yf[:n_f], s.duf[:n_g]]
        if n_d:
            parts += [np.array([s.dv]), s.dvf[: n_d[0]]]
        z: Array = np.concatenate([*parts, [0.0]])
        return z

    def solve(self, s: SignalState, *, law_move: float | None = None) -> PlanResult:
        """The constrained plan of one sample (never raises for finite inputs).

        ``law_move`` is the unconstrained law's own Δu(t): the plan checked against the limits
        is then ``x*`` with its first move replaced by it, and that move is kept when the
        plan is inside them. (They are equal to rounding unless earlier moves were not the
        law's, after limits or manual mode with C P_d != 1: the law's T then remembers them.)
        """
        fy: Array | None = None
        if self.constraints.has_output:
            fy = self.output.free_response(s.y1f, s.duf, s.dv, s.dvf)
        return self.solve_vector(
            self.vector(s), w_future=s.w, u_prev=s.u_prev, law_move=law_move, fy=fy
        )

    def solve_vector(
        self,
        z: Array,
        *,
        u_prev: float,
        w_future: Array | None = None,
        law_move: float | None = None,
        fy: Array | None = None,
    ) -> PlanResult:
        """:meth:`solve` from ``z`` = [y^f(t).., Δu^f(t-1).., (Δv(t), Δv^f(t-1)..), w], the
        widths of :attr:`layout` (:meth:`SignalFilters.vector`; w is the setpoint held over
        the horizon, or 0 with the setpoints ``w_future`` of rows N1..N2) and, with output
        limits, the output's free response ``fy``."""
        KM_z = self._plan_matrix @ z
        if w_future is None:
            plan = [-v for v in KM_z.tolist()]  # x* = K (w - f) = -(K M) z          (2.1.21)
        else:
            plan = (self.K @ w_future - KM_z).tolist()
        first = plan[0]
        if law_move is not None:
            plan[0] = law_move
        if self._inside(plan, u_prev, fy):
            return PlanResult(plan[0], tuple(plan), 'unconstrained', 0, predicted_first=first)
        x_check = np.array(plan)
        grad = self._GtM @ z  # J/2 = ½xᵀHx + gradᵀx + const, grad = G_rᵀ(f - w)
        if w_future is not None:
            grad -= self.cost.G.T @ w_future
        lo, hi = self._limits.bounds(u_prev)  # Δu rows, then u rows (with amplitude limits)
        try:
            return self._solve_qp(grad, lo, hi, fy, x_check, first)
        except (ValueError, ArithmeticError, RuntimeError) as exc:  # the solver's own errors
            return self._fallback(x_check, f'solver error: {exc}', first, (lo, hi))

    def _inside(self, x: list[float], u_prev: float, fy: Array | None) -> bool:
        """Whether the plan meets every limit (plain floats: NU is small)."""
        c = self.constraints
        du_max = c.du_max
        lo0, hi0 = c.u_min - u_prev, c.u_max - u_prev
        total = 0.0
        for k, dx in enumerate(x, 1):
            if dx > du_max or dx < -du_max:
                return False
            total += dx  # u(t+k-1) - u(t-1)
            reach = k * du_max  # the bounds of _InputLimits.bounds, term by term
            if total < min(lo0, reach) or total > max(hi0, -reach):
                return False
        if fy is not None:
            y = fy + self.output.G @ np.array(x)
            if float(y.min()) < c.y_min or float(y.max()) > c.y_max:
                return False
        return True

    def _solve_qp(  # noqa: PLR0917  (private; the values of one sample)
        self,
        grad: Array,
        lo: Array,
        hi: Array,
        fy: Array | None,
        x_unc: Array,
        first: float,
    ) -> PlanResult:
        """The QP of the hard limits; ``lo``, ``hi`` bound the Δu and u rows (simple bounds
        first, :meth:`_InputLimits.bounds`), the output rows are added here."""
        c = self.constraints
        limits = self._limits
        if fy is not None:
            lo = np.concatenate((lo, c.y_min - fy))
            hi = np.concatenate((hi, c.y_max - fy))
        if 'hard' not in self._matrices:
            A = limits.rows if fy is None else np.vstack((limits.rows, self.output.G))
            self._matrices['hard'] = (self.H, A)
        x, flag, info = self._daqp('hard', grad, hi, lo)
        if flag > 0:
            return PlanResult(
                limits.clip_first(float(x[0]), lo, hi),
                tuple(x.tolist()),
                'optimal',
                int(np.count_nonzero(info['lam'])),  # the limits in the active set
                iterations=int(info['iterations']),
                predicted_first=first,
            )
        if flag != -1 or fy is None:  # -1: infeasible (only the soft output limits can be)
            return self._fallback(x_unc, f'DAQP exit flag {flag}', first, (lo, hi))
        return self._solve_softened(grad, lo, hi, fy, x_unc, first)

    def _solve_softened(  # noqa: PLR0917  (private; the values of one sample)
        self,
        grad: Array,
        lo_hard: Array,
        hi_hard: Array,
        fy: Array,
        x_unc: Array,
        first: float,
    ) -> PlanResult:
        """Output limits with one slack ε >= 0: ``y_min - ε <= ŷ <= y_max + ε``."""
        c = self.constraints
        nu = self.nu
        Gy = self.output.G
        ny = Gy.shape[0]
        inf = np.full(ny, math.inf)
        du_lo, du_hi = lo_hard[:nu], hi_hard[:nu]
        if c.has_amplitude:
            u_lo, u_hi = lo_hard[nu : 2 * nu], hi_hard[nu : 2 * nu]
        else:  # rows kept with infinite bounds
            u_lo, u_hi = np.full(nu, -math.inf), np.full(nu, math.inf)
        lo = np.concatenate([du_lo, [0.0], u_lo, -inf, c.y_min - fy])
        hi = np.concatenate([du_hi, [math.inf], u_hi, c.y_max - fy, inf])
        g_s = np.append(grad, 0.0)
        if 'soft' not in self._matrices:
            H_s = np.zeros((nu + 1, nu + 1))
            H_s[:nu, :nu] = self.H
            H_s[nu, nu] = c.slack_weight
            A_u = np.hstack([_lower_ones(nu), np.zeros((nu, 1))])
            if not c.has_amplitude:
                A_u = np.zeros((nu, nu + 1))  # rows kept with infinite bounds
            minus, plus = -np.ones((ny, 1)), np.ones((ny, 1))
            A = np.vstack([A_u, np.hstack([Gy, minus]), np.hstack([Gy, plus])])
            self._matrices['soft'] = (H_s, A)
        z, flag, info = self._daqp('soft', g_s, hi, lo)
        if flag <= 0:
            why = f'DAQP exit flag {flag} (softened)'
            return self._fallback(x_unc, why, first, (lo_hard, hi_hard))
        z = np.asarray(z)
        x = z[:nu]
        slack = max(float(z[nu]), 0.0)
        lam = np.delete(np.asarray(info['lam'], dtype=float), nu)  # not the bound ε >= 0
        return PlanResult(
            self._limits.clip_first(float(x[0]), lo_hard, hi_hard),
            tuple(x.tolist()),
            'softened',
            int(np.count_nonzero(lam)),
            slack=slack,
            iterations=int(info['iterations']),
            predicted_first=first,
        )

    def _daqp(self, kind: str, f: Array, hi: Array, lo: Array) -> tuple[Any, int, dict[str, Any]]:
        """One QP (``kind`` 'hard' or 'soft') by DAQP. The design's first is solved one-shot:
        a workspace costs about three solves to set up, and with the model updated every
        sample it is never used again. From the second on, the workspace is kept (the
        factorisation of H and the last active set, a warm start) and only f and the bounds
        change."""
        model = self._hard if kind == 'hard' else self._soft
        if model is None and kind not in self._one_shot:
            self._one_shot.add(kind)
            H, A = self._matrices[kind]
            x, _, flag, info = daqp.solve(H, f, A, hi, lo, **_SETTINGS)
            return x, int(flag), info
        if model is None:
            H, A = self._matrices[kind]
            model = _model(H, f, A, hi, lo)
            if kind == 'hard':
                self._hard = model
            else:
                self._soft = model
        else:
            model.update(f=f, bupper=hi, blower=lo)
        x, _, flag, info = model.solve()
        return x, int(flag), info

    def clip(self, du: float, u_prev: float) -> float:
        """A move clipped to the rate and amplitude limits (the fallback's move)."""
        lo, hi = self._limits.bounds(u_prev)
        return self._limits.clip_first(du, lo, hi)

    def _fallback(
        self, x_unc: Array, why: str, first: float, bounds: tuple[Array, Array]
    ) -> PlanResult:
        """The unconstrained plan's first move clipped to the hard limits (``bounds``)."""
        du = self._limits.clip_first(float(x_unc[0]), *bounds)
        return PlanResult(
            du, tuple(x_unc.tolist()), 'fallback', 0, detail=why, predicted_first=first
        )


@dataclass(frozen=True, slots=True)
class _InputLimits:
    """The Δu and u rows of the QP for one set of limits and NU (not the model's).

    ``bounds(u_prev)`` gives DAQP's lower and upper bounds: NU simple bounds on Δu(t+k), then
    (with amplitude limits) the NU rows ``rows`` x = u(t+k) - u(t-1) = Σ_{i<=k} Δu(t+i),
    bounded by ``u_min - u(t-1) .. u_max - u(t-1)`` widened to what the rate limit can reach
    (``±(k+1) du_max``), so the hard part is always feasible. Both bounds come from one
    vectorised step, ``min(base - u(t-1) mask, cap)``, whose second row is ``-hi``
    (``max(a, -r) = -min(-a, r)``).
    """

    nu: int
    du_max: float
    amplitude: bool
    rows: Array
    base: Array
    mask: Array
    cap: Array

    def bounds(self, u_prev: float) -> tuple[Array, Array]:
        out = np.minimum(self.base - u_prev * self.mask, self.cap)
        return out[0], -out[1]

    def clip_first(self, du: float, lo: Array, hi: Array) -> float:
        """Δu(t) inside the hard limits exactly (the solver meets them to its tolerance)."""
        du = min(max(du, -self.du_max), self.du_max)
        if self.amplitude:
            du = min(max(du, float(lo[self.nu])), float(hi[self.nu]))
        return du


@functools.lru_cache(maxsize=32)
def _input_limits(constraints: GPCConstraints, nu: int) -> _InputLimits:
    c = constraints
    du = np.full(nu, c.du_max)
    inf = np.full(nu, math.inf)
    zero = np.zeros(nu)
    base, mask, cap = [[-du], [-du]], [[zero], [zero]], [[inf], [inf]]
    rows = np.zeros((0, nu))
    if c.has_amplitude:
        reach = _steps(nu) * c.du_max  # the largest |u(t+k) - u(t-1)| the rate allows
        one = np.ones(nu)
        base[0].append(c.u_min * one)  # lo = min(u_min - u(t-1), reach)
        base[1].append(-c.u_max * one)  # -hi = min(u(t-1) - u_max, reach)
        mask[0].append(one)
        mask[1].append(-one)
        cap[0].append(reach)
        cap[1].append(reach)
        rows = np.tril(np.ones((nu, nu)))  # u(t+k) - u(t-1) = Σ_{i<=k} Δu(t+i)
    return _InputLimits(
        nu=nu,
        du_max=c.du_max,
        amplitude=c.has_amplitude,
        rows=rows,  # writable: DAQP's wrapper takes writable buffers (it does not write)
        base=_frozen(np.array([np.concatenate(r) for r in base])),
        mask=_frozen(np.array([np.concatenate(r) for r in mask])),
        cap=_frozen(np.array([np.concatenate(r) for r in cap])),
    )


def _frozen(a: Array) -> Array:
    a.setflags(write=False)
    return a


@functools.cache
def _steps(nu: int) -> Array:
    steps = np.arange(1.0, nu + 1.0)  # 1, 2, .., NU
    steps.setflags(write=False)
    return steps


@functools.cache
def _lower_ones(nu: int) -> Array:
    lower = np.tril(np.ones((nu, nu)))
    lower.setflags(write=False)
    return lower


def _model(H: Array, f: Array, A: Array, hi: Array, lo: Array) -> daqp.Model:
    model = daqp.Model()
    flag, _ = model.setup(H, f, A, hi, lo)
    if flag < 0:
        msg = f'DAQP setup failed with exit flag {flag}'
        raise RuntimeError(msg)
    model.settings = dict(_SETTINGS)
    return model


__all__ = [
    'ConstrainedPlanner',
    'GPCConstraints',
    'PlanResult',
    'Predictions',
    'SignalState',
    'predictions',
    'step_matrix',
]

"""The self-tuning GPC controller of the stepping contract: ``set_model`` redesigns
(:mod:`gpc_ros.control.gpc`), ``step`` runs the law in the incremental runtime
(:mod:`gpc_ros.control.control_law`), and with limits set the constrained planner
(:mod:`gpc_ros.control.constrained_gpc`) plans each move; its diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gpc_ros.control.constrained_gpc import ConstrainedPlanner, PlanResult, predictions
from gpc_ros.control.control_law import (
    HISTORY,
    DesignError,
    IncrementalController,
    LawController,
)
from gpc_ros.control.gpc import (
    GPCConfig,
    GPCDesign,
    _as_list,
    _conv,
    _design_parts,
    _diophantine,
    _Parts,
    _plan,
    minimum_horizon,
)
from gpc_ros.control.signal_filters import SignalFilters
from gpc_ros.core.poly import (
    Poly,
)


def constrained_planner(A: Poly, B: Poly, config: GPCConfig) -> ConstrainedPlanner:
    """The QP of the constrained law for a model and tuning (what the controller builds)."""
    a, b = _as_list(A, 'A'), _as_list(B, 'B')
    design, parts = _design_parts(a, b, config, _plan(config))
    return _planner((a, b), parts, design.lam, config)


def _weighted(cfg: GPCConfig) -> bool:
    """P != 1: ψ = P y is not y, the output limits need their own predictions."""
    return not (np.array_equal(cfg.P_normalised, [1.0]) and np.array_equal(cfg.P_d, [1.0]))


def _planner(
    model: tuple[list[float], list[float]], parts: _Parts, lam: float, cfg: GPCConfig
) -> ConstrainedPlanner:
    n1, n2, nu = cfg.n1, cfg.n2, cfg.nu
    G_r = None if parts.factor is None else parts.factor[0].T
    cost = predictions(
        parts.g,
        parts.F_list,
        parts.Gbar_list,
        d_tilde=parts.d_tilde,
        Dbar_list=parts.Dbar_list,
        G=G_r,
        n1=n1,
        n2=n2,
        nu=nu,
    )
    output = cost
    if cfg.constraints.has_output and _weighted(cfg):
        # ŷ of y itself: the same recursion with P_n = P_d = 1 (N = C, Ā' = A Δ).
        a, b = model
        c = cfg.C_c.tolist()
        a_delta = _conv(a, [1.0, -1.0])
        g, F_list, Gbar_list = _diophantine(a_delta, b, c, c, n2=cfg.n2)
        d_tilde = Dbar_list = None
        if cfg.D is not None:
            d_tilde, _, Dbar_list = _diophantine(a_delta, cfg.D.tolist(), c, c, n2=cfg.n2)
        output = predictions(
            g, F_list, Gbar_list, d_tilde=d_tilde, Dbar_list=Dbar_list, n1=n1, n2=n2, nu=nu
        )
    chol, hessian = (None, None) if parts.factor is None else parts.factor[1:]
    return ConstrainedPlanner(
        cost, output, lam=lam, constraints=cfg.constraints, cholesky=chol, hessian=hessian
    )


@dataclass(frozen=True, slots=True)
class GPCDiagnostics:
    """What the controller reports about its current design."""

    lam: float
    lam_start: float
    n_min: int | None
    condition: float
    design_error: str
    T: tuple[float, ...]
    R: tuple[float, ...]
    S: tuple[float, ...]
    constraints_active: int = 0
    """Limits met with equality by the last sample's plan (0 without constraints)."""
    qp_status: str = ''
    """The last sample's constrained-law status ('' without constraints; 'fallback' when the
    QP failed and the clipped unconstrained move was used, see ``qp_detail``)."""
    qp_detail: str = ''
    qp_fallbacks: int = 0
    """Samples since start that fell back to the clipped unconstrained move."""


class GPCController(LawController):
    """Self-tuning GPC: ``set_model`` redesigns, ``step`` runs the law (contract in contracts).

    With ``config.constraints`` set, the move of each sample is planned under those limits
    (:mod:`gpc_ros.control.constrained_gpc`) inside the same runtime: the runtime's prefilter,
    actuator clipping and anti-windup by the applied increment act on the planned move.
    """

    def __init__(self, config: GPCConfig, *, u0: float = 0.0) -> None:
        self._config = config
        self._runtime = IncrementalController(
            None,
            limits=config.limits,
            prefilter=(config.fsp_num, config.fsp_den),
            u0=u0,
        )
        self._model: tuple[list[float], list[float]] | None = None
        self._plan = _plan(config)
        self._design: GPCDesign | None = None
        self._parts: _Parts | None = None
        self._design_error = ''
        self._n_min: int | None = None
        self._filters: SignalFilters | None = None
        self._planner: ConstrainedPlanner | None = None
        self._future: npt.NDArray[np.float64] | None = None
        self._last_plan: PlanResult | None = None
        self._fallbacks = 0
        self._set_constrained(config)

    # -- contract -------------------------------------------------------------------------
    @property
    def config(self) -> GPCConfig:
        return self._config

    @property
    def design(self) -> GPCDesign | None:
        return self._design

    @property
    def constraints_active(self) -> int | None:
        """Limits the last sample's plan met with equality; None without ``constraints``."""
        if self._filters is None:
            return None
        return 0 if self._last_plan is None else self._last_plan.active

    @property
    def qp_fallback(self) -> bool | None:
        """Whether the last sample's QP failed (the clipped move went out); None without
        ``constraints``."""
        if self._filters is None:
            return None
        return self._last_plan is not None and self._last_plan.status == 'fallback'

    @property
    def last_plan(self) -> PlanResult | None:
        """The constrained law's result of the last automatic sample (None without limits)."""
        return self._last_plan

    def set_model(self, A: Poly, B: Poly) -> bool:
        """Redesign for the model; on a :class:`DesignError` keep the last law and report it."""
        try:
            a, b = _as_list(A, 'A'), _as_list(B, 'B')
            if self._filters is None:
                design, parts = _design_parts(a, b, self._config, self._plan)
                planner = None
            else:
                design, parts, planner = self._constrained_design(a, b)
        except DesignError as exc:
            self._design_error = str(exc)
            return False
        self._model = (a, b)
        self._install(design, parts, planner)
        return True

    def _constrained_design(
        self, a: list[float], b: list[float]
    ) -> tuple[GPCDesign, _Parts, ConstrainedPlanner]:
        """The design and its planner, built from the same predictions: the law's sums
        Σ h_j F_j, Σ h_j Ḡ_j (2.3.14) are the first row of the planner's K M."""
        built: list[ConstrainedPlanner] = []

        def sums(parts: _Parts, lam: float) -> list[float]:
            planner = _planner((a, b), parts, lam, self._config)
            built.append(planner)
            return planner.law_row

        design, parts = _design_parts(a, b, self._config, self._plan, sums=sums)
        return design, parts, built[0]

    def _install(
        self, design: GPCDesign, parts: _Parts, planner: ConstrainedPlanner | None = None
    ) -> None:
        self._design = design
        self._parts = parts
        self._planner = planner  # None: rebuilt at the next sample that plans
        self._design_error = ''
        self._n_min = None
        self._runtime.set_coefficients(design.T, design.R, design.S, design.V)

    def retune(self, config: GPCConfig) -> None:
        """Apply a new tuning from the next sample on, keeping the signal history."""
        plan = _plan(config)
        if self._model is not None:
            self._install(*_design_parts(self._model[0], self._model[1], config, plan))
        old = self._config
        self._config = config
        self._plan = plan
        self._runtime.set_limits(config.limits)
        self._runtime.set_prefilter((config.fsp_num, config.fsp_den))
        filters_change = not (
            np.array_equal(old.C_c, config.C_c) and np.array_equal(old.P_d, config.P_d)
        )
        if filters_change or old.constraints != config.constraints:
            self._set_constrained(config, refilter=filters_change or not old.constraints.active)

    def _set_constrained(self, config: GPCConfig, *, refilter: bool = True) -> None:
        """Install (or remove) the constrained law's planner hook and its signal filters."""
        self._planner = None
        if not config.constraints.active:
            self._filters = None
            self._last_plan = None
            self._runtime.planner = None
            return
        if refilter or self._filters is None:
            filters = SignalFilters(self._plan.c, self._plan.pd, length=HISTORY)
            filters.refilter(*self._runtime.histories())
            self._filters = filters
        self._runtime.planner = self._plan_move

    def reset(self, u: float | None = None, y: float = 0.0) -> None:
        """Start from rest at output ``u`` with measurement ``y`` (see the runtime's reset)."""
        self._runtime.reset(u, y)
        if self._filters is not None:
            self._filters.reset(y)

    def step(
        self,
        w: float,
        y: float,
        *,
        u_applied: float | None = None,
        v: float | None = None,
        w_future: npt.ArrayLike | None = None,
    ) -> float:
        """``u(t)``; ``w_future`` = known setpoints ``w(t+1) .. w(t+N2)`` (2.1.11)."""
        w_eff = None
        future = None
        if w_future is not None and self._design is not None:
            future = self._future_setpoints(w, np.asarray(w_future, dtype=float))
            w_eff = None if future is None else self._effective_setpoint(future)
        filters = self._filters
        if filters is None:
            return self._runtime.step(w, y, u_applied=u_applied, v=v, w_eff=w_eff)
        runtime = self._runtime
        if u_applied is not None:
            runtime.track(u_applied)
        filters.push_du(runtime.last_du)  # Δu(t-1), as applied
        self._future = future
        self._last_plan = None  # stays None when no move is planned (manual, held)
        u = runtime.step(w, y, v=v, w_eff=w_eff)
        filters.push_y(runtime.last_y)
        filters.push_dv(runtime.last_dv)
        return u

    def _plan_move(self, du_law: float) -> float:
        """The runtime's planner hook: the constrained Δu(t) for the law's unconstrained one."""
        filters, parts, design = self._filters, self._parts, self._design
        if filters is None or parts is None or design is None or self._model is None:
            return du_law
        runtime = self._runtime
        planner = self._planner
        if planner is None:
            planner = self._planner = _planner(self._model, parts, design.lam, self._config)
        cfg = self._config
        future = self._future
        # the setpoint held over the horizon, or the known future ones of rows N1..N2
        w_future = None if future is None else future[cfg.n1 - 1 : cfg.n2]
        if cfg.constraints.has_output:  # the output's free response needs y/C too
            state = filters.state(
                runtime.last_y,
                dv=runtime.last_dv,
                u_prev=runtime.u,
                w=np.full(cfg.n2 - cfg.n1 + 1, runtime.w) if w_future is None else w_future,
                columns=planner.columns,
            )
            result = planner.solve(state, law_move=du_law)  # inside the limits: du_law itself
        else:
            z = filters.vector(
                runtime.last_y,
                dv=runtime.last_dv,
                w=runtime.w if w_future is None else 0.0,
                layout=planner.layout,
            )
            result = planner.solve_vector(z, u_prev=runtime.u, w_future=w_future, law_move=du_law)
        self._last_plan = result
        if result.status == 'fallback':
            self._fallbacks += 1
        return result.du

    def _future_setpoints(
        self, w: float, w_future: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64] | None:
        """``w(t+1) .. w(t+N2)``: the known ones, the last repeated (None if not finite)."""
        if not np.all(np.isfinite(w_future)):
            return None
        cfg = self._config
        future = np.full(cfg.n2, w_future[-1] if w_future.size else w)
        future[: min(cfg.n2, w_future.size)] = w_future[: cfg.n2]
        return future

    def _effective_setpoint(self, future: npt.NDArray[np.float64]) -> float | None:
        """``Σ h_j w(t+j)/Σ h_j`` so that ``R w_eff = P_d C Σ_j h_j w(t+j)`` (2.3.3 relaxed)."""
        design = self._design
        if design is None:
            return None
        cfg = self._config
        h_sum = sum(design.h)
        if h_sum == 0.0:
            return None
        return float(np.asarray(design.h) @ future[cfg.n1 - 1 : cfg.n2]) / h_sum

    # -- operator interface ---------------------------------------------------------------

    @property
    def diagnostics(self) -> GPCDiagnostics:
        d = self._design
        plan = self._last_plan
        if d is not None and self._model is not None and self._n_min is None:
            self._n_min = minimum_horizon(np.array(self._model[0]), np.array(self._model[1]))
        return GPCDiagnostics(
            lam=d.lam if d else math.nan,
            lam_start=d.lam_start if d else math.nan,
            n_min=self._n_min,
            condition=d.condition if d else math.nan,
            design_error=self._design_error,
            T=d.T if d else (),
            R=d.R if d else (),
            S=d.S if d else (),
            constraints_active=plan.active if plan else 0,
            qp_status=plan.status if plan else '',
            qp_detail=plan.detail if plan else '',
            qp_fallbacks=self._fallbacks,
        )


__all__ = [
    'GPCController',
    'GPCDiagnostics',
    'constrained_planner',
]

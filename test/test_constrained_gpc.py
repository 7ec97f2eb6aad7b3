"""Constrained GPC (issue 17): properties on random plants, horizons and limits (Hypothesis).

- With no limit active the move is the unconstrained law's, to 1e-10 (in fact the same float);
  the plan's first move computed from the predictions equals the RST law's move to 1e-10, which
  checks the free response and the signal filters against the law of gpc.py.
- Closed loops never break the u and Δu limits.
- The QP's optimum agrees with scipy's general solver (SLSQP) to 1e-6.
- The soft output limit is met whenever a plan meeting it exists (an LP decides feasibility).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import daqp
import numpy as np
import pytest
import scipy.optimize
from hypothesis import assume, example, given
from hypothesis import strategies as st

from gpc_ros.control.constrained_gpc import ConstrainedPlanner, GPCConstraints, SignalState
from gpc_ros.control.gpc import GPCConfig
from gpc_ros.control.gpc_controller import GPCController, constrained_planner
from gpc_ros.core.poly import Poly, at_one, from_roots

# ------------------------------------------------------------------------------------------
# Strategies.


@st.composite
def stable(draw: st.DrawFn, lo: int, hi: int, radius: float = 0.85) -> Poly:
    degree = draw(st.integers(lo, hi))
    roots = [complex(draw(st.floats(-radius, radius))) for _ in range(degree)]
    return from_roots(roots) if roots else np.array([1.0])


@dataclass(frozen=True)
class Case:
    A: Poly
    B: Poly
    config: GPCConfig


@st.composite
def cases(draw: st.DrawFn, *, weighted: bool = True, feedforward: bool = True) -> Case:
    A = draw(stable(1, 2))
    nb = draw(st.integers(0, 2))
    B = np.array([draw(st.floats(0.2, 1.5))] + [draw(st.floats(-0.5, 1.0)) for _ in range(nb)])
    assume(abs(at_one(B)) > 0.2)
    n1 = draw(st.integers(1, 2))
    n2 = draw(st.integers(max(n1, 3), 25))
    nu = draw(st.integers(1, min(5, n2)))
    lam = draw(st.sampled_from([0.05, 0.3, 1.0, 5.0]))
    extra: dict[str, object] = {}
    if weighted:
        extra['C_c'] = draw(stable(0, 2))
        extra['P'] = draw(stable(0, 1, radius=0.6))
    if feedforward and draw(st.booleans()):
        extra['D'] = np.array([draw(st.floats(-1.0, 1.0)), draw(st.floats(-0.5, 0.5))])
    return Case(A, B, GPCConfig(n1=n1, n2=n2, nu=nu, lam=lam, **extra))  # type: ignore[arg-type]


def _closed_loop(
    ctrl: GPCController, case: Case, *, steps: int, seed: int, setpoints: list[float]
) -> list[float]:
    """Run the controller on its own model plus noise and a measured disturbance."""
    rng = np.random.default_rng(seed)
    a, b = case.A.tolist(), case.B.tolist()
    d = None if case.config.D is None else case.config.D.tolist()
    y_hist = [0.0] * len(a)
    u_hist = [0.0] * len(b)
    v_hist = [0.0] * 3
    out: list[float] = []
    for t in range(steps):
        w = setpoints[(t // 15) % len(setpoints)]
        v = math.sin(t / 5.0)
        u = ctrl.step(w, y_hist[0], v=v)
        out.append(u)
        u_hist = [u, *u_hist[:-1]]
        v_hist = [v, *v_hist[:-1]]
        # A y(t+1) = B u(t) + D v(t) + noise
        y = sum(bi * ui for bi, ui in zip(b, u_hist, strict=False))
        if d is not None:
            y += sum(di * vi for di, vi in zip(d, v_hist, strict=False))
        y -= sum(ai * yi for ai, yi in zip(a[1:], y_hist, strict=False))
        y_hist = [y + 0.02 * rng.normal(), *y_hist[:-1]]
    return out


# ------------------------------------------------------------------------------------------
# Inactive limits: the unconstrained law exactly.


@given(case=cases(), seed=st.integers(0, 1000))
def test_inactive_limits_give_the_unconstrained_move(case: Case, seed: int) -> None:
    far = GPCConstraints(u_min=-1e9, u_max=1e9, du_max=1e9, y_min=-1e9, y_max=1e9)
    free = GPCController(case.config)
    limited = GPCController(dataclasses.replace(case.config, constraints=far))
    assert free.set_model(case.A, case.B) and limited.set_model(case.A, case.B)
    u_free = _closed_loop(free, case, steps=60, seed=seed, setpoints=[1.0, -0.5])
    u_lim = _closed_loop(limited, case, steps=60, seed=seed, setpoints=[1.0, -0.5])
    assert np.max(np.abs(np.subtract(u_free, u_lim))) <= 1e-10
    plan = limited.last_plan
    assert plan is not None and plan.status == 'unconstrained' and plan.active == 0


@given(case=cases(), seed=st.integers(0, 1000))
def test_plan_first_move_is_the_law_move(case: Case, seed: int) -> None:
    """The predictions (free response, filters y/(C P_d), Δu/C, Δv/C) reproduce the RST law."""
    far = GPCConstraints(u_min=-1e9, u_max=1e9)
    ctrl = GPCController(dataclasses.replace(case.config, constraints=far))
    assert ctrl.set_model(case.A, case.B)
    rng = np.random.default_rng(seed)
    u_prev = 0.0
    y = 0.0
    worst = 0.0
    compared = 0
    for t in range(40):
        u = ctrl.step(1.0 if t > 3 else 0.0, y, v=math.cos(t / 3.0))
        plan = ctrl.last_plan
        assert plan is not None
        if plan.status != 'unconstrained':
            # the model is not this plant: a loop it destabilises reaches even these far
            # limits (|u| = 1e9 by sample 39 for A = 1 + 0.5q^-1, B = 0.25 - 0.5q^-1), and a
            # constrained plan's first move is not the law's
            assert abs(u) >= 1e8, (t, u, plan.status)
            break
        compared += 1
        worst = max(worst, abs(plan.predicted_first - (u - u_prev)) / (1.0 + abs(u - u_prev)))
        u_prev = u
        y = 0.5 * y + 0.3 * u + 0.1 * rng.normal()
    assert compared >= 10 and worst <= 1e-10


# ------------------------------------------------------------------------------------------
# Hard limits never broken, in closed loop (the model changing every sample too).


@given(
    case=cases(),
    seed=st.integers(0, 1000),
    du_max=st.floats(0.02, 0.5),
    width=st.floats(0.1, 2.0),
)
def test_u_and_du_limits_never_violated(
    case: Case, seed: int, du_max: float, width: float
) -> None:
    c = GPCConstraints(u_min=-width / 2, u_max=width, du_max=du_max)
    ctrl = GPCController(dataclasses.replace(case.config, constraints=c))
    assert ctrl.set_model(case.A, case.B)
    u = _closed_loop(ctrl, case, steps=80, seed=seed, setpoints=[3.0, -3.0, 0.5])
    u_all = np.array([0.0, *u])
    tol = 1e-12
    assert np.all(u_all >= c.u_min - tol) and np.all(u_all <= c.u_max + tol)
    assert np.all(np.abs(np.diff(u_all)) <= du_max + tol)


def test_limits_hold_with_the_model_redesigned_every_sample() -> None:
    cfg = GPCConfig(n1=1, n2=30, nu=5, lam=0.5, C_c=np.array([1.0, -0.8]))
    c = GPCConstraints(u_min=0.0, u_max=1.0, du_max=0.1)
    ctrl = GPCController(dataclasses.replace(cfg, constraints=c))
    rng = np.random.default_rng(3)
    y = [0.0, 0.0]
    u_prev = 0.0
    statuses = set()
    for t in range(300):
        a1 = -1.5 + 0.05 * math.sin(t / 10)  # a slowly changing model, redesigned each sample
        A, B = np.array([1.0, a1, 0.7]), np.array([0.2, 0.1])
        assert ctrl.set_model(A, B)
        w = 1.2 if (t // 60) % 2 else 0.2  # steps the rate limit slows: active, then not
        u = ctrl.step(w, y[0])
        plan = ctrl.last_plan
        assert plan is not None
        statuses.add(plan.status)
        assert 0.0 <= u <= 1.0 and abs(u - u_prev) <= 0.1 + 1e-12
        y = [-a1 * y[0] - 0.7 * y[1] + 0.2 * u + 0.1 * u_prev + 0.01 * rng.normal(), y[0]]
        u_prev = u
    assert 'optimal' in statuses and 'unconstrained' in statuses
    assert ctrl.diagnostics.qp_fallbacks == 0


# ------------------------------------------------------------------------------------------
# The optimum against a general solver.


def _random_state(planner: ConstrainedPlanner, rng: np.random.Generator) -> SignalState:
    n = 64
    return SignalState(
        yf=rng.normal(0, 1, n),
        y1f=rng.normal(0, 1, n),
        duf=rng.normal(0, 0.3, n),
        dv=float(rng.normal()),
        dvf=rng.normal(0, 0.3, n),
        u_prev=float(rng.normal()),
        w=np.full(planner.cost.G.shape[0], float(rng.normal(0, 2))),
    )


def _reference(planner: ConstrainedPlanner, s: SignalState, *, softened: bool) -> np.ndarray:
    """The optimum by scipy on the GPC cost written out (not the planner's H and gradient)."""
    c = planner.constraints
    G = planner.cost.G
    f = planner.cost.free_response(s.yf, s.duf, s.dv, s.dvf)
    lam = float(planner.H[0, 0] - G[:, 0] @ G[:, 0])
    Gy = planner.output.G
    fy = planner.output.free_response(s.y1f, s.duf, s.dv, s.dvf)
    nu = G.shape[1]

    nz = nu + (1 if softened else 0)

    def cost(z: np.ndarray) -> float:
        x = z[:nu]
        e = G @ x + f - s.w
        extra = c.slack_weight * z[nu] ** 2 if softened else 0.0
        return float(e @ e + lam * x @ x + extra)

    def grad(z: np.ndarray) -> np.ndarray:
        x = z[:nu]
        out = np.zeros(nz)
        out[:nu] = 2.0 * G.T @ (G @ x + f - s.w) + 2.0 * lam * x
        if softened:
            out[nu] = 2.0 * c.slack_weight * z[nu]
        return out

    def rows(M: np.ndarray, eps_sign: float) -> np.ndarray:
        J = np.zeros((M.shape[0], nz))
        J[:, :nu] = M
        if softened:
            J[:, nu] = eps_sign
        return J

    cons: list[dict[str, object]] = []
    reach = np.arange(1, nu + 1) * c.du_max
    u_lo = np.minimum(c.u_min - s.u_prev, reach)
    u_hi = np.maximum(c.u_max - s.u_prev, -reach)
    lower = np.tril(np.ones((nu, nu)))
    if c.has_amplitude:
        cons.append(
            {
                'type': 'ineq',
                'fun': lambda z: lower @ z[:nu] - u_lo,
                'jac': lambda z: rows(lower, 0),
            }
        )
        cons.append(
            {
                'type': 'ineq',
                'fun': lambda z: u_hi - lower @ z[:nu],
                'jac': lambda z: rows(-lower, 0),
            }
        )
    eps = (lambda z: z[nu]) if softened else (lambda z: 0.0)
    if math.isfinite(c.y_max):
        cons.append(
            {
                'type': 'ineq',
                'fun': lambda z: c.y_max + eps(z) - (fy + Gy @ z[:nu]),
                'jac': lambda z: rows(-Gy, 1.0),
            }
        )
    if math.isfinite(c.y_min):
        cons.append(
            {
                'type': 'ineq',
                'fun': lambda z: fy + Gy @ z[:nu] - c.y_min + eps(z),
                'jac': lambda z: rows(Gy, 1.0),
            }
        )
    bounds = [(-c.du_max, c.du_max)] * nu + ([(0.0, None)] if softened else [])
    z0 = np.zeros(nz)
    hessian = np.zeros((nz, nz))
    hessian[:nu, :nu] = 2.0 * (G.T @ G + lam * np.eye(nu))
    if softened:
        hessian[nu, nu] = 2.0 * c.slack_weight
    scale = 1.0 + cost(z0)  # SLSQP's ftol is absolute: bring the cost near 1
    result = scipy.optimize.minimize(
        lambda z: cost(z) / scale,
        z0,
        jac=lambda z: grad(z) / scale,
        method='SLSQP',
        bounds=bounds,
        constraints=cons,
        options={'ftol': 1e-15, 'maxiter': 1000},
    )
    if not result.success:
        # SLSQP stalls now and then at the optimum ("positive directional derivative"):
        # the interior-point trust-constr method then, with the same cost and limits.
        result = scipy.optimize.minimize(
            lambda z: cost(z) / scale,
            result.x,
            jac=lambda z: grad(z) / scale,
            hess=lambda z: hessian / scale,
            method='trust-constr',
            bounds=scipy.optimize.Bounds(*_bound_arrays(bounds)),
            constraints=[
                scipy.optimize.LinearConstraint(
                    np.asarray(con['jac'](z0)),  # type: ignore[operator]
                    -np.asarray(con['fun'](z0)),  # type: ignore[operator]
                    np.inf,
                )
                for con in cons
            ],
            options={'gtol': 1e-13, 'xtol': 1e-15, 'barrier_tol': 1e-14, 'maxiter': 5000},
        )
    # Both stop within about 1e-6 of the optimum. Polish: the limits scipy's point meets to a
    # tolerance, held as equalities, give the optimum by one KKT solve (numpy), accepted only
    # if it is feasible and its multipliers have the right sign (then it is the optimum: the
    # QP is strictly convex). That certificate does not need scipy to report success (its
    # trust-constr can run out of iterations near a degenerate optimum); without it, it must.
    lo, hi = _bound_arrays(bounds)
    eye = np.eye(nz)
    A_rows = [np.asarray(con['jac'](z0)) for con in cons]  # type: ignore[operator]
    b_rows = [-np.asarray(con['fun'](z0)) for con in cons]  # type: ignore[operator]
    A = np.vstack([*A_rows, eye[np.isfinite(lo)], -eye[np.isfinite(hi)]])
    b = np.concatenate([*b_rows, lo[np.isfinite(lo)], -hi[np.isfinite(hi)]])  # A z >= b
    z = np.asarray(result.x)
    g0 = grad(np.zeros(nz))
    for tol in (1e-6, 1e-5, 1e-4, 1e-3):  # a KKT point is the optimum (strictly convex)
        active = A @ z - b <= tol * (1.0 + np.abs(b))
        Aa = A[active]
        k = Aa.shape[0]
        kkt = np.block([[hessian, -Aa.T], [Aa, np.zeros((k, k))]])
        rhs = np.concatenate([-g0, b[active]])
        # least squares: several limits can be active and dependent (a degenerate optimum)
        sol: np.ndarray = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
        z_pol, mu = sol[:nz], sol[nz:]
        scale = 1.0 + float(np.abs(rhs).max())
        # stationarity relative to its terms: with a slack, H z and Aᵀμ are slack_weight ε
        # (1e4 x 0.5 here and there), and their rounding alone exceeds 1e-9 of the rhs
        terms = np.concatenate([np.abs(hessian @ z_pol), np.abs(Aa.T @ mu), np.abs(g0)])
        stationary = np.max(np.abs(hessian @ z_pol + g0 - Aa.T @ mu)) <= 1e-9 * (
            1.0 + float(terms.max())
        )
        on_limits = np.max(np.abs(Aa @ z_pol - b[active]), initial=0.0) <= 1e-9 * scale
        feasible = np.all(A @ z_pol - b >= -1e-10 * (1.0 + np.abs(b)))
        signs = np.all(mu >= -1e-8 * (1.0 + np.abs(mu).max(initial=0.0)))
        if stationary and on_limits and feasible and signs:
            return z_pol
    assert result.success, result.message
    return z


def _bound_arrays(bounds: Sequence[tuple[float, float | None]]) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([-np.inf if v[0] is None else v[0] for v in bounds], dtype=float)
    hi = np.array([np.inf if v[1] is None else v[1] for v in bounds], dtype=float)
    return lo, hi


@given(
    case=cases(),
    seed=st.integers(0, 10_000),
    du_frac=st.floats(0.1, 1.5),
    u_frac=st.floats(0.1, 1.5),
    y_kind=st.sampled_from(['none', 'upper', 'both']),
)
@example(  # softened, three equal output rows: the reference's KKT check was mis-scaled
    case=Case(np.array([1.0, 0.0]), np.array([0.5]), GPCConfig(n1=1, n2=3, nu=1, lam=1.0)),
    seed=0,
    du_frac=0.40234375,
    u_frac=0.40625,
    y_kind='upper',
)
def test_optimum_agrees_with_scipy(
    case: Case, seed: int, du_frac: float, u_frac: float, y_kind: str
) -> None:
    rng = np.random.default_rng(seed)
    probe = constrained_planner(case.A, case.B, case.config)
    s = _random_state(probe, rng)
    x_unc, _ = probe.unconstrained(s)
    step = float(np.max(np.abs(x_unc))) + 1e-3
    swing = float(np.max(np.abs(np.cumsum(x_unc)))) + 1e-3
    limits: dict[str, float] = {
        'du_max': du_frac * step,
        'u_min': s.u_prev - u_frac * swing,
        'u_max': s.u_prev + u_frac * swing,
    }
    if y_kind != 'none':
        y_plan = probe.output.free_response(s.y1f, s.duf, s.dv, s.dvf) + probe.output.G @ x_unc
        limits['y_max'] = float(np.max(y_plan)) - 0.3 * float(np.ptp(y_plan) + 0.1)
        if y_kind == 'both':
            limits['y_min'] = float(np.min(y_plan)) - 1.0
    cfg = dataclasses.replace(case.config, constraints=GPCConstraints(**limits))
    planner = constrained_planner(case.A, case.B, cfg)
    result = planner.solve(s)
    assert result.status in ('unconstrained', 'optimal', 'softened')
    x_ref = _reference(planner, s, softened=result.status == 'softened')[: planner.nu]
    scale = 1.0 + float(np.max(np.abs(x_ref)))
    assert np.max(np.abs(np.array(result.plan) - x_ref)) <= 1e-6 * scale
    if result.status != 'unconstrained':
        assert result.active >= 1


# ------------------------------------------------------------------------------------------
# The soft output limit.


def _best_margin(planner: ConstrainedPlanner, s: SignalState) -> float:
    """The largest t with every hard limit met and ``y_min + t <= ŷ <= y_max - t`` (an LP)."""
    c = planner.constraints
    nu = planner.nu
    Gy = planner.output.G
    fy = planner.output.free_response(s.y1f, s.duf, s.dv, s.dvf)
    ones = np.ones((Gy.shape[0], 1))
    lower = np.tril(np.ones((nu, nu)))
    reach = np.arange(1, nu + 1) * c.du_max
    u_lo = np.minimum(c.u_min - s.u_prev, reach)
    u_hi = np.maximum(c.u_max - s.u_prev, -reach)
    zeros = np.zeros((nu, 1))
    A_ub = np.vstack(
        [
            np.hstack([Gy, ones]),
            np.hstack([-Gy, ones]),
            np.hstack([lower, zeros]),
            np.hstack([-lower, zeros]),
        ]
    )
    b_ub = np.concatenate([c.y_max - fy, fy - c.y_min, u_hi, -u_lo])
    bounds = [(-c.du_max, c.du_max)] * nu + [(None, 10.0)]
    lp = scipy.optimize.linprog(
        np.r_[np.zeros(nu), -1.0], A_ub=A_ub, b_ub=b_ub, bounds=bounds, method='highs'
    )
    assert lp.status == 0, lp.message
    return float(-lp.fun)


@given(case=cases(), seed=st.integers(0, 10_000), band=st.floats(0.05, 3.0))
def test_soft_output_limit_met_when_a_feasible_plan_exists(
    case: Case, seed: int, band: float
) -> None:
    rng = np.random.default_rng(seed)
    probe = constrained_planner(case.A, case.B, case.config)
    s = _random_state(probe, rng)
    centre = float(np.mean(probe.output.free_response(s.y1f, s.duf, s.dv, s.dvf)))
    limits = GPCConstraints(
        u_min=s.u_prev - 2.0,
        u_max=s.u_prev + 2.0,
        du_max=0.5,
        y_min=centre - band,
        y_max=centre + band,
    )
    planner = constrained_planner(
        case.A, case.B, dataclasses.replace(case.config, constraints=limits)
    )
    margin = _best_margin(planner, s)
    assume(abs(margin) > 1e-6)  # not on the edge of feasibility
    result = planner.solve(s)
    y = planner.output.free_response(s.y1f, s.duf, s.dv, s.dvf) + planner.output.G @ np.array(
        result.plan
    )
    if margin > 0:
        assert result.status in ('unconstrained', 'optimal')
        tol = 1e-8 * (1.0 + abs(centre) + band)
        assert float(y.max()) <= limits.y_max + tol and float(y.min()) >= limits.y_min - tol
    else:
        assert result.status == 'softened' and result.slack > 0.0
        # the hard limits still hold in a softened plan
        assert np.max(np.abs(result.plan)) <= 0.5 + 1e-9


# ------------------------------------------------------------------------------------------
# Failures, validation.


def test_solver_failure_falls_back_to_the_clipped_move(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = GPCConfig(n1=1, n2=30, nu=5, lam=0.5)
    limited = dataclasses.replace(cfg, constraints=GPCConstraints(u_min=-0.2, u_max=0.2))
    ctrl = GPCController(limited)
    free = GPCController(cfg)
    A, B = np.array([1.0, -1.5, 0.7]), np.array([1.0, 0.5])
    ctrl.set_model(A, B)
    free.set_model(A, B)

    class Failing:
        def __init__(self) -> None:
            self.settings: dict[str, float] = {}

        def setup(self, *args: object, **kwargs: object) -> tuple[int, float]:
            return 1, 0.0

        def update(self, **kwargs: object) -> int:
            return 0

        def solve(self) -> tuple[np.ndarray, float, int, dict[str, object]]:
            return np.zeros(5), 0.0, -4, {'iterations': 1000}  # iteration limit

    def failing_solve(
        *args: object, **kwargs: object
    ) -> tuple[np.ndarray, float, int, dict[str, object]]:
        return np.zeros(5), 0.0, -4, {'iterations': 1000}  # the one-shot solve, the same

    monkeypatch.setattr(daqp, 'Model', Failing)
    monkeypatch.setattr(daqp, 'solve', failing_solve)
    for n in (1, 2):  # the design's first QP is solved one-shot, the second by the workspace
        u = ctrl.step(5.0, 0.0)  # the unconstrained move is far beyond 0.2
        u_free = free.step(5.0, 0.0)
        assert u_free > 0.2
        assert u == pytest.approx(0.2, abs=0.0)
        diag = ctrl.diagnostics
        assert diag.qp_status == 'fallback' and 'exit flag -4' in diag.qp_detail
        assert diag.qp_fallbacks == n
    assert isinstance(ctrl._planner._hard, Failing)  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ('kwargs', 'name'),
    [
        ({'u_min': 1.0, 'u_max': 0.0}, 'constraints.u_min'),
        ({'du_max': 0.0}, 'constraints.du_max'),
        ({'y_min': 2.0, 'y_max': 1.0}, 'constraints.y_min'),
        ({'slack_weight': -1.0}, 'constraints.slack_weight'),
        ({'u_max': math.nan}, 'constraints.u_max'),
    ],
)
def test_bad_limits_are_named(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        GPCConstraints(**kwargs)


def test_unset_constraints_install_no_planner() -> None:
    ctrl = GPCController(GPCConfig())
    assert ctrl.runtime.planner is None and ctrl.last_plan is None
    assert not GPCConstraints().active


def test_retune_switches_the_planner_on_and_off_keeping_the_history() -> None:
    cfg = GPCConfig(n1=1, n2=10, nu=2, lam=0.5, C_c=np.array([1.0, -0.7]))
    A, B = np.array([1.0, -0.8]), np.array([0.5])
    ref, ctrl = GPCController(cfg), GPCController(cfg)
    for c in (ref, ctrl):
        c.set_model(A, B)
    y = 0.0
    prev = 0.0
    for t in range(20):
        u_ref = ref.step(1.0, y)
        u = ctrl.step(1.0, y)
        assert u == u_ref
        if 5 < t <= 12:
            plan = ctrl.last_plan
            assert plan is not None
            # the filters rebuilt from the history give the law's move at once
            assert abs(plan.predicted_first - (u - prev)) <= 1e-10
        if t == 5:  # limits far away: the planner is on but the move stays the law's
            ctrl.retune(dataclasses.replace(cfg, constraints=GPCConstraints(u_max=1e6)))
            assert ctrl.runtime.planner is not None
        if t == 12:
            ctrl.retune(cfg)
            assert ctrl.runtime.planner is None
        prev = u
        y = 0.8 * y + 0.5 * u


def test_a_controller_with_a_qp_workspace_can_be_copied() -> None:
    """The controller node retunes a deep copy to check a new tuning: a planner whose DAQP
    workspace exists (a QP was solved) copies, and the copy solves on its own."""
    import copy

    cfg = GPCConfig(n1=1, n2=10, nu=2, lam=0.1, constraints=GPCConstraints(du_max=0.01))
    ctrl = GPCController(cfg)
    assert ctrl.set_model(np.array([1.0, -0.9]), np.array([0.5]))
    u = [ctrl.step(1.0, 0.0) for _ in range(3)]
    plan = ctrl.last_plan
    assert plan is not None and plan.status == 'optimal'  # the workspace is built
    twin = copy.deepcopy(ctrl)
    assert twin.step(1.0, 0.0) == ctrl.step(1.0, 0.0)
    assert max(np.abs(np.diff([0.0, *u]))) <= 0.01 + 1e-12

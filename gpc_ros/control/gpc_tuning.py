"""GPC tuning: the three configurations OH, LW and DMF (table in 4.8), LW's λ_rel start
(4.3.9-4.3.10), the reference models of DMF (4.4.1) and the PID equivalent of a GPC law
(2.4.10, 2.4.12). Imports the design (:mod:`gpc_ros.control.gpc`) and the law's types.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from gpc_ros.control.control_law import (
    DesignError,
    RSTLaw,
)
from gpc_ros.control.gpc import (
    Configuration,
    GPCConfig,
    design_gpc,
)
from gpc_ros.core.poly import (
    Poly,
    trim,
)


def preset(
    configuration: Configuration,
    *,
    na: int,
    nb: int,
    dead_time: int = 0,
    n2: int | None = None,
    lam_rel: float | None = None,
    P: Poly | None = None,
    model: tuple[Poly, Poly] | None = None,
    **overrides: object,
) -> GPCConfig:
    """The three tuning configurations of the thesis (4.2.1a, 4.3.1a, 4.4.1a; table 4.8).

    Parameters
    ----------
    configuration
        ``'oh'`` Output Horizon: N1 = 1, NU = 1, λ = 0, P = 1, N2 active.
        ``'lw'`` Lambda Weighting: N1 = nb + 1, NU = na + 1, N2 >= NU + N1 - 1, P = 1,
        λ = λ_rel B̂(1)^2 active.
        ``'dmf'`` Detuned Model-Following: N1 = 1, NU = na + 1, N2 > d + NU, λ = 0, P active.
    na, nb
        Model orders (nb counts B's coefficients beyond b0, dead time included, as in the
        thesis: "nb includes the delay").
    dead_time
        Physical dead time d in samples (DMF needs N2 > d + NU).
    n2
        Maximum horizon; defaults to 10 (Clarke's default) or the smallest valid value.
    lam_rel
        LW only: λ_rel. When None, LW takes a constant ``lam`` if one is given in
        ``overrides``, otherwise λ_rel = λ_start/B̂(1)^2 on ``model`` (4.3.9-4.3.10,
        :func:`lambda_rel_start`).
    model
        ``(A, B)``, the model LW derives its starting λ_rel from.
    overrides
        Any further :class:`GPCConfig` field (C_c, limits, ...).
    """
    for name, value in (('na', na), ('nb', nb), ('dead_time', dead_time)):
        if value < 0:
            msg = f'{name}: must be >= 0, got {value}'
            raise ValueError(msg)
    kwargs: dict[str, object] = dict(overrides)
    if configuration == 'oh':
        kwargs.update(n1=1, nu=1, lam=0.0, lam_rel=None, P=np.array([1.0]), n2=n2 or 10)
    elif configuration == 'lw':
        nu, n1 = na + 1, nb + 1
        kwargs.update(n1=n1, nu=nu, P=np.array([1.0]), n2=max(n2 or 10, nu + n1 - 1))
        if lam_rel is not None:
            kwargs['lam_rel'] = lam_rel
        elif 'lam' in kwargs:
            kwargs['lam_rel'] = None  # constant λ, as given
        elif model is not None:
            kwargs['lam_rel'] = lambda_rel_start(*model, GPCConfig(**kwargs))  # type: ignore[arg-type]
        else:
            msg = (
                'lam_rel: LW needs λ_rel, a constant lam, or the model (A, B) to derive '
                'λ_rel = λ_start/B(1)^2 from (4.3.9-4.3.10); got none of them'
            )
            raise ValueError(msg)
    elif configuration == 'dmf':
        nu = na + 1
        kwargs.update(n1=1, nu=nu, lam=0.0, lam_rel=None, n2=max(n2 or 10, dead_time + nu + 1))
        kwargs['P'] = np.array([1.0]) if P is None else P
    else:
        msg = f"configuration: must be 'oh', 'lw' or 'dmf', got {configuration!r}"
        raise ValueError(msg)
    if configuration != 'dmf' and P is not None:
        msg = f'P: only the DMF configuration has P active, got P for {configuration!r}'
        raise ValueError(msg)
    return GPCConfig(**kwargs)  # type: ignore[arg-type]


def lambda_rel_start(A: Poly, B: Poly, config: GPCConfig) -> float:
    """The starting λ_rel of Lambda Weighting on the model ``(A, B)`` (4.3.9-4.3.10).

    ``λ_start = trace(G_rᵀG_r)/NU`` (4.3.10, the digest's reconstruction with m = 1: it
    roughly halves the deadbeat increments), and ``λ_rel = λ_start/B̂(1)^2`` (4.3.9).

    Notes
    -----
    On Process C with N1 = 3, NU = 4, N2 = 10, trace(G_rᵀG_r) = 3.79 and λ_rel = 898. The
    thesis' 948 is λ_start rounded to 1 ("trace is on the order of 4", [L2389]) divided by
    B(1)^2 = 0.03248^2.

    Raises
    ------
    DesignError
        When the model has B(1) = 0 (λ_rel undefined) or is not a valid model.
    """
    design = design_gpc(A, B, dataclasses.replace(config, lam=0.0, lam_rel=None))
    b1 = float(np.sum(B))
    if b1 == 0.0 or not math.isfinite(b1):
        msg = f'B: λ_rel = λ_start/B(1)^2 needs B(1) != 0, got B(1) = {b1!r}'
        raise DesignError(msg)
    return design.lam_start / (b1 * b1)


def first_order_reference(tau_cl_s: float, sample_time_s: float) -> Poly:
    """``P = 1 - p1 q^-1`` with ``p1 = exp(-T_s/τ_CL)`` (4.4.2-4.4.4; GPC scales to P(1) = 1)."""
    if not (math.isfinite(tau_cl_s) and tau_cl_s > 0):
        msg = f'tau_cl_s: must be a positive finite number, got {tau_cl_s!r}'
        raise ValueError(msg)
    return np.array([1.0, -math.exp(-sample_time_s / tau_cl_s)])


def second_order_reference(tau_s: float, zeta: float, sample_time_s: float) -> Poly:
    """All-pole ``P = 1 + p1 q^-1 + p2 q^-2`` of ``1/(τ²s² + 2ζτs + 1)`` (4.4.5-4.4.7).

    ``p1 = -2 e^{-ζT/τ} cos(T/τ sqrt(1-ζ²))``, ``p2 = e^{-2ζT/τ}`` (4.4.6); for ζ > 1 the
    cosine becomes a hyperbolic cosine.
    """
    if not (math.isfinite(tau_s) and tau_s > 0):
        msg = f'tau_s: must be a positive finite number, got {tau_s!r}'
        raise ValueError(msg)
    if not (math.isfinite(zeta) and zeta > 0):
        msg = f'zeta: the damping ratio must be a positive finite number, got {zeta!r}'
        raise ValueError(msg)
    x = sample_time_s / tau_s
    decay = math.exp(-zeta * x)
    if zeta < 1:
        osc = math.cos(x * math.sqrt(1 - zeta * zeta))
    else:
        osc = math.cosh(x * math.sqrt(zeta * zeta - 1))
    return np.array([1.0, -2.0 * decay * osc, decay * decay])


def zeta_from_overshoot(overshoot: float) -> float:
    """Damping ratio for a fractional overshoot (4.4.9 with the square root restored)."""
    if not (math.isfinite(overshoot) and 0 < overshoot < 1):
        msg = f'overshoot: must be a fraction in (0, 1), got {overshoot!r}'
        raise ValueError(msg)
    log_ov = math.log(overshoot)
    return math.sqrt(log_ov * log_ov / (math.pi * math.pi + log_ov * log_ov))


def overshoot_from_zeta(zeta: float) -> float:
    """``o_v = exp(-πζ/sqrt(1 - ζ²))`` (4.4.8); 0 for ζ >= 1."""
    if zeta >= 1:
        return 0.0
    return math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))


# ------------------------------------------------------------------------------------------
# PID equivalents (2.4.10, 2.4.12).


@dataclass(frozen=True, slots=True)
class PIDGains:
    """Velocity-form PID constants: gain, integral time and derivative time (seconds)."""

    K_c: float
    tau_i_s: float
    tau_d_s: float


def pid_equivalent(law: RSTLaw, sample_time_s: float) -> PIDGains | None:
    """The PID/PI constants of a law with ``T = 1`` and ``deg S <= 2`` (2.4.10, 2.4.12).

    GPC has this "I on SP" structure when na <= 2, nb = 0 and C = 1. Returns None when the
    law has another structure.
    """
    T, S = trim(law.T, atol=1e-14), trim(law.S, atol=1e-14)
    if T.size != 1 or S.size > 3 or abs(T[0] - 1.0) > 1e-12:
        return None
    s = np.concatenate([S, np.zeros(3 - S.size)])
    s0, s1, s2 = (float(x) for x in s)
    k_c = -(s1 + 2 * s2)  # (2.4.10)
    total = s0 + s1 + s2
    if k_c == 0 or total == 0:
        return None
    return PIDGains(
        K_c=k_c,
        tau_i_s=-sample_time_s * (s1 + 2 * s2) / total,
        tau_d_s=-s2 * sample_time_s / (s1 + 2 * s2),
    )


__all__ = [
    'PIDGains',
    'first_order_reference',
    'lambda_rel_start',
    'overshoot_from_zeta',
    'pid_equivalent',
    'preset',
    'second_order_reference',
    'zeta_from_overshoot',
]

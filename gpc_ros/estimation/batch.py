"""Batch least squares over the recursive estimator's regression (the same filtered
incremental model, 4.5.1-4.7.1) and open-loop identification of a recorded run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gpc_ros.core.contracts import ModelEstimate
from gpc_ros.estimation.config import EstimatorConfig, FloatArray, _readonly
from gpc_ros.estimation.recursive import EstimatorState, RecursiveEstimator

__all__ = ['BatchFit', 'Identification', 'batch_least_squares', 'identify', 'regression_data']

# ---------------------------------------------------------------------------------------------
# Batch least squares over the same regression, and open-loop identification.


def _as_signal(x: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float).ravel()
    if not np.all(np.isfinite(arr)):
        index = int(np.argmin(np.isfinite(arr)))
        msg = f'{name}: must be finite, got {arr[index]!r} at index {index}'
        raise ValueError(msg)
    return arr


def _update_inputs(
    u: npt.ArrayLike, y: npt.ArrayLike, u_previous: float | None
) -> tuple[FloatArray, FloatArray]:
    """The ``(u_applied(t-1), y(t))`` pairs of an open-loop record ``u[t]``, ``y[t]``."""
    u_arr, y_arr = _as_signal(u, 'u'), _as_signal(y, 'y')
    if u_arr.size != y_arr.size or u_arr.size < 2:
        msg = f'u, y: need equal lengths >= 2, got {u_arr.size} and {y_arr.size}'
        raise ValueError(msg)
    first = float(u_arr[0]) if u_previous is None else float(u_previous)
    if not math.isfinite(first):
        msg = f'u_previous: must be finite, got {u_previous!r}'
        raise ValueError(msg)
    return np.concatenate([[first], u_arr[:-1]]), y_arr


def regression_data(
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    config: EstimatorConfig,
    *,
    u_previous: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The filtered regression (4.7.1) of an open-loop record, as :class:`RecursiveEstimator`
    sees it.

    Parameters
    ----------
    u, y
        ``u[t]`` is held over sample t, ``y[t]`` measured at t (the plant ``A y = B u(t-1)``).
    config
        RLS structure (``nc = 0``).
    u_previous
        ``u[-1]``; default ``u[0]`` (no step before the record). Use 0 for a plant from rest.

    Returns
    -------
    Phi, target
        ``Phi[k] = φ(k+1)`` and ``target[k] = Δy^e(k+1)`` for the samples ``t = 1 .. N-1`` (the
        first sample starts the data history); filters start from rest, as the recursion does.
    """

    from scipy import signal  # noqa: PLC0415 - lazy: 0.6 s at import, nodes start faster

    if config.nc:
        msg = f'regression_data: the batch regression needs nc = 0, got nc = {config.nc}'
        raise ValueError(msg)
    ua, ya = _update_inputs(u, y, u_previous)
    ce = np.array(config.C_e)
    due = np.asarray(signal.lfilter([1.0], ce, np.diff(ua)), dtype=float)  # Δu^e = Δu/C_e
    dye = np.asarray(signal.lfilter([1.0], ce, np.diff(ya)), dtype=float)  # Δy^e = Δy/C_e
    m = dye.size
    Phi = np.zeros((m, config.n_theta))
    for i in range(1, config.na + 1):
        Phi[i:, i - 1] = -dye[: m - i]  # -Δy^e(t-i)
    for j in range(config.nb + 1):
        Phi[j:, config.na + j] = due[: m - j]  # Δu^e(t-1-j)
    return Phi, dye


@dataclass(frozen=True, slots=True)
class BatchFit:
    """Result of :func:`batch_least_squares`.

    Attributes
    ----------
    theta
        θ = [a1..a_na, b0..b_nb].
    model
        The same as a :class:`ModelEstimate` (``C`` = ``C_e``; ``condition`` of the stacked
        weighted regressor, squared, i.e. of the normal matrix).
    residual_rms
        Root mean square of the (unweighted) residuals ``Δy^e - Φθ``.
    """

    theta: FloatArray
    model: ModelEstimate
    residual_rms: float


def batch_least_squares(
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    config: EstimatorConfig,
    *,
    u_previous: float | None = None,
    forgetting: npt.ArrayLike | None = None,
    prior: bool = False,
) -> BatchFit:
    """Weighted least squares over the regression of :func:`regression_data`.

    Parameters
    ----------
    u, y, config, u_previous
        As :func:`regression_data`.
    forgetting
        ``λ_k`` per regression row: the information before row k is multiplied by ``λ_k``
        before row k is added, ``R_k = λ_k R_{k-1} + φ_k φ_kᵀ``. Default all ones. The
        recursive estimator corresponds to ``λ_k = μ(t-1)`` of the previous update (1 for the
        first row).
    prior
        Include the prior ``(θ(0), P(0))`` of ``config`` as ``R_0 = P(0)^-1``,
        ``r_0 = P(0)^-1 θ(0)``; then the result equals the recursive estimate exactly (up to
        rounding) whenever the covariance was not rescaled by inflation.

    Returns
    -------
    BatchFit

    Notes
    -----
    Minimises ``Σ_k w_k (Δy^e_k - φ_kᵀθ)^2 + w_0 (θ - θ0)ᵀ P(0)^-1 (θ - θ0)`` with
    ``w_k = Π_{j>k} λ_j`` and ``w_0 = Π_j λ_j``, by ``lstsq`` on the rows scaled by
    ``sqrt(w_k)`` (no normal equations, no inverse; ``P(0)`` is diagonal).
    """
    Phi, target = regression_data(u, y, config, u_previous=u_previous)
    m = target.size
    lam = np.ones(m) if forgetting is None else np.asarray(forgetting, dtype=float).ravel()
    if lam.size != m or not np.all(np.isfinite(lam)) or not np.all(lam > 0):
        msg = f'forgetting: need {m} finite positive factors, got {lam.size} values'
        raise ValueError(msg)
    # w_k = Π_{j=k+1}^{m} λ_j (rows), w_0 = Π_{j=1}^{m} λ_j (prior)
    tail = np.concatenate([np.cumprod(lam[::-1])[::-1][1:], [1.0]])
    w0 = float(np.prod(lam))
    rows = Phi * np.sqrt(tail)[:, None]  # sqrt(w_k) φ_kᵀ
    rhs = target * np.sqrt(tail)  # sqrt(w_k) Δy^e_k
    if prior:
        p0 = config.initial_P_diagonal()
        scale = np.sqrt(w0 / p0)  # sqrt(w_0 P(0)^-1), P(0) diagonal
        rows = np.vstack([np.diag(scale), rows])
        rhs = np.concatenate([scale * config.initial_theta(), rhs])
    theta, _, _, sv = np.linalg.lstsq(rows, rhs, rcond=None)
    theta = np.asarray(theta, dtype=float)
    condition = float((sv[0] / sv[-1]) ** 2) if sv.size and sv[-1] > 0 else math.inf
    na = config.na
    model = ModelEstimate(
        A=_readonly([1.0, *theta[:na]]),
        B=_readonly(theta[na:]),
        C=_readonly(config.C_e),
        condition=condition,
    )
    res = target - Phi @ theta  # Δy^e - Φθ
    return BatchFit(
        theta=_readonly(theta),
        model=model,
        residual_rms=float(np.sqrt(np.mean(res**2))) if m else 0.0,
    )


@dataclass(frozen=True, slots=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    final
        The last estimate.
    estimates
        One :class:`ModelEstimate` per sample.
    theta
        θ after each sample, shape ``(N, n_theta)`` (the last accepted θ).
    state
        The estimator state at the end.
    """

    final: ModelEstimate
    estimates: tuple[ModelEstimate, ...]
    theta: FloatArray
    state: EstimatorState


def identify(
    u: npt.ArrayLike,
    y: npt.ArrayLike,
    config: EstimatorConfig,
    *,
    u_previous: float | None = None,
    setpoint: npt.ArrayLike | None = None,
) -> Identification:
    """Open-loop identification: run :class:`RecursiveEstimator` over a record.

    Parameters
    ----------
    u, y
        ``u[t]`` held over sample t, ``y[t]`` measured at t; call t is
        ``update(u[t-1], y[t])`` with ``u[-1] = u_previous``.
    config
        Estimator settings.
    u_previous
        ``u[-1]``; default ``u[0]``. Use 0 for a plant that starts from rest at zero.
    setpoint
        Optional ``w[t]`` passed to each update (covariance inflation on changes).

    Returns
    -------
    Identification
    """
    ua, ya = _update_inputs(u, y, u_previous)
    w = None if setpoint is None else np.asarray(setpoint, dtype=float).ravel()
    if w is not None and w.size != ya.size:
        msg = f'setpoint: need {ya.size} values, got {w.size}'
        raise ValueError(msg)
    est = RecursiveEstimator(config)
    estimates: list[ModelEstimate] = []
    thetas = np.zeros((ya.size, config.n_theta))
    for t in range(ya.size):
        estimates.append(
            est.update(float(ua[t]), float(ya[t]), setpoint=None if w is None else float(w[t]))
        )
        thetas[t] = est._theta
    thetas.flags.writeable = False
    return Identification(
        final=estimates[-1], estimates=tuple(estimates), theta=thetas, state=est.state
    )

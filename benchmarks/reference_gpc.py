"""A straightforward GPC design used as the benchmark baseline.

Each Diophantine equation ``C P = E_j AΔ + q^-j F_j`` is solved on its own by polynomial
long division with numpy, ``G_j = E_j B`` is split by a second division by C, and the law
follows (2.3.14). Correct but unoptimised: the way one would first write it.
"""

from __future__ import annotations

import numpy as np

from gpc_ros.control.control_law import RSTLaw
from gpc_ros.core.poly import DELTA, Poly, mul


def _series(num: Poly, den: Poly, n: int) -> Poly:
    """First n coefficients of num/den (den monic) by long division."""
    out = np.zeros(n)
    rem = np.zeros(n + den.size)
    rem[: num.size] = num
    for k in range(n):
        out[k] = rem[k]
        rem[k : k + den.size] -= out[k] * den
    return out


def reference_design(
    A: Poly, B: Poly, *, C: Poly, P: Poly, n1: int, n2: int, nu: int, lam: float
) -> RSTLaw:
    a_bar = mul(A, DELTA)
    CP = mul(C, P)
    gt = _series(mul(P, B), a_bar, n2)  # g̃: first coefficients of PB/(AΔ)
    F_rows, Gbar_rows = [], []
    for j in range(n1, n2 + 1):
        E = _series(CP, a_bar, j)
        resid = np.zeros(max(CP.size, j + a_bar.size))
        resid[: CP.size] += CP
        resid[: j + a_bar.size - 1] -= np.convolve(E, a_bar)
        F_rows.append(resid[j : j + a_bar.size - 1])
        G = np.convolve(E, B)
        GtC = np.convolve(gt[:j], C)
        n = max(G.size, GtC.size)
        diff = np.zeros(n)
        diff[: G.size] += G
        diff[: GtC.size] -= GtC
        Gbar_rows.append(diff[j:])
    rows = n2 - n1 + 1
    G_r = np.zeros((rows, nu))
    for r, j in enumerate(range(n1, n2 + 1)):
        for k in range(nu):
            if j - 1 - k >= 0:
                G_r[r, k] = gt[j - 1 - k]
    K = np.linalg.solve(G_r.T @ G_r + lam * np.eye(nu), G_r.T)
    h = K[0]
    S = sum(hj * F for hj, F in zip(h, F_rows, strict=True))
    lg = max(len(g) for g in Gbar_rows)
    Gs = np.zeros(lg)
    for hj, g in zip(h, Gbar_rows, strict=True):
        Gs[: g.size] += hj * g
    T = np.zeros(max(C.size, lg + 1))
    T[: C.size] += C
    T[1 : 1 + lg] += Gs
    return RSTLaw(T=T, R=C * float(np.sum(h)), S=np.asarray(S))


def reference_move(law: RSTLaw, w: Poly, y: Poly, du: Poly) -> float:
    """One move of ``T Δu = R w - S y`` with numpy dot products (histories newest first)."""
    acc = law.R @ w[: law.R.size] - law.S @ y[: law.S.size] - law.T[1:] @ du[: law.T.size - 1]
    return float(acc / law.T[0])

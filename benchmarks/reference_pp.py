"""A straightforward pole-placement design used as the benchmark baseline (3.2.3 with inv)."""

from __future__ import annotations

import numpy as np

from gpc_ros.control.control_law import RSTLaw
from gpc_ros.core.poly import DELTA, Poly, mul


def reference_pp_design(A: Poly, B: Poly, *, P: Poly, C: Poly) -> RSTLaw:
    a_bar = mul(A, DELTA)
    PC = mul(P, C)
    na, nb = A.size - 1, B.size - 1
    ng, nf = nb, max(na, PC.size - 1 - nb - 1)
    n = ng + nf + 2
    S = np.zeros((n, n))
    for i in range(ng + 1):
        S[i : i + a_bar.size, i] = a_bar[: n - i]
    for i in range(nf + 1):
        S[i + 1 : i + 1 + B.size, ng + 1 + i] = B[: n - i - 1]
    rhs = np.zeros(n)
    rhs[: PC.size] = PC
    x = np.linalg.inv(S) @ rhs
    G, F = x[: ng + 1], x[ng + 1 :]
    H = float(np.sum(P)) * C / float(np.sum(B))
    return RSTLaw(T=G, R=H, S=F)

"""Tables 5.5-5.7 in pattern: first-order models of Rohrs' process F and of Process C.

Open-loop identification with a 9-bit PRBS (x^9 + x^5 + 1, +-1, one bit per sample, 511
samples), no noise, plants from rest (``u_previous = 0``).

Tolerances: the thesis gives neither its PRBS (seed/phase, clock) nor the trace used, and its
estimates are "tuned" end-of-run values of constant-trace RLS, whose weighting depends on the
trace. The digest's independent batch-LS check (digest 7) differs from the thesis by up to 0.03
in a1 and 16 % in b0. So: |Δa1| <= 0.05 and b0 within 30 % of the thesis value; for the
nb = 2 model each b_i within 0.01 (the b_i are 0.01-0.07 and only their sum is well
determined). The signs are the point of the tables and are asserted strictly.

Trace: the constant-trace memory is set by tr_0 E[φᵀφ] (the forgetting factor is about
1 - tr_0 φᵀφ/n^2), and E[φᵀφ] differs by 100x between C_e = 1 and C_e = (1 - .9q^-1)^2, so the
recursive runs use tr_0 = kappa/mean(φᵀφ) for the same kappa in every case.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from gpc_ros.core.poly import shift, zoh_discretize
from gpc_ros.estimation.batch import batch_least_squares, identify, regression_data
from gpc_ros.estimation.config import EstimatorConfig

CE1 = (1.0,)
CE2 = (1.0, -1.8, 0.81)  # (1 - .9q^-1)^2


def prbs9(n: int = 511) -> np.ndarray:
    """9-bit maximum-length PRBS, x^9 + x^5 + 1, +-1, one bit per sample."""
    reg = [1] * 9
    out = []
    for _ in range(n):
        out.append(1.0 if reg[8] else -1.0)
        reg = [reg[8] ^ reg[4], *reg[:8]]
    return np.array(out)


def plant(name: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(A, B, static gain) of Process F (Rohrs, T_s = 0.1) or Process C (T_s = 1)."""
    if name == 'F':
        A, B = zoh_discretize([458.0], np.convolve([1.0, 1.0], [1.0, 30.0, 229.0]).tolist(), 0.1)
        return A, B, 2.0
    den = np.convolve(np.convolve([1.0, 1.0], [3.0, 1.0]), [5.0, 1.0])
    A, B = zoh_discretize([1.0], den.tolist(), 1.0)
    return A, B, 1.0


def record(name: str) -> tuple[np.ndarray, np.ndarray]:
    A, B, _ = plant(name)
    u = prbs9()
    return u, signal.lfilter(shift(B, 1), A, u)


def test_prbs_is_maximum_length() -> None:
    u = prbs9(1022)
    np.testing.assert_array_equal(u[:511], u[511:])
    assert abs(u[:511].sum()) == 1.0  # 256 ones and 255 minus ones
    assert all(not np.array_equal(u[:511], np.roll(u[:511], k)) for k in range(1, 511))


def normalised_trace(name: str, config: EstimatorConfig, kappa: float) -> float:
    u, y = record(name)
    Phi, _ = regression_data(u, y, config, u_previous=0.0)
    return kappa / float(np.mean(np.sum(Phi**2, axis=1)))


def recursive(name: str, config: EstimatorConfig, kappa: float) -> np.ndarray:
    u, y = record(name)
    cfg = EstimatorConfig(
        na=config.na, nb=config.nb, C_e=config.C_e, trace=normalised_trace(name, config, kappa)
    )
    return identify(u, y, cfg, u_previous=0.0).state.theta


THESIS = {  # (process, nb, C_e): thesis [a1, b0, ...]
    ('F', 0, CE2): [-0.93, 0.145],
    ('C', 0, CE2): [-0.94, 0.080],
    ('C', 2, CE2): [-0.91, 0.012, 0.023, 0.065],
}


@pytest.mark.parametrize(('name', 'nb'), [('F', 0), ('C', 0), ('C', 2)])
def test_batch_with_second_order_c_e_matches_thesis(name: str, nb: int) -> None:
    u, y = record(name)
    theta = batch_least_squares(u, y, EstimatorConfig(na=1, nb=nb, C_e=CE2), u_previous=0.0).theta
    ref = THESIS[(name, nb, CE2)]
    assert abs(theta[0] - ref[0]) <= 0.05
    if nb == 0:
        assert theta[1] > 0 and abs(theta[1] / ref[1] - 1.0) <= 0.30
    else:
        np.testing.assert_allclose(theta[1:], ref[1:], atol=0.01)
        assert theta[1:].sum() > 0


@pytest.mark.parametrize('name', ['F', 'C'])
def test_batch_with_c_e_one_has_wrong_gain_sign(name: str) -> None:
    u, y = record(name)
    theta = batch_least_squares(u, y, EstimatorConfig(na=1, nb=0, C_e=CE1), u_previous=0.0).theta
    assert theta[1] < 0.0  # b0 < 0 although the process gain is positive (Tables 5.5, 5.6)
    assert -1.0 < theta[0] < 0.0


@pytest.mark.parametrize('kappa', [0.3, 1.0, 3.0])
@pytest.mark.parametrize('name', ['F', 'C'])
def test_recursive_sign_pattern_over_a_range_of_traces(name: str, kappa: float) -> None:
    """Constant-trace RLS: wrong sign with C_e = 1, right sign with C_e = (1 - .9q^-1)^2."""
    assert recursive(name, EstimatorConfig(na=1, nb=0, C_e=CE1), kappa)[1] < 0.0
    assert recursive(name, EstimatorConfig(na=1, nb=0, C_e=CE2), kappa)[1] > 0.0


@pytest.mark.parametrize(('name', 'nb'), [('F', 0), ('C', 0), ('C', 2)])
def test_recursive_with_second_order_c_e_close_to_thesis(name: str, nb: int) -> None:
    """kappa = 0.3: the longest memory of the scanned traces (mean μ 0.94-0.99).

    Larger traces (shorter memory) move the end-of-run values: at kappa = 1 F gives
    a1 = -0.995 (0.065 from the thesis) and C gives b0 = 0.045 (-44 %); see the report.
    """
    theta = recursive(name, EstimatorConfig(na=1, nb=nb, C_e=CE2), 0.3)
    ref = THESIS[(name, nb, CE2)]
    assert abs(theta[0] - ref[0]) <= 0.05
    if nb == 0:
        assert abs(theta[1] / ref[1] - 1.0) <= 0.30
    else:
        np.testing.assert_allclose(theta[1:], ref[1:], atol=0.01)


@pytest.mark.parametrize('trace', [0.1, 1.0, 100.0])
@pytest.mark.parametrize('nc', [1, 2, 3])
@pytest.mark.parametrize('name', ['F', 'C'])
def test_els_gives_no_good_low_frequency_first_order_model(
    name: str, nc: int, trace: float
) -> None:
    """ELS (C_e = 1, a posteriori residuals): wrong gain sign or static gain off by > 50 %."""
    u, y = record(name)
    cfg = EstimatorConfig(na=1, nb=0, method='els', nc=nc, trace=trace)
    final = identify(u, y, cfg, u_previous=0.0).final
    gain = final.B.sum() / final.A.sum()
    true_gain = plant(name)[2]
    assert gain < 0.0 or abs(gain / true_gain - 1.0) > 0.5
    assert np.all(np.abs(np.roots(final.C)) <= 0.99 + 1e-9)  # published C_hat inverse-stable

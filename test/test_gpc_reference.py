"""Reference numbers of the thesis (chapters 4-5) for GPC, through gpc_ros.sim.analysis.

Sources: thesis-digest §4.1 (exact model), §4.4 (model-plant mismatch), §7 (independent
checks). Where the thesis only states an outcome ("stable only for N2 >= 34"), the outcome is
tested; where the digest adds a recomputed number ([CHECKED]), that number is tested too, with a
tolerance that matches the digits printed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from gpc_ros.control.control_law import RSTLaw
from gpc_ros.control.gpc import (
    GPCConfig,
    design_gpc,
    minimum_horizon,
    preset,
    second_order_reference,
    zeta_from_overshoot,
)
from gpc_ros.core.poly import Poly, at_one
from gpc_ros.sim import analysis

A_C, B_C, _ = analysis.thesis_process('C')
A_D, B_D, _ = analysis.thesis_process('D')
A_E, B_E, _ = analysis.thesis_process('E')
A_F, B_F, _ = analysis.thesis_process('F')
ROM_F = (np.array([1.0, -0.93]), np.array([0.145]))  # Table 5.5, RLS with C_e = (1-.9q^-1)^2
ROM_C1 = (np.array([1.0, -0.94]), np.array([0.080]))  # Table 5.6
ROM_C2 = (np.array([1.0, -0.91]), np.array([0.012, 0.023, 0.065]))  # Table 5.7
CC_1 = np.array([1.0, -0.9])
CC_2 = np.array([1.0, -1.8, 0.81])  # (1 - .9q^-1)^2


def _poles(
    config: GPCConfig, model: tuple[Poly, Poly], plant: tuple[Poly, Poly]
) -> analysis.ComplexArray:
    return analysis.closed_loop_poles(design_gpc(*model, config).law, *plant)


def _radius(config: GPCConfig, model: tuple[Poly, Poly], plant: tuple[Poly, Poly]) -> float:
    return analysis.closed_loop(design_gpc(*model, config).law, *plant).max_abs_pole


def _assert_poles(
    computed: analysis.ComplexArray, printed: list[complex], *, atol: float, rest: float
) -> None:
    """The largest ``len(printed)`` poles match the printed ones; all others are below ``rest``."""
    k = len(printed)
    top, others = computed[:k], computed[k:]
    cost = np.abs(top[:, None] - np.asarray(printed)[None, :])
    rows, cols = linear_sum_assignment(cost)
    assert np.max(cost[rows, cols]) <= atol, (top, printed)
    assert others.size == 0 or np.max(np.abs(others)) < rest, others


# ------------------------------------------------------------------------------------------
# Table 5.3: DMF on Process C.

TABLE_5_3 = [
    # N2, NU, λ, p1, printed closed-loop poles
    (4, 4, 0.0, 0.9, [0.9000, -2.5862, -0.1798]),
    (5, 4, 0.0, 0.9, [0.9000, -0.3821, -0.1799]),
    (4, 4, 1e-6, 0.9, [0.9000, -2.0574, -0.1803]),
    (4, 4, 1e-5, 0.9, [0.9000, -0.8820, -0.1853]),
    (10, 4, 0.0, 0.0, [0.0, -0.2252 + 0.0399j, -0.2252 - 0.0399j]),
    (10, 4, 0.0, 0.6, [0.6004, -0.3458, -0.1835]),
    (10, 4, 0.0, 0.8, [0.7999, -0.3521, -0.1827]),
    (10, 4, 0.0, 0.9, [0.9004, -0.3545, -0.1824]),
]


@pytest.mark.parametrize(('n2', 'nu', 'lam', 'p1', 'printed'), TABLE_5_3)
def test_table_5_3_dmf_closed_loop_poles(
    n2: int, nu: int, lam: float, p1: float, printed: list[complex]
) -> None:
    # N1 = 1, P = (1 - p1 q^-1)/(1 - p1). The thesis prints 4 decimals computed from rounded
    # coefficients (the digest's recomputation differs by up to 0.0017 in the cancellation
    # row), hence atol 2e-3. T AΔ + q^-1 BS has degree na + nb + 1 = 6, but only three poles
    # are placed away from the origin; the rest sit at z = 0 (C_c = 1 is a deadbeat observer:
    # 4.5.15 with C = 1 adds no poles), which the thesis does not list. A root of multiplicity
    # m at the origin is computed with magnitude ~eps^(1/m), up to ~2e-4 here, hence 1e-3.
    P = np.array([1.0, -p1]) / (1.0 - p1)
    config = GPCConfig(n1=1, n2=n2, nu=nu, lam=lam, P=P)
    _assert_poles(_poles(config, (A_C, B_C), (A_C, B_C)), printed, atol=2e-3, rest=1e-3)


def test_table_5_3_detuning_with_lambda_needs_lambda_above_about_9e_6() -> None:
    # "Stability needs λ > λ_0 ≈ 9×10^-6" for N2 = NU = 4, p1 = 0.9 (text after Table 5.3).
    P = np.array([1.0, -0.9]) / 0.1

    def design(lam: float) -> RSTLaw:
        return design_gpc(A_C, B_C, GPCConfig(n2=4, nu=4, lam=lam, P=P)).law

    boundary = analysis.stability_boundary(design, 'lam', 1e-7, 1e-4, A=A_C, B=B_C, tol=1e-8)
    assert not boundary.stable_at_lower
    assert boundary.value == pytest.approx(9e-6, rel=0.15)  # "≈ 9×10^-6": one digit


# ------------------------------------------------------------------------------------------
# Exact-model OH / LW (section 5.2, digest §4.1).


def test_process_e_oh_is_stable_only_for_n2_at_least_5() -> None:
    # Partial sums of g are negative up to N2 = 4 (N_min = 5, 4.2.6); digest: max |pole| 1.096
    # at N2 = 4 and 0.78 at N2 = 5 (2 decimals printed at N2 = 5).
    radii = {n2: _radius(GPCConfig(n2=n2), (A_E, B_E), (A_E, B_E)) for n2 in range(1, 31)}
    assert all(radii[n2] > 1.0 for n2 in range(1, 5))
    assert all(radii[n2] < 1.0 for n2 in range(5, 31))
    assert radii[4] == pytest.approx(1.096, abs=1e-3)
    assert radii[5] == pytest.approx(0.78, abs=5e-3)
    assert minimum_horizon(A_E, B_E) == 5


def test_process_e_step_response_coefficients() -> None:
    # -.0864, -.0652, .0101, .1085, .2129, .3140 [L2331]: g̃ of P B/(AΔ) with P = 1; 4 decimals.
    design = design_gpc(A_E, B_E, GPCConfig(n2=6))
    expected = [-0.0864, -0.0652, 0.0101, 0.1085, 0.2129, 0.3140]
    np.testing.assert_allclose(design.g[:6], expected, atol=5e-5)


def test_process_d_lw_lambda_boundary() -> None:
    # Stable only for λ < 299 (Fig 5.4); LW with NU = 3, N1 = 2, N2 = 10; digest: 298.7. The
    # thesis gives 3 digits, so ±1.
    def design(lam: float) -> RSTLaw:
        return design_gpc(A_D, B_D, GPCConfig(n1=2, n2=10, nu=3, lam=lam)).law

    boundary = analysis.stability_boundary(design, 'lam', 1.0, 1000.0, A=A_D, B=B_D, tol=1e-3)
    assert boundary.stable_at_lower
    assert boundary.value == pytest.approx(298.7, abs=1.0)


def test_lw_at_lambda_zero_is_deadbeat_on_process_c() -> None:
    # Fig 5.3: λ = 0 puts all poles at the origin (N2 = 10, NU = 4, N1 = 3). The computed
    # roots of a 6-fold root at 0 have magnitude ~eps^(1/6) ~ 1e-3, so test the polynomial:
    # Φ = t0 to rounding.
    law = design_gpc(A_C, B_C, preset('lw', na=3, nb=2, lam_rel=0.0)).law
    phi = analysis.characteristic_polynomial(law, A_C, B_C)
    np.testing.assert_allclose(phi[1:] / phi[0], 0.0, atol=1e-9)


def test_process_e_lw_is_stable_for_every_lambda() -> None:
    for lam in (0.0, 1e-3, 1e-1, 1.0, 10.0, 1e3, 1e6):
        config = GPCConfig(n1=2, n2=10, nu=3, lam=lam)
        assert _radius(config, (A_E, B_E), (A_E, B_E)) < 1.0


def test_fig_5_1_oh_poles_on_process_c() -> None:
    # Digest §4.1 [CHECKED], 3 decimals printed: atol 1e-3 (the rounding of the last digit).
    cases: dict[int, list[complex]] = {
        2: [0.094 + 0.455j, 0.094 - 0.455j, 0.171],
        10: [0.367, 0.694 + 0.120j, 0.694 - 0.120j],
        100: [0.368, 0.720, 0.810],
    }
    for n2, printed in cases.items():
        poles = _poles(GPCConfig(n2=n2), (A_C, B_C), (A_C, B_C))
        _assert_poles(poles, printed, atol=1e-3, rest=1e-3)


def test_process_d_oh_n2_2_poles() -> None:
    poles = _poles(GPCConfig(n2=2), (A_D, B_D), (A_D, B_D))
    _assert_poles(poles, [0.346 + 0.367j, 0.346 - 0.367j], atol=1e-3, rest=1e-3)


def test_process_c_gain_and_lambda_rel() -> None:
    # B(1) = 0.03248 (5 digits) and λ_rel = 948 gives λ = 1 (Fig 5.7b); 948 has 3 digits, so
    # λ = 1 to 1e-3 relative (948 × 0.0324810² = 1.00015).
    assert at_one(B_C) == pytest.approx(0.03248, abs=5e-6)
    design = design_gpc(A_C, B_C, GPCConfig(lam_rel=948.0, n1=3, nu=4))
    assert design.lam == pytest.approx(1.0, rel=1e-3)


def test_lambda_start_guide_on_process_c_lw() -> None:
    # trace(G_rᵀG_r) ≈ 3.79 ("of order 4" [L2389]) with NU = 4, N1 = 3, N2 = 10; lam_start is
    # trace/NU (4.3.10, reconstruction m = 1). 3 digits printed: atol 5e-3.
    design = design_gpc(A_C, B_C, preset('lw', na=3, nb=2))
    assert design.lam_start * 4 == pytest.approx(3.79, abs=5e-3)


# ------------------------------------------------------------------------------------------
# Model-plant mismatch (Table 5.8, digest §4.4).


def test_rohrs_oh_needs_n2_at_least_34() -> None:
    # Fig 5.19 with C_c = 1: stable only for N2 >= 34. At N2 = 34 the exact plant's max |pole| is
    # 0.99996, 4e-5 inside the unit circle; the 4-digit coefficients of Table 5.1 move it by
    # about 5e-5 and put the boundary at 35, so either is consistent with the thesis.
    def design(plant: tuple[Poly, Poly]) -> int:
        def law(n2: int) -> RSTLaw:
            return design_gpc(*ROM_F, GPCConfig(n2=n2)).law

        boundary = analysis.stability_boundary(
            law, 'n2', 2, 200, A=plant[0], B=plant[1], integer=True
        )
        return int(boundary.first_stable)

    rounded = (np.array([1.0, -1.3422, 0.4455, -0.0450]), np.array([0.03700, 0.07172, 0.00785]))
    assert design((A_F, B_F)) == 34
    assert design(rounded) in (34, 35)
    for n2 in (40, 60, 100, 300):  # and it stays stable as N2 grows
        assert _radius(GPCConfig(n2=n2), ROM_F, (A_F, B_F)) < 1.0


def test_rohrs_lw_lambda_boundary_and_start_value() -> None:
    # Fig 5.20: stable for λ >= 0.16 (the extraction's "16" lost its decimal point; digest
    # boundary 0.158, 2 digits printed: ±0.01); trace(G_rᵀG_r)/NU = 4.54 (3 digits: ±0.005).
    config = GPCConfig(n1=1, n2=10, nu=2)

    def design(lam: float) -> RSTLaw:
        return design_gpc(*ROM_F, replace(config, lam=lam)).law

    boundary = analysis.stability_boundary(design, 'lam', 1e-3, 10.0, A=A_F, B=B_F, tol=1e-4)
    assert not boundary.stable_at_lower
    assert boundary.value == pytest.approx(0.158, abs=0.01)
    assert design_gpc(*ROM_F, config).lam_start == pytest.approx(4.54, abs=0.005)


def test_rohrs_dmf_p1_boundary() -> None:
    # Fig 5.22: stable iff p1 >= 0.91 (NU = 2, N2 = 10, C_c = 1); digest: 0.905.
    def design(p1: float) -> RSTLaw:
        P = np.array([1.0, -p1]) / (1.0 - p1)
        return design_gpc(*ROM_F, GPCConfig(n2=10, nu=2, P=P)).law

    boundary = analysis.stability_boundary(design, 'p1', 0.5, 0.99, A=A_F, B=B_F, tol=1e-4)
    assert not boundary.stable_at_lower
    assert 0.90 <= boundary.value <= 0.91


MISMATCH_ROWS = [
    # figure, config, model, plant, C_c -> max |pole| (digest §4.4, 3 decimals: atol 1e-3)
    ('5.19', GPCConfig(n2=10), ROM_F, (A_F, B_F), CC_1, 0.917),
    ('5.19', GPCConfig(n2=10), ROM_F, (A_F, B_F), CC_2, 0.940),
    ('5.21', GPCConfig(n2=10, nu=2, lam=1.0), ROM_F, (A_F, B_F), CC_1, 0.914),
    ('5.21', GPCConfig(n2=10, nu=2, lam=1.0), ROM_F, (A_F, B_F), CC_2, 0.939),
    (
        '5.22',
        GPCConfig(n2=10, nu=2, P=np.array([1.0, -0.8]) / 0.2),
        ROM_F,
        (A_F, B_F),
        CC_1,
        0.915,
    ),
    (
        '5.22',
        GPCConfig(n2=10, nu=2, P=np.array([1.0, -0.8]) / 0.2),
        ROM_F,
        (A_F, B_F),
        CC_2,
        0.965,
    ),
    ('5.23', GPCConfig(n2=10), ROM_C1, (A_C, B_C), np.array([1.0]), 1.157),
    ('5.23', GPCConfig(n2=10), ROM_C1, (A_C, B_C), CC_1, 0.930),
    ('5.23', GPCConfig(n2=10), ROM_C1, (A_C, B_C), CC_2, 0.954),
    ('5.24', GPCConfig(n2=10), ROM_C2, (A_C, B_C), np.array([1.0]), 0.905),
    ('5.24', GPCConfig(n2=10), ROM_C2, (A_C, B_C), CC_1, 0.924),
    ('5.24', GPCConfig(n2=10), ROM_C2, (A_C, B_C), CC_2, 0.947),
]


@pytest.mark.parametrize(
    'row', MISMATCH_ROWS, ids=[f'{r[0]}-{i}' for i, r in enumerate(MISMATCH_ROWS)]
)
def test_mismatch_max_abs_pole(
    row: tuple[str, GPCConfig, tuple[Poly, Poly], tuple[Poly, Poly], Poly, float],
) -> None:
    # The thesis states the outcomes (C_c stabilises F at N2 = 10; C unstable with C_c = 1 and
    # the first-order ROM, stable with the other); the digits are the digest's recomputation.
    _, config, model, plant, C_c, radius = row
    assert _radius(replace(config, C_c=C_c), model, plant) == pytest.approx(radius, abs=1e-3)


def test_rohrs_oh_n2_10_is_unstable_without_c_c() -> None:
    assert _radius(GPCConfig(n2=10), ROM_F, (A_F, B_F)) > 1.0


# ------------------------------------------------------------------------------------------
# Reference models (4.4).


def test_fig_5_8_second_order_reference_model() -> None:
    # P = 12.407 - 17.820 q^-1 + 6.413 q^-2 [L2393] is reproduced with ζ = 0.99, τ = 3, T = 1.
    # The normalisation divides by 1 + p1 + p2 ≈ 0.08, so a rounding of p1, p2 in the 4th
    # decimal moves the printed coefficients by up to ~7e-3: atol 2e-3 covers what we see
    # (1.1e-3 on p1). ζ = 1 gives 12.445, -17.834, 6.389 (digest §2.4), 3 decimals: 5e-4.
    P = second_order_reference(3.0, 0.99, 1.0)
    np.testing.assert_allclose(P / at_one(P), [12.407, -17.820, 6.413], atol=2e-3)
    P = second_order_reference(3.0, 1.0, 1.0)
    np.testing.assert_allclose(P / at_one(P), [12.445, -17.834, 6.389], atol=5e-4)


@pytest.mark.parametrize(
    ('overshoot', 'zeta'), [(0.05, 0.69), (0.10, 0.59), (0.15, 0.52), (0.20, 0.46), (0.25, 0.40)]
)
def test_zeta_from_overshoot_table(overshoot: float, zeta: float) -> None:
    # Table after (4.4.9), 2 decimals printed: atol 5e-3.
    assert zeta_from_overshoot(overshoot) == pytest.approx(zeta, abs=5e-3)

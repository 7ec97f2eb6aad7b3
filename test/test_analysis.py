"""Closed-loop analysis (gpc_ros.sim.analysis) against direct simulation and closed forms."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import numpy.typing as npt
import pytest

from gpc_ros.control.control_law import IncrementalController, RSTLaw
from gpc_ros.control.gpc import GPCConfig, design_gpc, preset
from gpc_ros.control.pid import PIDConfig, pid_law
from gpc_ros.control.pole_placement import PPConfig, closed_loop_characteristic, design_pp
from gpc_ros.core.poly import Poly, mul, to_dlti
from gpc_ros.sim import analysis

ROM_F = (np.array([1.0, -0.93]), np.array([0.145]))  # Table 5.5, C_e = (1 - .9q^-1)^2


def simulate_loop(
    law: RSTLaw,
    A: Poly,
    B: Poly,
    *,
    w: npt.ArrayLike,
    d_u: npt.ArrayLike | None = None,
    d_y: npt.ArrayLike | None = None,
) -> tuple[Poly, Poly]:
    """``A y(t) = B u(t-1) + d_u(t) + A d_y(t)`` (5.1.1) under ``law``, sample by sample."""
    w = np.asarray(w, dtype=float)
    n = w.size
    du = np.zeros(n) if d_u is None else np.asarray(d_u, dtype=float)
    dy = np.zeros(n) if d_y is None else np.asarray(d_y, dtype=float)
    controller = IncrementalController(law)
    y0 = np.zeros(n)  # A y0 = B u(t-1) + d_u: the output before the output disturbance
    u = np.zeros(n)
    y = np.zeros(n)
    for t in range(n):
        acc = du[t]
        for i in range(1, A.size):
            if t - i >= 0:
                acc -= A[i] * y0[t - i]
        for i in range(B.size):
            if t - 1 - i >= 0:
                acc += B[i] * u[t - 1 - i]
        y0[t] = acc
        y[t] = y0[t] + dy[t]
        u[t] = controller.step(float(w[t]), float(y[t]))
    return y, u


@pytest.fixture(scope='module')
def process_c() -> tuple[Poly, Poly]:
    A, B, _ = analysis.thesis_process('C')
    return A, B


def _dmf_law(A: Poly, B: Poly, *, C_c: Poly | None = None) -> RSTLaw:
    cfg = GPCConfig(n2=10, nu=4, P=np.array([1.0, -0.8]), C_c=np.array([1.0, -0.8]))
    if C_c is not None:
        cfg = replace(cfg, C_c=C_c)
    return design_gpc(A, B, cfg).law


def test_servo_and_control_transfer_functions_equal_a_closed_loop_simulation(
    process_c: tuple[Poly, Poly],
) -> None:
    # The same difference equations evaluated two ways (sample by sample through the runtime,
    # and by lfilter on the polynomials of 2.3.15-2.3.16): they agree to rounding, 1e-10.
    A, B = process_c
    law = _dmf_law(A, B)
    n = 80
    y, u = simulate_loop(law, A, B, w=np.ones(n))
    tfs = analysis.transfer_functions(law, A, B)
    np.testing.assert_allclose(y, tfs.servo.step(n), atol=1e-10)
    np.testing.assert_allclose(u, tfs.servo_u.step(n), atol=1e-10)


def test_transfer_functions_use_the_true_plant_under_mismatch() -> None:
    # Rohrs' F with its first-order model (Fig 5.21 case): the law comes from the model, the
    # loop from the true plant (5.1.2b).
    A, B, _ = analysis.thesis_process('F')
    law = design_gpc(*ROM_F, GPCConfig(n2=10, nu=2, lam=1.0, C_c=np.array([1.0, -0.9]))).law
    rng = np.random.default_rng(3)
    w = np.repeat(rng.normal(size=5), 30)
    y, u = simulate_loop(law, A, B, w=w)
    tfs = analysis.transfer_functions(law, A, B)
    np.testing.assert_allclose(y, tfs.servo.response(w), atol=1e-10)
    np.testing.assert_allclose(u, tfs.servo_u.response(w), atol=1e-10)
    assert analysis.closed_loop(law, A, B).max_abs_pole == pytest.approx(0.914, abs=1e-3)


def test_disturbance_transfer_functions_equal_simulation(process_c: tuple[Poly, Poly]) -> None:
    # G_ud = TΔ/Φ and G_yd = TAΔ/Φ (5.1.3), and u/d_u = -S/Φ, u/d_y = -SA/Φ (2.3.16).
    A, B = process_c
    law = _dmf_law(A, B)
    n = 80
    step = np.ones(n)
    tfs = analysis.transfer_functions(law, A, B)
    y, u = simulate_loop(law, A, B, w=np.zeros(n), d_u=step)
    np.testing.assert_allclose(y, tfs.input_disturbance.step(n), atol=1e-10)
    np.testing.assert_allclose(u, tfs.input_disturbance_u.step(n), atol=1e-10)
    y, u = simulate_loop(law, A, B, w=np.zeros(n), d_y=step)
    np.testing.assert_allclose(y, tfs.output_disturbance.step(n), atol=1e-10)
    np.testing.assert_allclose(u, tfs.output_disturbance_u.step(n), atol=1e-10)


def test_prefilter_multiplies_the_servo_path(process_c: tuple[Poly, Poly]) -> None:
    A, B = process_c
    law = _dmf_law(A, B)
    f_num, f_den = np.array([0.2]), np.array([1.0, -0.8])
    n = 60
    filtered = analysis.TransferFunction(f_num, f_den).step(n)
    plain = analysis.transfer_functions(law, A, B)
    with_f = analysis.transfer_functions(law, A, B, prefilter=(f_num, f_den))
    np.testing.assert_allclose(with_f.servo.step(n), plain.servo.response(filtered), atol=1e-12)


@pytest.mark.filterwarnings('ignore::scipy.signal.BadCoefficients')  # leading-zero numerators
def test_frequency_response_agrees_with_scipy_dlti(process_c: tuple[Poly, Poly]) -> None:
    # Direct evaluation at z = e^{jω} against scipy's descending-z dlti through the one
    # tested converter (poly.to_dlti); both are exact, so 1e-9 relative.
    A, B = process_c
    law = _dmf_law(A, B)
    omega = np.linspace(0.01, math.pi, 50)
    for tf in analysis.transfer_functions(law, A, B).__dict__.values():
        _, expected = to_dlti(tf.num, tf.den, dt=1.0).freqresp(w=omega)
        np.testing.assert_allclose(tf.frequency_response(omega), expected, rtol=1e-9)


@pytest.mark.parametrize('controller', ['gpc', 'gpc_mismatch', 'pp', 'pid'])
def test_offset_free_at_zero_frequency(controller: str, process_c: tuple[Poly, Poly]) -> None:
    # Every law here has integral action (the Δ of CARIMA), so |G_ud(1)| = |G_yd(1)| = 0 and
    # the servo gain is 1 (S(1) = R(1), 2.3.15), with or without mismatch: exact to rounding.
    A, B = process_c
    if controller == 'gpc':
        law = _dmf_law(A, B)
    elif controller == 'gpc_mismatch':
        law = design_gpc(np.array([1.0, -0.94]), np.array([0.08]), GPCConfig(n2=10)).law
    elif controller == 'pp':
        law = design_pp(A, B, PPConfig(P=np.array([1.0, -0.7]))).law
    else:
        law = pid_law(PIDConfig(K_c=2.0, tau_i_s=5.0, tau_d_s=1.0))
    response = analysis.frequency_response(law, A, B, omega=[0.0, 1e-3, math.pi])
    assert response.input_disturbance[0] < 1e-12
    assert response.output_disturbance[0] < 1e-12
    assert response.servo[0] == pytest.approx(1.0, abs=1e-12)
    # at Nyquist the dynamic control factor of these loops is finite and positive
    assert 0.0 < response.output_disturbance[-1] < 10.0


def test_frequency_response_rejects_frequencies_beyond_nyquist(
    process_c: tuple[Poly, Poly],
) -> None:
    A, B = process_c
    with pytest.raises(ValueError, match='omega'):
        analysis.frequency_response(_dmf_law(A, B), A, B, omega=[4.0])


def test_pole_placement_loop_has_the_designed_poles(process_c: tuple[Poly, Poly]) -> None:
    # With the exact model, G AΔ + q^-1 B F = P C (3.1.11): same polynomial from both modules.
    A, B = process_c
    cfg = PPConfig(P=np.array([1.0, -0.7]), C_c=np.array([1.0, -0.8]))
    design = design_pp(A, B, cfg)
    phi = analysis.characteristic_polynomial(design.law, A, B)
    np.testing.assert_allclose(phi, closed_loop_characteristic(A, B, design), atol=1e-12)
    n = phi.size
    expected = np.zeros(n)
    expected[:3] = mul(cfg.P, cfg.C_c)
    np.testing.assert_allclose(phi, expected, atol=1e-9)
    poles = analysis.closed_loop_poles(design.law, A, B)
    np.testing.assert_allclose(np.sort(poles.real[:2]), [0.7, 0.8], atol=1e-6)


def test_sweep_returns_the_poles_of_each_design(process_c: tuple[Poly, Poly]) -> None:
    A, B = process_c
    base = GPCConfig(n1=1, n2=10, nu=1)

    def design(n2: int) -> RSTLaw:
        return design_gpc(A, B, replace(base, n2=n2)).law

    result = analysis.sweep(design, 'n2', [2, 10, 100], A=A, B=B)
    assert result.parameter == 'n2'
    np.testing.assert_array_equal(result.values, [2, 10, 100])
    for n2, poles in zip([2, 10, 100], result.pole_sets, strict=True):
        np.testing.assert_allclose(poles, analysis.closed_loop_poles(design(n2), A, B))
    assert all(point.stable for point in result.points)


def test_sweep_keeps_failed_designs_with_their_error(process_c: tuple[Poly, Poly]) -> None:
    A, B = process_c
    B_delayed = np.concatenate([[0.0, 0.0], B])  # two samples of dead time

    def design(n1: int) -> RSTLaw:  # N1 = N2 inside the dead time: G_rᵀG_r = 0 with λ = 0
        return design_gpc(A, B_delayed, GPCConfig(n1=n1, n2=n1)).law

    result = analysis.sweep(design, 'n1', [1, 3], A=A, B=B_delayed)
    assert result.points[0].law is None
    assert 'singular' in result.points[0].error
    assert not result.points[0].stable
    assert result.pole_sets[0].size == 0
    assert result.points[1].law is not None


def test_integer_bisection_finds_the_process_e_horizon() -> None:
    # Process E under OH is stable only for N2 >= 5 (section 5.2.1).
    A, B, _ = analysis.thesis_process('E')

    def design(n2: int) -> RSTLaw:
        return design_gpc(A, B, preset('oh', na=2, nb=1, n2=n2)).law

    boundary = analysis.stability_boundary(design, 'n2', 1, 60, A=A, B=B, integer=True)
    assert (boundary.lower, boundary.upper) == (4.0, 5.0)
    assert boundary.first_stable == 5.0
    assert not boundary.stable_at_lower


def test_continuous_bisection_brackets_to_the_tolerance() -> None:
    # Process D under LW (NU = 3, N1 = 2, N2 = 10) loses stability at λ ≈ 298.7 (5.2.2).
    A, B, _ = analysis.thesis_process('D')

    def design(lam: float) -> RSTLaw:
        return design_gpc(A, B, GPCConfig(n1=2, n2=10, nu=3, lam=lam)).law

    boundary = analysis.stability_boundary(design, 'lam', 0.0, 1000.0, A=A, B=B, tol=1e-3)
    assert boundary.upper - boundary.lower <= 1e-3
    assert boundary.stable_at_lower
    assert analysis.closed_loop(design(boundary.lower), A, B).stable
    assert not analysis.closed_loop(design(boundary.upper), A, B).stable
    assert boundary.value == pytest.approx(298.7, abs=1.0)


def test_bisection_needs_a_change_of_stability() -> None:
    A, B, _ = analysis.thesis_process('E')

    def design(lam: float) -> RSTLaw:  # Process E under LW is stable for every λ (5.2.2)
        return design_gpc(A, B, preset('lw', na=2, nb=1, lam_rel=None, lam=lam)).law

    with pytest.raises(ValueError, match='stable at both ends'):
        analysis.stability_boundary(design, 'lam', 0.0, 1e4, A=A, B=B)
    with pytest.raises(ValueError, match='lower < upper'):
        analysis.stability_boundary(design, 'lam', 1.0, 1.0, A=A, B=B)


def test_design_report_is_json_ready(process_c: tuple[Poly, Poly]) -> None:
    A, B = process_c
    design = design_gpc(A, B, preset('lw', na=3, nb=2))
    report = analysis.design_report(design.law, A, B, lam=design.lam, lam_start=design.lam_start)
    decoded = json.loads(json.dumps(report))
    assert decoded['stable'] is True
    assert decoded['n_min'] == 1
    assert decoded['lam'] == pytest.approx(1.0 * sum(B) ** 2)
    assert decoded['lam_start'] == pytest.approx(design.lam_start)
    np.testing.assert_allclose(decoded['T'], design.law.T)
    np.testing.assert_allclose(decoded['R'], design.law.R)
    np.testing.assert_allclose(decoded['S'], design.law.S)
    poles = np.array([complex(re, im) for re, im in decoded['poles']])
    np.testing.assert_allclose(poles, analysis.closed_loop_poles(design.law, A, B))
    assert decoded['max_abs_pole'] == pytest.approx(np.max(np.abs(poles)))


def test_design_report_uses_the_pole_placement_names(process_c: tuple[Poly, Poly]) -> None:
    A, B = process_c
    design = design_pp(A, B, PPConfig(P=np.array([1.0, -0.7])))
    report = analysis.design_report(design.law, A, B, names=analysis.PP_NAMES)
    assert {'G', 'H', 'F'} <= report.keys()
    assert not {'T', 'R', 'S'} & report.keys()
    assert report['lam'] is None
    assert report['lam_start'] is None


def test_thesis_process_table() -> None:
    # Spot check of the Table 5.1 entries (the full table is tested with the plants).
    A, B, ts = analysis.thesis_process('f')
    assert ts == 0.1
    np.testing.assert_allclose(A, [1.0, -1.3422, 0.4455, -0.0450], atol=5e-5)
    np.testing.assert_allclose(B, [0.03700, 0.07172, 0.00785], atol=5e-6)
    with pytest.raises(ValueError, match="unknown process 'G'"):
        analysis.thesis_process('G')

"""Linear plants of thesis chapter 5 (Tables 5.1, 5.4), PRBS, registry and the contract."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gpc_ros.core.contracts import Plant, PlantSample
from gpc_ros.core.poly import at_one, roots
from plant_sim import (
    PLANT_NAMES,
    LinearPlant,
    LinearPlantConfig,
    Prbs,
    PrbsConfig,
    make_plant,
    table_5_1_model,
    time_varying_c_segments,
)

# Table 5.1 as printed (digest 2.1): B coefficients (of z^-1, z^-2, ...), A, zeros, poles.
TABLE_5_1_PRINTED = {
    'A': ([0.0952], [1, -0.9048], [], [0.9048]),
    'B': ([0.0280, 0.0234], [1, -1.5353, 0.5866], [-0.8371], [0.7165, 0.8187]),
    'C': (
        [0.00768, 0.02123, 0.00357],
        [1, -1.9031, 1.1514, -0.2158],
        [-0.1798, -2.586],
        [0.3679, 0.7165, 0.8187],
    ),
    'D': ([0.03506, 0.03665], [1, -2.2143, 1.1426], [-1.045], [0.8187, 1.396]),
    'E': ([-0.0864, 0.1468], [1, -1.4530, 0.5134], [1.699], [0.6065, 0.8465]),
    'F': (
        [0.03700, 0.07172, 0.00785],
        [1, -1.3422, 0.4455, -0.0450],
        [-0.1164, -1.822],
        [0.9048, 0.2187 + 0.0443j, 0.2187 - 0.0443j],
    ),
}


def _sorted_roots(values: object) -> np.ndarray:
    array = np.asarray(values, dtype=complex)
    return array[np.lexsort((array.imag, array.real))]


@pytest.mark.parametrize('name', sorted(TABLE_5_1_PRINTED))
def test_table_5_1_coefficients_poles_zeros(name: str) -> None:
    B_printed, A_printed, zeros, poles = TABLE_5_1_PRINTED[name]
    A, B = table_5_1_model(name)
    # The thesis rounds to 4 significant digits / 4 decimals: half a unit of the last printed
    # place is <= 5e-5, so atol 6e-5 is the rounding, not slack.
    np.testing.assert_allclose(A, A_printed, atol=6e-5)
    np.testing.assert_allclose(B, B_printed, atol=6e-5)
    # Roots printed to 4 significant digits: 1e-3 relative (plus 5e-5 absolute for the
    # 4-decimal imaginary parts of F).
    np.testing.assert_allclose(_sorted_roots(roots(B)), _sorted_roots(zeros), rtol=1e-3, atol=5e-5)
    np.testing.assert_allclose(_sorted_roots(roots(A)), _sorted_roots(poles), rtol=1e-3, atol=5e-5)


def test_sample_times_of_table_5_1() -> None:
    for name in 'ABCDE':
        assert make_plant(name).sample_time_s == 1.0
    assert make_plant('F').sample_time_s == 0.1


def test_process_e_step_response() -> None:
    plant = make_plant('E')
    plant.reset()
    ys = [plant.step(1.0).y for _ in range(6)]
    # Printed to 4 decimals [L2331]: atol 5e-5 is the rounding.
    np.testing.assert_allclose(ys, [-0.0864, -0.0652, 0.0101, 0.1085, 0.2129, 0.3140], atol=5e-5)


def test_table_5_4_segments() -> None:
    segments = time_varying_c_segments()
    assert [s.start_sample for s in segments] == [0, 150, 250, 350, 450]
    # [CHECKED] digest values to 4 significant digits: rtol 2e-4 covers the rounding.
    np.testing.assert_allclose(
        [at_one(s.B) for s in segments],
        [0.03248, 0.03248, 3.248, 0.003757, -0.04533],
        rtol=2e-4,
    )
    B_delay = segments[1].B
    np.testing.assert_array_equal(B_delay[:3], 0.0)
    assert B_delay[3] != 0.0
    assert np.max(np.abs(roots(segments[4].A))) > 1.0  # the unstable segment


def test_time_varying_c_keeps_signal_history_across_switches() -> None:
    plant = make_plant('C_time_varying')
    assert isinstance(plant, LinearPlant)
    plant.reset()
    ys = [plant.step(1.0).y for _ in range(149)]
    state_before = plant.state
    A1, B1 = plant.true_model(149)
    A2, B2 = plant.true_model(150)
    assert not np.array_equal(B1, B2)
    # Step from sample 149 uses the nominal model, from 150 the delayed one.
    y150 = plant.step(1.0).y
    manual = -float(np.dot(A1[1:], state_before.y_history[: A1.size - 1])) + float(
        np.dot(B1, [1.0, *state_before.u_history[: B1.size - 1]])
    )
    assert y150 == pytest.approx(manual, abs=1e-12)
    y151 = plant.step(1.0).y
    yh = plant.state.y_history
    # The delayed model acts on the same signal history: y(151) from y(150), y(149), ...
    manual151 = -float(np.dot(A2[1:], [y150, ys[-1], ys[-2]])) + float(np.dot(B2, [1.0] * B2.size))
    assert yh[0] == pytest.approx(manual151, abs=1e-12)
    assert y151 == pytest.approx(manual151, abs=1e-12)
    # Continuity: no jump at the switch for a constant input near steady state.
    assert abs(y150 - ys[-1]) < 1e-3


def test_true_model_matches_simulation_all_segments() -> None:
    plant = make_plant('C_time_varying', u_min=-5.0, u_max=5.0)
    assert isinstance(plant, LinearPlant)
    plant.reset()
    rng = np.random.default_rng(3)
    u_hist: list[float] = [0.0] * 8
    y_hist: list[float] = [0.0] * 8
    for t in range(549):
        A, B = plant.true_model(t)
        u = float(rng.uniform(-1, 1))
        u_hist.insert(0, u)
        expected = -float(np.dot(A[1:], y_hist[: A.size - 1])) + float(np.dot(B, u_hist[: B.size]))
        y = plant.step(u).y
        y_hist.insert(0, y)
        assert y == pytest.approx(expected, rel=1e-12, abs=1e-9)


@given(
    name=st.sampled_from(['A', 'B', 'C', 'E', 'F']),
    u=st.floats(-10, 10, allow_nan=False),
    d_u=st.floats(-1, 1, allow_nan=False),
    d_y=st.floats(-1, 1, allow_nan=False),
)
def test_steady_state_is_gain_times_input(name: str, u: float, d_u: float, d_y: float) -> None:
    A, B = table_5_1_model(name)
    plant = make_plant(name, u_initial=u, input_disturbance=d_u, output_disturbance=d_y)
    y0 = plant.reset().y
    k_p = at_one(B) / at_one(A)
    expected = k_p * u + d_u / at_one(A) + d_y
    # Exact steady state up to float round-off of (B(1) u + d_u)/A(1).
    assert y0 == pytest.approx(expected, rel=1e-9, abs=1e-9)
    for _ in range(20):
        y = plant.step(u).y
    assert y == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_disturbances_5_1_1() -> None:
    plant = make_plant('A')
    plant.reset()
    assert isinstance(plant, LinearPlant)
    plant.output_disturbance = 0.5
    assert plant.step(0.0).y == pytest.approx(0.5)  # d_y shows at once
    plant.output_disturbance = 0.0
    plant.input_disturbance = 0.1
    ys = [plant.step(0.0).y for _ in range(200)]
    assert ys[0] == pytest.approx(0.1)  # d_u enters like b0 u: through 1/A
    assert ys[-1] == pytest.approx(0.1 / (1 - 0.904837418), rel=1e-6)
    with pytest.raises(ValueError, match=r'input_disturbance.*nan'):
        plant.input_disturbance = math.nan
    with pytest.raises(ValueError, match=r'output_disturbance.*inf'):
        plant.output_disturbance = math.inf


def test_actuator_limits_report_applied_value() -> None:
    plant = make_plant('C', u_min=-5.0, u_max=5.0)
    plant.reset()
    sample = plant.step(12.0)
    assert sample.u_applied == 5.0
    assert sample.signals['u_requested'] == 12.0
    assert plant.step(-9.0).u_applied == -5.0


def test_noise_reproducible_and_sized() -> None:
    def run(seed: int) -> np.ndarray:
        plant = make_plant('C', noise_std=0.05, seed=seed)
        plant.reset()
        return np.array([plant.step(0.0).y for _ in range(4000)])

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # 4000 samples: the standard error of a sample std is 0.05/sqrt(2*4000) = 5.6e-4; 5e-3 is
    # ~9 standard errors.
    assert np.std(a) == pytest.approx(0.05, abs=5e-3)
    plant = make_plant('C', noise_std=0.05, seed=7)
    plant.reset()
    first = [plant.step(0.0).y for _ in range(10)]
    plant.reset()
    np.testing.assert_array_equal(first, [plant.step(0.0).y for _ in range(10)])


@pytest.mark.parametrize('name', PLANT_NAMES)
def test_contract_and_bad_input(name: str) -> None:
    plant = make_plant(name)
    assert isinstance(plant, Plant)
    sample = plant.reset()
    assert isinstance(sample, PlantSample)
    assert all(isinstance(v, float) for v in sample.signals.values())
    nxt = plant.step(sample.u_applied)
    assert math.isfinite(nxt.y)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match=r'u: .*(nan|inf)'):
            plant.step(bad)
    with pytest.raises(ValueError, match='u: '):
        plant.step('1.0')  # type: ignore[arg-type]


def test_unknown_plant_and_settings() -> None:
    with pytest.raises(ValueError, match=r"unknown plant 'G'.*'C_time_varying'.*'tanks'"):
        make_plant('G')
    with pytest.raises(ValueError, match='bogus'):
        make_plant('C', bogus=1.0)
    with pytest.raises(ValueError, match=r'noise_std: must be >= 0, got -1'):
        make_plant('C', noise_std=-1.0)
    with pytest.raises(ValueError, match='u_min, u_max'):
        make_plant('A', u_min=1.0, u_max=0.0)
    with pytest.raises(ValueError, match='seed'):
        make_plant('A', seed=1.5)


def test_config_is_frozen_and_replace_validates() -> None:
    A, B = table_5_1_model('A')
    config = LinearPlantConfig.fixed(A, B, noise_std=0.1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.noise_std = 0.2  # type: ignore[misc]
    with pytest.raises(ValueError, match=r'sample_time_s: must be > 0, got 0'):
        dataclasses.replace(config, sample_time_s=0.0)
    with pytest.raises(ValueError, match='A: must be monic'):
        LinearPlantConfig.fixed([2.0, 1.0], B)
    with pytest.raises(ValueError, match='B: coefficients must be finite'):
        LinearPlantConfig.fixed(A, [math.nan])


def test_prbs_period_balance_reproducible() -> None:
    prbs = Prbs(PrbsConfig(amplitude=0.5, seed=37))
    seq = prbs.generate(2 * 511)
    np.testing.assert_array_equal(seq[:511], seq[511:])
    for p in (1, 7, 73):  # the proper divisors of 511: no shorter period
        assert not np.array_equal(seq[:511], np.roll(seq[:511], p))
    assert int(np.sum(seq[:511] > 0)) == 256
    assert int(np.sum(seq[:511] < 0)) == 255
    assert set(np.unique(seq)) == {-0.5, 0.5}
    again = Prbs(PrbsConfig(amplitude=0.5, seed=37)).generate(511)
    np.testing.assert_array_equal(seq[:511], again)
    prbs.reset()
    np.testing.assert_array_equal(prbs.generate(511), again)
    other = Prbs(PrbsConfig(amplitude=0.5, seed=38)).generate(511)
    assert not np.array_equal(other, again)


def test_prbs_clock_period_and_validation() -> None:
    prbs = Prbs(PrbsConfig(amplitude=1.0, clock_period_samples=3, offset=50.0))
    seq = prbs.generate(3 * 511)
    assert prbs.period_samples == 1533
    np.testing.assert_array_equal(seq[0::3], seq[1::3])
    np.testing.assert_array_equal(seq[0::3], seq[2::3])
    assert set(np.unique(seq)) == {49.0, 51.0}
    for field_name, value in (('seed', 0), ('seed', 512), ('clock_period_samples', 0)):
        with pytest.raises(ValueError, match=field_name):
            PrbsConfig(**{field_name: value})
    with pytest.raises(ValueError, match='amplitude'):
        PrbsConfig(amplitude=math.nan)


def test_plant_sim_does_not_import_rclpy() -> None:
    import subprocess
    import sys

    code = 'import sys, plant_sim; print("rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == 'False'

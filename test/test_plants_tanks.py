"""Interacting tanks (thesis 7.4, Tables 7.4 and 7.5) as a physical two-tank model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_sim import (
    STANDARD_DISTURBANCE_RESISTANCE,
    InteractingTanks,
    InteractingTanksConfig,
    make_plant,
)

# Table 7.5: level range -> (operating level, K_p cm/%, dominant tau s, test step %).
TABLE_7_5 = {
    '12-18 cm': (15.0, -5.0, 200.0, 0.1),
    '9-12 cm': (10.5, -0.5, 40.0, 0.5),
    '6-9 cm': (7.5, -0.15, 15.0, 1.0),
}


def _valve_for_level(level_cm: float) -> float:
    """Invert the steady map of the default valve characteristic."""
    knots = InteractingTanksConfig().valve_map
    us = [u for u, _ in knots]
    hs = [h for _, h in knots]
    return float(np.interp(-level_cm, [-h for h in hs], us))


def test_table_7_4_nominal_point() -> None:
    plant = make_plant('tanks')
    sample = plant.reset()
    assert plant.sample_time_s == 8.0
    assert sample.u_applied == 52.0
    # Calibrated point: 18 cm at 52 % (round-off only).
    assert sample.y == pytest.approx(18.0, abs=1e-9)
    for _ in range(100):
        sample = plant.step(52.0)
    assert sample.y == pytest.approx(18.0, abs=1e-6)  # the steady state is an equilibrium


@pytest.mark.parametrize('level_range', sorted(TABLE_7_5))
@pytest.mark.parametrize('direction', [1.0, -1.0])
def test_table_7_5_local_gain_and_time_constant(level_range: str, direction: float) -> None:
    level, gain_table, tau_table, du = TABLE_7_5[level_range]
    u0 = _valve_for_level(level)
    ts = 0.5  # fine sampling to time the 63 % point; the model is sample-time independent
    plant = InteractingTanks(InteractingTanksConfig(sample_time_s=ts, valve_initial_pct=u0))
    y0 = plant.reset().y
    assert y0 == pytest.approx(level, abs=1e-9)
    ys = np.array([plant.step(u0 + direction * du).y for _ in range(int(2000 / ts))])
    gain = (ys[-1] - y0) / (direction * du)
    t63 = (int(np.argmax(np.abs(ys - y0) >= 0.632 * abs(ys[-1] - y0))) + 1) * ts
    # Table 7.5 values are approximate readings of plots; the brief asks for 30 %. The gains come
    # out to the small-step linearisation (2 %); the time constants at -19 % .. +22 %.
    assert gain == pytest.approx(gain_table, rel=0.02)
    assert gain < 0.0  # air-to-close valve: negative process gain
    assert abs(t63 - tau_table) / tau_table < 0.30


def test_dead_time_under_two_seconds() -> None:
    ts = 0.25
    plant = InteractingTanks(InteractingTanksConfig(sample_time_s=ts))
    y0 = plant.reset().y
    ys = [plant.step(54.0).y for _ in range(8)]
    # No transport delay: the level starts falling in the first 0.25 s sample.
    assert ys[0] < y0 - 1e-4
    assert ys[7] < ys[0]


def test_resistance_increase_raises_level_at_once() -> None:
    plant = make_plant('tanks')
    assert isinstance(plant, InteractingTanks)
    plant.reset()
    plant.inter_tank_resistance = STANDARD_DISTURBANCE_RESISTANCE
    sample = plant.step(52.0)
    assert sample.y > 18.0 + 0.05  # open loop: the level moves in the very first sample
    for _ in range(400):
        sample = plant.step(52.0)
    h1, _ = plant.steady_state(52.0)
    assert sample.y == pytest.approx(h1, abs=1e-3)
    assert h1 > 20.0
    assert sample.signals['inter_tank_resistance'] == STANDARD_DISTURBANCE_RESISTANCE


def test_open_loop_sequence_of_figure_7_17() -> None:
    plant = make_plant('tanks')
    plant.reset()
    levels = []
    for u in (52.0, 54.0, 60.0, 75.0, 60.0):
        for _ in range(75):  # 600 s each
            sample = plant.step(u)
        levels.append(sample.y)
    # Thesis 7.4.1: falling level with rising signal; the digest's inferred static map
    # puts 75 % near 6-7 cm. Monotone and within 0.2 cm of the calibrated map.
    assert levels[0] > levels[1] > levels[2] > levels[3]
    assert levels[3] == pytest.approx(6.0 + (79.2 - 75.0) * 0.15, abs=0.2)
    assert levels[4] == pytest.approx(levels[2], abs=0.05)


def test_noise_reproducible_and_input_validation() -> None:
    a = make_plant('tanks', noise_std_cm=0.1, seed=4)
    b = make_plant('tanks', noise_std_cm=0.1, seed=4)
    ya = [a.step(53.0).y for _ in range(30)]
    assert ya == [b.step(53.0).y for _ in range(30)]
    a.reset()
    assert ya == [a.step(53.0).y for _ in range(30)]
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match=r'u: .*(nan|inf)'):
            a.step(bad)
    plant = InteractingTanks()
    with pytest.raises(ValueError, match=r'inter_tank_resistance: .*nan'):
        plant.inter_tank_resistance = math.nan
    with pytest.raises(ValueError, match=r'inter_tank_resistance: .*-1'):
        plant.inter_tank_resistance = -1.0
    with pytest.raises(ValueError, match=r'pump_speed_pct: .*120'):
        plant.pump_speed_pct = 120.0
    with pytest.raises(ValueError, match='valve_map'):
        InteractingTanksConfig(valve_map=((50.0, 10.0), (60.0, 20.0)))
    with pytest.raises(ValueError, match=r'sample_time_s: must be > 0, got 0'):
        dataclasses.replace(InteractingTanksConfig(), sample_time_s=0.0)
    with pytest.raises(ValueError, match=r'tanks.*bogus'):
        make_plant('tanks', bogus=1)


def test_valve_limits_and_state() -> None:
    plant = InteractingTanks()
    plant.reset()
    sample = plant.step(130.0)
    assert sample.u_applied == 100.0
    assert sample.signals['inlet_flow_cm3_s'] == 0.0  # air-to-close: 100 % shuts the valve
    assert plant.state.valve_pct == 100.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        plant.state.level1_cm = 1.0  # type: ignore[misc]

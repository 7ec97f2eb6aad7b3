"""Stirred tank heater (thesis 7.1, Tables 7.1 and 7.2; digest 3.1 [RECON] surrogate)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import curve_fit

from gpc_ros.estimation.batch import batch_least_squares, identify
from gpc_ros.estimation.config import EstimatorConfig
from plant_sim import StirredTankConfig, StirredTankHeater, make_plant
from plant_sim.linear import Prbs, PrbsConfig

QUIET = {'noise_std_deflector_on_degC': 0.0, 'noise_std_deflector_off_degC': 0.0}
C_E_BANDPASS = tuple(np.convolve([1.0, -0.8], [1.0, -0.8]))  # (1 - 0.8q^-1)^2


def _quiet(**settings: object) -> StirredTankHeater:
    return StirredTankHeater(StirredTankConfig(**{**QUIET, **settings}))  # type: ignore[arg-type]


def _first_order_fit(y: np.ndarray, ts: float, delay_s: float) -> tuple[float, float, float]:
    """Fit ``K (1 - exp(-(t - delay)/tau))`` (delay known); return K, tau, rms residual."""
    t = ts * np.arange(1, y.size + 1)

    def model(t: np.ndarray, gain: float, tau: float) -> np.ndarray:
        return np.asarray(gain * (1.0 - np.exp(-np.clip(t - delay_s, 0.0, None) / tau)))

    (gain, tau), _ = curve_fit(model, t, y, p0=[y[-1], 40.0])
    rms = float(np.sqrt(np.mean((model(t, gain, tau) - y) ** 2)))
    return float(gain), float(tau), rms


def test_table_7_1_nominal_steady_state() -> None:
    plant = _quiet()
    sample = plant.reset()
    assert sample.y == pytest.approx(35.0, abs=1e-9)
    assert sample.u_applied == 50.0
    assert sample.signals['level_cm'] == pytest.approx(24.0)
    assert sample.signals['inlet_flow_cm3_s'] == 53.0
    assert sample.signals['inlet_temperature_degC'] == 5.0
    for _ in range(50):
        sample = plant.step(50.0)
    assert sample.y == pytest.approx(35.0, abs=1e-9)
    assert plant.sample_time_s == 8.0


def test_valve_step_first_order_gain_and_tau_with_deflector() -> None:
    plant = _quiet()
    plant.reset()
    y = np.array([plant.step(57.0).y for _ in range(100)]) - 35.0
    gain, tau, rms = _first_order_fit(y, 8.0, 212.0 / 53.0)
    # The model is calibrated to K_p = 0.85 and tau = 48 s and is exactly first order with the
    # deflector: the fit recovers them to the fit's numerical precision (1e-4 relative).
    assert gain / 7.0 == pytest.approx(0.85, rel=1e-4)
    assert tau == pytest.approx(48.0, rel=1e-4)
    assert rms < 1e-6


def test_disturbance_gain_of_the_flow_step() -> None:
    plant = _quiet()
    plant.reset()
    plant.inlet_flow_cm3_s = 66.0
    for _ in range(200):
        sample = plant.step(50.0)
    k_d = (sample.y - 35.0) / 13.0
    # The energy balance gives K_d = -(T - T_in)/(F + 13) = -30/66 = -0.4545 for the
    # 53 -> 66 cm3/s step (secant); the tangent at 53 cm3/s is -30/53 = -0.566. The thesis
    # measured -0.50 (L3136); the secant is 9 % low. Model precision: 1e-6.
    assert k_d == pytest.approx(-30.0 / 66.0, abs=1e-6)
    assert abs(k_d - -0.50) / 0.50 < 0.10
    # Proportional level regulator: level rises by (66 - 53)/13 = 1 cm; tau = V/F.
    assert sample.signals['level_cm'] == pytest.approx(25.0, abs=1e-6)
    plant.reset()
    plant.inlet_flow_cm3_s = 66.0
    for _ in range(200):
        plant.step(50.0)
    y = np.array([plant.step(57.0).y for _ in range(100)]) - sample.y
    _, tau66, _ = _first_order_fit(y, 8.0, 212.0 / 66.0)
    assert tau66 == pytest.approx(48.0 * 53.0 * 25.0 / 24.0 / 66.0, rel=1e-3)


@pytest.mark.parametrize(
    ('thermocouple', 'flow', 'delay_table_s'),
    [(1, 53.0, 4.0), (1, 66.0, 3.0), (2, 53.0, 40.0), (2, 66.0, 31.0)],
)
def test_table_7_2_dead_times(thermocouple: int, flow: float, delay_table_s: float) -> None:
    ts = 0.125
    plant = _quiet(sample_time_s=ts, thermocouple=thermocouple, inlet_flow_cm3_s=flow)
    y0 = plant.reset().y
    ys = np.array([plant.step(60.0).y for _ in range(int(80 / ts))])
    first = int(np.argmax(np.abs(ys - y0) > 1e-9))
    measured_s = (first + 1) * ts  # reading at the end of the step index `first`
    # Table 7.2 is given to whole seconds; t_d = 212/F or 2120/F (digest 3.1) is within 1 s.
    assert abs(measured_s - delay_table_s) <= 1.0
    pipe_volume_cm3 = (
        plant.config.tc1_pipe_volume_cm3 if thermocouple == 1 else plant.config.tc2_pipe_volume_cm3
    )
    assert measured_s == pytest.approx(pipe_volume_cm3 / flow, abs=ts)


def test_fractional_delay_is_resolved_below_one_sample() -> None:
    plant = _quiet(thermocouple=2)  # 2080 cm3: 39.2 s = 4.9 samples
    plant.reset()
    late = _quiet(thermocouple=2, inlet_flow_cm3_s=66.0)  # 31.5 s: 3.94 samples
    late.reset()
    y53 = [plant.step(60.0).y for _ in range(7)]
    y66 = [late.step(60.0).y for _ in range(7)]
    assert y53[3] == pytest.approx(35.0, abs=1e-12)  # t = 32 s: not yet
    # t = 40 s: only the last 40 - 39.25 = 0.75 s of the response shows; the sub-step buffer is
    # interpolated linearly over 1 s, so 2e-3 degC covers the curvature of the exponential.
    expected = 8.5 * (1.0 - math.exp(-(40.0 - 2080.0 / 53.0) / 48.0))
    assert y53[4] - 35.0 == pytest.approx(expected, abs=2e-3)
    assert y66[2] == pytest.approx(y66[0], abs=1e-12)  # t = 24 s
    assert y66[3] > y66[0] + 1e-6  # t = 32 s > 31.5 s


def test_flow_change_mid_delay_is_plug_flow() -> None:
    ts = 0.25
    plant = _quiet(sample_time_s=ts, thermocouple=2)
    plant.reset()
    plant.step(60.0)  # the front of warmer water enters the pipe
    plant.inlet_flow_cm3_s = 26.5  # halve the flow: the remaining transit slows down
    ys = np.array([plant.step(60.0).y for _ in range(int(120 / ts))])
    first_s = (int(np.argmax(ys > 35.0 + 1e-9)) + 2) * ts
    # 2080 cm3 at 53 would take 39.2 s; with the (level-regulated) outlet flow falling towards
    # 26.5 cm3/s the front arrives much later, between 39.2 s and 2080/26.5 = 78.5 s.
    assert 50.0 < first_s < 78.5


def test_no_deflector_is_not_first_order_and_noisier() -> None:
    responses = {}
    finals = {}
    first = {}
    for deflector in (True, False):
        plant = _quiet(deflector=deflector)
        plant.reset()
        first[deflector] = plant.step(55.0).y - 35.0
        plant.reset()
        y = np.array([plant.step(57.0).y for _ in range(100)]) - 35.0
        responses[deflector] = _first_order_fit(y, 8.0, 4.0)
        finals[deflector] = float(y[-1])
    # Same steady state either way (the mixing model preserves the energy balance).
    assert finals[False] == pytest.approx(finals[True], rel=1e-6)
    # With the deflector the fit is exact (rms < 1e-6 degC); without it the best first-order
    # fit misses by > 0.05 degC rms on a 6 degC step (measured 0.053; about the thesis's
    # 0.08 degC noise, so visible in Fig 7.2 only as a shape).
    assert responses[True][2] < 1e-6
    assert responses[False][2] > 0.05
    # The 3.9 s outlet zone is the fast unmodelled part: after one sample a 5 % step shows
    # 0.134 degC against 0.340 (4 s of the 48 s exponential); under half is the mark of a
    # lag, not of noise (the run is noise-free).
    assert first[True] == pytest.approx(5 * 0.85 * (1 - math.exp(-4.0 / 48.0)), rel=1e-4)
    assert first[False] < 0.5 * first[True]


def _prbs_record(deflector: bool, *, seed: int, quiet: bool) -> tuple[np.ndarray, np.ndarray]:
    """PRBS +-5 % about 50 %, clock 8 samples (64 s), 1022 samples; ``u[t]`` held over t."""
    plant = (
        _quiet(deflector=deflector, seed=seed)
        if quiet
        else StirredTankHeater(StirredTankConfig(deflector=deflector, seed=seed))
    )
    y0 = plant.reset().y
    u = Prbs(PrbsConfig(amplitude=5.0, clock_period_samples=8, offset=50.0)).generate(1022)
    y = np.array([y0] + [plant.step(float(v)).y for v in u[:-1]])
    return u, y


def test_no_deflector_low_frequency_model_stays_first_order() -> None:
    """Fig 8.4: the band-pass first-order model of the unmixed tank is close to the mixed one."""
    config = EstimatorConfig(na=1, nb=0, C_e=C_E_BANDPASS)
    u, y_on = _prbs_record(True, seed=0, quiet=True)
    a1_on, b0_on = batch_least_squares(u, y_on, config).theta
    # The exact first-order plant: the 4 s T/C dead time (half a sample, which nb = 0 cannot
    # hold) already moves the fit from the delay-free -0.846, 0.131 to -0.880, 0.120.
    assert a1_on == pytest.approx(-0.880, abs=0.005)
    assert b0_on == pytest.approx(0.120, abs=0.005)
    for seed in (1, 2, 3):
        u, y = _prbs_record(False, seed=seed, quiet=False)
        a1, b0 = batch_least_squares(u, y, config).theta
        # Measured -0.892 .. -0.900 and 0.116 .. 0.119 (noise-free -0.903, 0.116): the mixing
        # lag moves a1 by -0.02 and b0 by -0.004; 0.03 and 0.01 leave room for the noise
        # (spread 0.008 and 0.003 over these seeds) and rule out the earlier surrogate
        # (a1 -1.1 .. -1.9, b0 near 0).
        assert a1 == pytest.approx(a1_on, abs=0.03)
        assert b0 == pytest.approx(b0_on, abs=0.01)
        # The thesis's estimator (constant trace 0.2) on the same record hovers where the
        # self-tuner on the real tank did (-0.85, 0.14, Fig 8.4): medians over the second PRBS
        # period measured -0.866 .. -0.881 and 0.137 .. 0.144. The band is the brief one:
        # a1 -0.80 .. -0.90, b0 0.10 .. 0.18.
        theta = identify(u, y, EstimatorConfig(na=1, nb=0, C_e=C_E_BANDPASS, trace=0.2)).theta
        a1_med, b0_med = np.median(theta[511:], axis=0)
        assert -0.90 < a1_med < -0.80
        assert 0.10 < b0_med < 0.18


@pytest.mark.parametrize(('deflector', 'sigma'), [(True, 0.08), (False, 0.6)])
def test_measurement_noise(deflector: bool, sigma: float) -> None:
    plant = make_plant('stirred_tank', deflector=deflector, seed=5)
    plant.reset()
    ys = np.array([plant.step(50.0).y for _ in range(5000)])
    # 5000 samples: std-of-std = sigma/sqrt(10000) = 1 % (the mixing part's lag-1 correlation
    # of 0.13 adds under 2 % to that); 5 % is 5 standard errors.
    assert np.std(ys) == pytest.approx(sigma, rel=0.05)
    # Mean within 5 standard errors of white noise (4.4 with the AR(1) factor
    # sqrt((1 + 0.13)/(1 - 0.13)) = 1.14).
    assert np.mean(ys) == pytest.approx(35.0, abs=5 * sigma / math.sqrt(5000))


def test_deflector_on_noise_is_the_plain_white_sequence() -> None:
    plant = make_plant('stirred_tank', seed=7)
    noise = [plant.reset().signals['noise_degC']]
    noise += [plant.step(50.0).signals['noise_degC'] for _ in range(99)]
    expected = 0.08 * np.random.default_rng(7).standard_normal(100)
    np.testing.assert_allclose(noise, expected, rtol=0.0, atol=1e-15)


def _mixing_noise(n: int, **settings: object) -> np.ndarray:
    plant = make_plant('stirred_tank', deflector=False, seed=9, **settings)
    plant.reset()
    return np.array([plant.step(50.0).signals['noise_degC'] for _ in range(n)])


def test_mixing_noise_is_coloured_and_scales_with_the_temperature_rise() -> None:
    sigma_mix = math.sqrt(0.6**2 - 0.08**2)  # 0.595 at T - T_in = 30 degC
    share = sigma_mix**2 / 0.6**2  # 0.982 of the variance is the mixing fluctuation
    # Lag-1 correlation share * exp(-T_s / 4 s): 0.765 at T_s = 1 s, 0.133 at 8 s. With n
    # samples its standard error is about (1 - r^2)/sqrt(n): 0.003 (20000) and 0.014 (5000);
    # the tolerances are about 5 of them.
    for sample_time_s, n, tol in ((1.0, 20000, 0.02), (8.0, 5000, 0.07)):
        e = _mixing_noise(n, sample_time_s=sample_time_s)
        r1 = float(np.corrcoef(e[:-1], e[1:])[0, 1])
        assert r1 == pytest.approx(share * math.exp(-sample_time_s / 4.0), abs=tol)
    # At 66 cm3/s the steady rise is 1590/66 = 24.1 degC, so the mixing sigma is 0.595 *
    # 24.1/30 = 0.478 and the total 0.484 (std-of-std 1 %, tolerance 5 %).
    e66 = _mixing_noise(5000, inlet_flow_cm3_s=66.0)
    heat = 53.0 * 30.0  # q(50 %): the calibration point, degC cm3/s
    expected = math.hypot(sigma_mix * heat / 66.0 / 30.0, 0.08)
    assert np.std(e66) == pytest.approx(expected, rel=0.05)


def test_reproducible_noise() -> None:
    a = make_plant('stirred_tank', seed=11)
    b = make_plant('stirred_tank', seed=11)
    ya = [a.step(55.0).y for _ in range(50)]
    yb = [b.step(55.0).y for _ in range(50)]
    assert ya == yb
    a.reset()
    assert [a.step(55.0).y for _ in range(50)] == ya


def test_thermocouple_span_clipping_and_valve_limits() -> None:
    plant = _quiet()
    plant.reset()
    for _ in range(200):
        sample = plant.step(0.0)
    assert sample.y == 22.0
    assert sample.signals['temperature_true_degC'] < 22.0
    for _ in range(200):
        sample = plant.step(150.0)
    assert sample.u_applied == 100.0
    assert sample.y == 54.0
    assert sample.signals['temperature_true_degC'] > 54.0


def test_switches_while_running() -> None:
    plant = _quiet()
    plant.reset()
    for _ in range(5):
        plant.step(50.0)
    plant.thermocouple = 2
    assert plant.step(50.0).signals['transport_delay_s'] == pytest.approx(2080.0 / 53.0)
    plant.deflector = False
    sample = plant.step(50.0)
    assert sample.signals['deflector'] == 0.0
    assert sample.y == pytest.approx(35.0, abs=1e-9)  # switching keeps the steady state
    plant.deflector = True
    plant.inlet_temperature_degC = 10.0
    for _ in range(200):
        sample = plant.step(50.0)
    assert sample.y == pytest.approx(40.0, abs=1e-6)
    assert plant.state.inlet_temperature_degC == 10.0


@pytest.mark.parametrize(
    ('setting', 'value'),
    [
        ('inlet_flow_cm3_s', -1.0),
        ('inlet_flow_cm3_s', math.nan),
        ('inlet_temperature_degC', math.inf),
        ('deflector', 1),
        ('thermocouple', 3),
    ],
)
def test_bad_settings_name_the_setting_and_value(setting: str, value: object) -> None:
    plant = StirredTankHeater()
    with pytest.raises(ValueError, match=rf'{setting}: .*{value!r}'):
        setattr(plant, setting, value)
    with pytest.raises(ValueError, match=rf'{setting}: .*{value!r}'):
        StirredTankConfig(**{setting: value})  # type: ignore[arg-type]


def test_config_validation_and_replace() -> None:
    config = StirredTankConfig()
    with pytest.raises(ValueError, match=r'sample_time_s: must be > 0, got -8'):
        dataclasses.replace(config, sample_time_s=-8.0)
    with pytest.raises(ValueError, match='valve_initial_pct'):
        StirredTankConfig(valve_initial_pct=120.0)
    with pytest.raises(ValueError, match=r'stirred_tank.*bogus'):
        make_plant('stirred_tank', bogus=1)
    # A heat loss keeps the calibration point: 35 degC at 50 %, K_p 0.85, tau 48 s.
    lossy = _quiet(heat_loss_cm3_s=7.0)
    assert lossy.reset().y == pytest.approx(35.0, abs=1e-9)
    y = np.array([lossy.step(57.0).y for _ in range(100)]) - 35.0
    gain, tau, _ = _first_order_fit(y, 8.0, 4.0)
    assert gain / 7.0 == pytest.approx(0.85, rel=1e-4)
    assert tau == pytest.approx(48.0, rel=1e-4)

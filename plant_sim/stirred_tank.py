"""The stirred tank heater (STH) of thesis 7.1 as a first-principles model.

Thesis 7.1 [L3114-3149] gives no model, only the numbers it must reproduce (digest 3.1):
35 degC at 50 % steam valve, 53 cm3/s and 5 degC inlet (Table 7.1); with the inlet deflector a
first-order response with tau = 48 s, K_p = 0.85 degC/%, K_d = -0.50 degC/(cm3/s), noise
sigma 0.08 degC; without it a response that is no longer first order and sigma 0.6 degC;
dead times 4/3 s (T/C 1) and 40/31 s (T/C 2) at 53/66 cm3/s (Table 7.2); T/C range 22-54 degC.

Reconstruction [RECON] (all of it is ours, calibrated to those numbers)
-----------------------------------------------------------------------
Energy balance of the tank contents (volume ``V = area * level``), heat input ``q(u)`` in
degC cm3/s (power divided by rho c_p), optional loss ``h (T - T_amb)`` to the surroundings::

    V dT/dt = F_in (T_in - T) + q(u) - h (T - T_amb)                  (well mixed, deflector on)
    q(u)    = max(0, q0 + q1 u)                                        (linear steam valve)

``q1 = K_p (F + h)``, ``q0`` from 35 degC at 50 %, ``V_nom = tau (F + h)``. The steady state
gives ``K_d = dT/dF = -(T - T_in)/(F + h)``: with ``h = 0`` the tangent at 53 cm3/s is -0.566
and the secant over the 53 -> 66 cm3/s step ("the disturbance used throughout") is -0.455;
the thesis's -0.50 lies between the two. A heat loss moves both the same way (tangent to -0.50
needs ``h = 7`` cm3/s, i.e. 29 W/K, far more than a 2.5 L glass tank loses, and then the secant
becomes -0.41), so the default is ``h = 0``.

Level: a proportional regulator on the outlet flow, ``F_out = F_nom + k_L (L - L_nom)``, so the
level (and ``V``) rises by ``(F_in - F_nom)/k_L`` under a flow increase; default ``k_L`` gives
+1 cm at 66 cm3/s and a level lag ``area/k_L`` of about 8 s.

Deflector off (inlet jet plunging next to the outlet, thesis L3130): a two-zone mixing model.
A fraction ``bypass_fraction`` of the inlet short-circuits into an outlet zone of volume
``outlet_zone_fraction * V``; the rest enters the heated main zone, which feeds the outlet zone
and exchanges ``recirculation_ratio * F_in`` with it. The steady state is unchanged (same
K_p and 35 degC) but the responses are second order (steam) and two-speed (flow)::

    V1 dT1/dt = (1-b) F (T_in - T1) + R (T2 - T1) + q - h (T1 - T_amb)
    V2 dT2/dt = b F (T_in - T2) + ((1-b) F + R) (T1 - T2)          (T2 leaves the tank)

The defaults (b = 0.05, V2 = 0.10 V = 254 cm3, R = 0.2 F) give modes of 46.0 s and 3.9 s at
53 cm3/s: the low-frequency response stays that of the well-mixed tank (least squares with the
band-pass C_e on a 64 s PRBS at T_s = 8 s: a1 = -0.90, b0 = 0.12 against -0.88, 0.12 with the
deflector; the thesis's recursive estimator on the same record: about -0.88, 0.14; the real
tank's self-tuner: -0.85, 0.14, Fig 8.4), while the 3.9 s outlet zone is the fast unmodelled
part: a 5 % valve step shows 0.13 degC after one sample instead of 0.34, and the best
first-order fit to a 7 % step misses by 0.053 degC rms. That weak one-sample response is what
makes C_e = C_c = 1 fail in closed loop (Figs 7.6, 8.3): a b0 estimate driven negative by the
noise is not corrected before the valve saturates, after which the regressor carries no input.
With the fast mode removed (a 0.3 degC first-sample response) the unfiltered loops recover in
most noise sequences, which the thesis's plant did not. An outlet zone of 25 % with a 35 %
short-circuit (an earlier default) made the first sample 0.05 degC and the band-pass estimates
a1 = -1.1 .. -1.9, unlike the thesis.

Noise: ``noise_std_deflector_on_degC`` is white thermocouple noise, present in both
configurations (one draw per sample, so with the deflector the sequence is plain white). Without
the deflector the mixing fluctuation is added: parcels of cold inlet water reaching the outlet
make a dip proportional to the outlet-inlet temperature difference, with a first-order
(Ornstein-Uhlenbeck) time course of ``mixing_noise_time_constant_s`` (default 4 s, the outlet
zone's residence time), sampled exactly as an AR(1) with ``rho = exp(-T_s/tau_mix)`` (0.14 at
8 s). Its sigma is ``sqrt(sigma_off^2 - sigma_on^2)`` at the calibration point (T - T_in =
30 degC), so the total there is ``noise_std_deflector_off_degC`` = 0.6 degC; it scales with
``T - T_in`` elsewhere (0.48 degC at 66 cm3/s, 50 %).

Outlet pipe: plug flow. The thermocouple sees the water that left the tank when the outlet
volume passed was ``pipe_volume`` less than now, so ``t_d = pipe_volume/F`` and a flow change
mid-delay acts physically. 212 cm3 gives 4.0/3.2 s (Table 7.2: 4/3 s). For T/C 2 the digest's
2120 cm3 gives 40.0/32.1 s against 40/31 s (1.1 s off at 66 cm3/s); no single volume fits both
(40 * 53 = 2120, 31 * 66 = 2046), so the default is 2080 cm3: 39.2/31.5 s, both within the 1 s
rounding of the table. The outlet temperature is stored at every integration sub-step and
interpolated, so fractional delays are resolved below one sample.

Integration: classical RK4 with the input held over the sample (ZOH), sub-steps of at most
``max_substep_s`` (default 1 s, 8 per sample; the fastest mode is the outlet zone's, 3.9 s at
53 cm3/s and 3.3 s at 66, where one RK4 sub-step errs by ~(h/tau)^5/120 < 1e-4 of it).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from gpc_ros.core.contracts import PlantSample
from plant_sim._validate import finite, flag, in_range, integer, non_negative, positive

__all__ = ['RHO_CP_J_PER_CM3_K', 'StirredTankConfig', 'StirredTankHeater', 'StirredTankState']

RHO_CP_J_PER_CM3_K: Final[float] = 4.18
"""Volumetric heat capacity of water, J/(cm3 K)."""

_MAX_FLOW_CM3_S: Final[float] = 500.0


@dataclass(frozen=True, slots=True)
class StirredTankConfig:
    """Settings of :class:`StirredTankHeater` (units in the names; Table 7.1 defaults).

    Parameters
    ----------
    sample_time_s
        Sample time (8 s in every STH run, thesis L3147).
    inlet_flow_cm3_s, inlet_temperature_degC, deflector, thermocouple
        Initial operating conditions; all four are switchable while running.
    valve_initial_pct
        Steam valve opening of the initial steady state.
    noise_std_deflector_on_degC, noise_std_deflector_off_degC
        Measurement noise sigma with and without the inlet deflector (0.08 and 0.6 degC).
    seed
        Seed of the noise generator (``reset()`` restarts the sequence).
    nominal_flow_cm3_s, nominal_valve_pct, nominal_temperature_degC, nominal_inlet_temperature_degC
        The calibration point of Table 7.1 (53 cm3/s, 50 %, 35 degC, 5 degC).
    gain_degC_per_pct, time_constant_s
        K_p and tau at the calibration point (0.85 degC/%, 48 s, thesis L3136).
    heat_loss_cm3_s, ambient_temperature_degC
        Heat-loss conductance over rho c_p and the room temperature (default no loss).
    nominal_level_cm, level_regulator_gain_cm3_s_per_cm
        Level at the calibration point (24 cm) and proportional level-regulator gain.
    tc1_pipe_volume_cm3, tc2_pipe_volume_cm3
        Outlet-pipe volume up to thermocouple 1 and 2 (212 and 2080 cm3).
    bypass_fraction, outlet_zone_fraction, recirculation_ratio
        The deflector-off mixing model [RECON]: inlet share short-circuiting into the outlet
        zone (0.05), its share of the volume (0.10) and its exchange with the main zone over
        ``F_in`` (0.2).
    mixing_noise_time_constant_s
        Time constant of the deflector-off mixing fluctuation (4 s) [RECON].
    measurement_min_degC, measurement_max_degC
        Thermocouple span; readings are clipped to it (22-54 degC).
    valve_min_pct, valve_max_pct
        Steam valve limits (0-100 %).
    max_substep_s
        Largest RK4 sub-step.
    """

    sample_time_s: float = 8.0
    inlet_flow_cm3_s: float = 53.0
    inlet_temperature_degC: float = 5.0
    deflector: bool = True
    thermocouple: int = 1
    valve_initial_pct: float = 50.0
    noise_std_deflector_on_degC: float = 0.08
    noise_std_deflector_off_degC: float = 0.6
    seed: int = 0
    nominal_flow_cm3_s: float = 53.0
    nominal_valve_pct: float = 50.0
    nominal_temperature_degC: float = 35.0
    nominal_inlet_temperature_degC: float = 5.0
    gain_degC_per_pct: float = 0.85
    time_constant_s: float = 48.0
    heat_loss_cm3_s: float = 0.0
    ambient_temperature_degC: float = 20.0
    nominal_level_cm: float = 24.0
    level_regulator_gain_cm3_s_per_cm: float = 13.0
    tc1_pipe_volume_cm3: float = 212.0
    tc2_pipe_volume_cm3: float = 2080.0
    bypass_fraction: float = 0.05
    outlet_zone_fraction: float = 0.1
    recirculation_ratio: float = 0.2
    mixing_noise_time_constant_s: float = 4.0
    measurement_min_degC: float = 22.0
    measurement_max_degC: float = 54.0
    valve_min_pct: float = 0.0
    valve_max_pct: float = 100.0
    max_substep_s: float = 1.0

    def __post_init__(self) -> None:
        positive('sample_time_s', self.sample_time_s)
        in_range('inlet_flow_cm3_s', self.inlet_flow_cm3_s, 1e-3, _MAX_FLOW_CM3_S)
        in_range('inlet_temperature_degC', self.inlet_temperature_degC, 0.0, 100.0)
        flag('deflector', self.deflector)
        _thermocouple(self.thermocouple)
        non_negative('noise_std_deflector_on_degC', self.noise_std_deflector_on_degC)
        non_negative('noise_std_deflector_off_degC', self.noise_std_deflector_off_degC)
        integer('seed', self.seed, minimum=0)
        positive('nominal_flow_cm3_s', self.nominal_flow_cm3_s)
        finite('nominal_valve_pct', self.nominal_valve_pct)
        finite('nominal_temperature_degC', self.nominal_temperature_degC)
        t_in_nom = finite('nominal_inlet_temperature_degC', self.nominal_inlet_temperature_degC)
        if not self.nominal_temperature_degC > t_in_nom:
            msg = (
                'nominal_temperature_degC: must be > nominal_inlet_temperature_degC, got '
                f'{self.nominal_temperature_degC!r}, {t_in_nom!r}'
            )
            raise ValueError(msg)
        positive('gain_degC_per_pct', self.gain_degC_per_pct)
        positive('time_constant_s', self.time_constant_s)
        non_negative('heat_loss_cm3_s', self.heat_loss_cm3_s)
        finite('ambient_temperature_degC', self.ambient_temperature_degC)
        positive('nominal_level_cm', self.nominal_level_cm)
        positive('level_regulator_gain_cm3_s_per_cm', self.level_regulator_gain_cm3_s_per_cm)
        positive('tc1_pipe_volume_cm3', self.tc1_pipe_volume_cm3)
        positive('tc2_pipe_volume_cm3', self.tc2_pipe_volume_cm3)
        in_range('bypass_fraction', self.bypass_fraction, 0.0, 0.95)
        in_range('outlet_zone_fraction', self.outlet_zone_fraction, 0.01, 0.9)
        non_negative('recirculation_ratio', self.recirculation_ratio)
        positive('mixing_noise_time_constant_s', self.mixing_noise_time_constant_s)
        low = finite('measurement_min_degC', self.measurement_min_degC)
        high = finite('measurement_max_degC', self.measurement_max_degC)
        if not low < high:
            msg = f'measurement_min_degC: must be < measurement_max_degC, got {low!r}, {high!r}'
            raise ValueError(msg)
        vmin = finite('valve_min_pct', self.valve_min_pct)
        vmax = finite('valve_max_pct', self.valve_max_pct)
        if not vmin < vmax:
            msg = f'valve_min_pct: must be < valve_max_pct, got {vmin!r}, {vmax!r}'
            raise ValueError(msg)
        in_range('valve_initial_pct', self.valve_initial_pct, vmin, vmax)
        positive('max_substep_s', self.max_substep_s)


def _thermocouple(value: object) -> int:
    if isinstance(value, bool) or value not in (1, 2):
        msg = f'thermocouple: must be 1 or 2, got {value!r}'
        raise ValueError(msg)
    return int(value)  # type: ignore[call-overload, unused-ignore]


@dataclass(frozen=True, slots=True)
class StirredTankState:
    """Read-only snapshot: tank zones, level, outlet flow and the current settings."""

    time_s: float
    level_cm: float
    main_zone_temperature_degC: float
    outlet_temperature_degC: float
    outlet_flow_cm3_s: float
    inlet_flow_cm3_s: float
    inlet_temperature_degC: float
    deflector: bool
    thermocouple: int
    valve_pct: float


class StirredTankHeater:
    """Stirred tank heater following :class:`gpc_ros.core.contracts.Plant`; ``u`` is the valve (%).

    ``y`` is the thermocouple reading (degC, noise included, clipped to the T/C span).
    Signals: ``temperature_true_degC`` (at the T/C, noise-free, unclipped),
    ``tank_outlet_temperature_degC``, ``main_zone_temperature_degC``, ``level_cm``,
    ``volume_cm3``, ``inlet_flow_cm3_s``, ``outlet_flow_cm3_s``, ``inlet_temperature_degC``,
    ``transport_delay_s``, ``steam_heat_W``, ``noise_degC``, ``deflector`` (1/0),
    ``thermocouple`` (1/2), ``u_requested``.
    """

    def __init__(self, config: StirredTankConfig | None = None) -> None:
        cfg = config if config is not None else StirredTankConfig()
        if not isinstance(cfg, StirredTankConfig):
            msg = f'config: must be a StirredTankConfig, got {cfg!r}'
            raise ValueError(msg)
        self._cfg = cfg
        f_nom = cfg.nominal_flow_cm3_s
        h = cfg.heat_loss_cm3_s
        # Calibration (digest 3.1): tau = V/(F + h), K_p = q1/(F + h), T(50 %) = 35 degC.
        self._volume_nom = cfg.time_constant_s * (f_nom + h)
        self._area = self._volume_nom / cfg.nominal_level_cm
        self._q1 = cfg.gain_degC_per_pct * (f_nom + h)
        t_nom = cfg.nominal_temperature_degC
        q_nom = f_nom * (t_nom - cfg.nominal_inlet_temperature_degC) + h * (
            t_nom - cfg.ambient_temperature_degC
        )
        self._q0 = q_nom - self._q1 * cfg.nominal_valve_pct
        n = max(1, math.ceil(cfg.sample_time_s / cfg.max_substep_s - 1e-9))
        self._substeps = n
        self._dt = cfg.sample_time_s / n
        self._rng = np.random.default_rng(cfg.seed)
        # State (set by reset).
        self._time_s = 0.0
        self._level = cfg.nominal_level_cm
        self._t1 = t_nom
        self._t2 = t_nom
        self._mixing = 0.0
        self._mixing_rho = math.exp(-cfg.sample_time_s / cfg.mixing_noise_time_constant_s)
        # Mixing-noise sigma at the calibration point, so that the total is the deflector-off
        # sigma there: sqrt(sigma_off^2 - sigma_on^2) (the T/C noise is independent of it).
        self._mixing_std = math.sqrt(
            max(0.0, cfg.noise_std_deflector_off_degC**2 - cfg.noise_std_deflector_on_degC**2)
        )
        self._mixing_reference_degC = t_nom - cfg.nominal_inlet_temperature_degC
        self._vcum = 0.0
        self._buf_v: list[float] = []
        self._buf_t: list[float] = []
        self._flow = cfg.inlet_flow_cm3_s
        self._t_in = cfg.inlet_temperature_degC
        self._deflector = cfg.deflector
        self._thermocouple = cfg.thermocouple
        self._valve = cfg.valve_initial_pct
        self.reset()

    # -- calibration figures -------------------------------------------------------------------

    @property
    def config(self) -> StirredTankConfig:
        """The settings (frozen)."""
        return self._cfg

    @property
    def tank_area_cm2(self) -> float:
        """Cross-section of the tank, from ``V_nom = tau (F + h)`` at the nominal level."""
        return self._area

    def heat_input(self, valve_pct: float) -> float:
        """``q(u)`` in degC cm3/s (steam power over rho c_p)."""
        return max(0.0, self._q0 + self._q1 * valve_pct)

    def steady_state(
        self, valve_pct: float, inlet_flow_cm3_s: float, inlet_temperature_degC: float
    ) -> tuple[float, float, float]:
        """Steady ``(level_cm, main_zone_degC, outlet_degC)`` for the current deflector."""
        cfg = self._cfg
        f = inlet_flow_cm3_s
        level = cfg.nominal_level_cm + (f - cfg.nominal_flow_cm3_s) / (
            cfg.level_regulator_gain_cm3_s_per_cm
        )
        q = self.heat_input(valve_pct)
        h = cfg.heat_loss_cm3_s
        t_amb = cfg.ambient_temperature_degC
        if self._deflector:
            t = (f * inlet_temperature_degC + q + h * t_amb) / (f + h)
            return level, t, t
        b = cfg.bypass_fraction
        r = cfg.recirculation_ratio * f
        # Zone 1: -((1-b)F + R + h) T1 + R T2 = -(1-b)F T_in - q - h T_amb
        # Zone 2: ((1-b)F + R) T1 - (F + R) T2 = -b F T_in
        a11 = -((1 - b) * f + r + h)
        a12 = r
        a21 = (1 - b) * f + r
        a22 = -(f + r)
        r1 = -(1 - b) * f * inlet_temperature_degC - q - h * t_amb
        r2 = -b * f * inlet_temperature_degC
        det = a11 * a22 - a12 * a21
        t1 = (r1 * a22 - a12 * r2) / det
        t2 = (a11 * r2 - a21 * r1) / det
        return level, t1, t2

    # -- contract -----------------------------------------------------------------------------

    @property
    def sample_time_s(self) -> float:
        """Sample time in seconds."""
        return self._cfg.sample_time_s

    def reset(self) -> PlantSample:
        """Initial steady state of the config's settings; report ``y(0)``."""
        cfg = self._cfg
        self._rng = np.random.default_rng(cfg.seed)
        self._flow = cfg.inlet_flow_cm3_s
        self._t_in = cfg.inlet_temperature_degC
        self._deflector = cfg.deflector
        self._thermocouple = cfg.thermocouple
        self._valve = cfg.valve_initial_pct
        self._level, self._t1, self._t2 = self.steady_state(self._valve, self._flow, self._t_in)
        self._time_s = 0.0
        self._vcum = 0.0
        # The pipe is full of water at the steady outlet temperature.
        span = max(cfg.tc1_pipe_volume_cm3, cfg.tc2_pipe_volume_cm3) + 1.0
        self._buf_v = [-span, 0.0]
        self._buf_t = [self._t2, self._t2]
        self._mixing = self._fresh_mixing()
        return self._sample(self._valve)

    def step(self, u: float) -> PlantSample:
        """Hold the valve at ``u`` % for one sample; report the thermocouple reading.

        Raises
        ------
        ValueError
            If ``u`` is not a finite number.
        """
        u_requested = finite('u', u)
        cfg = self._cfg
        valve = min(max(u_requested, cfg.valve_min_pct), cfg.valve_max_pct)
        self._valve = valve
        self._integrate(self.heat_input(valve))
        return self._sample(u_requested)

    # -- model --------------------------------------------------------------------------------

    def _outlet_flow(self, level: float) -> float:
        cfg = self._cfg
        # Proportional level regulator acting on the outlet valve.
        flow = cfg.nominal_flow_cm3_s + cfg.level_regulator_gain_cm3_s_per_cm * (
            level - cfg.nominal_level_cm
        )
        return flow if flow > 0.0 else 0.0

    def _integrate(self, q: float) -> None:
        cfg = self._cfg
        dt = self._dt
        half = 0.5 * dt
        sixth = dt / 6.0
        area = self._area
        f = self._flow
        t_in = self._t_in
        h = cfg.heat_loss_cm3_s
        t_amb = cfg.ambient_temperature_degC
        f_nom = cfg.nominal_flow_cm3_s
        k_level = cfg.level_regulator_gain_cm3_s_per_cm
        l_nom = cfg.nominal_level_cm
        level, t1, t2, vcum = self._level, self._t1, self._t2, self._vcum
        buf_v, buf_t = self._buf_v, self._buf_t
        if self._deflector:
            # V dT/dt = F_in (T_in - T) + q - h (T - T_amb); A dL/dt = F_in - F_out(L)
            heat = f * t_in + q + h * t_amb
            cool = f + h
            for _ in range(self._substeps):
                # RK4 stages of (L, T, outflow volume), written out: the per-sample cost.
                lv1 = level
                fo1 = max(0.0, f_nom + k_level * (lv1 - l_nom))
                d1 = (heat - cool * t1) / (area * lv1)
                lv2 = level + half * (f - fo1) / area
                fo2 = max(0.0, f_nom + k_level * (lv2 - l_nom))
                d2 = (heat - cool * (t1 + half * d1)) / (area * lv2)
                lv3 = level + half * (f - fo2) / area
                fo3 = max(0.0, f_nom + k_level * (lv3 - l_nom))
                d3 = (heat - cool * (t1 + half * d2)) / (area * lv3)
                lv4 = level + dt * (f - fo3) / area
                fo4 = max(0.0, f_nom + k_level * (lv4 - l_nom))
                d4 = (heat - cool * (t1 + dt * d3)) / (area * lv4)
                level += sixth * (6.0 * f - fo1 - 2.0 * fo2 - 2.0 * fo3 - fo4) / area
                t1 += sixth * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
                vcum += sixth * (fo1 + 2.0 * fo2 + 2.0 * fo3 + fo4)
                buf_v.append(vcum)
                buf_t.append(t1)
            t2 = t1
        else:
            b = cfg.bypass_fraction
            r = cfg.recirculation_ratio * f
            # Main zone (volume (1 - alpha) V) and outlet zone (alpha V), T2 leaves the tank:
            #   (1-alpha) V dT1/dt = (1-b) F (T_in - T1) + R (T2 - T1) + q - h (T1 - T_amb)
            #   alpha V dT2/dt     = b F (T_in - T2) + ((1-b) F + R) (T1 - T2)
            heat1 = (1 - b) * f * t_in + q + h * t_amb
            cool1 = (1 - b) * f + r + h
            heat2 = b * f * t_in
            through = (1 - b) * f + r
            cool2 = f + r
            c1 = 1.0 / (1.0 - cfg.outlet_zone_fraction)
            c2 = 1.0 / cfg.outlet_zone_fraction
            for _ in range(self._substeps):
                lv1 = level
                fo1 = max(0.0, f_nom + k_level * (lv1 - l_nom))
                a1 = (heat1 - cool1 * t1 + r * t2) * c1 / (area * lv1)
                b1 = (heat2 + through * t1 - cool2 * t2) * c2 / (area * lv1)
                lv2 = level + half * (f - fo1) / area
                fo2 = max(0.0, f_nom + k_level * (lv2 - l_nom))
                x1, x2 = t1 + half * a1, t2 + half * b1
                a2 = (heat1 - cool1 * x1 + r * x2) * c1 / (area * lv2)
                b2 = (heat2 + through * x1 - cool2 * x2) * c2 / (area * lv2)
                lv3 = level + half * (f - fo2) / area
                fo3 = max(0.0, f_nom + k_level * (lv3 - l_nom))
                x1, x2 = t1 + half * a2, t2 + half * b2
                a3 = (heat1 - cool1 * x1 + r * x2) * c1 / (area * lv3)
                b3 = (heat2 + through * x1 - cool2 * x2) * c2 / (area * lv3)
                lv4 = level + dt * (f - fo3) / area
                fo4 = max(0.0, f_nom + k_level * (lv4 - l_nom))
                x1, x2 = t1 + dt * a3, t2 + dt * b3
                a4 = (heat1 - cool1 * x1 + r * x2) * c1 / (area * lv4)
                b4 = (heat2 + through * x1 - cool2 * x2) * c2 / (area * lv4)
                level += sixth * (6.0 * f - fo1 - 2.0 * fo2 - 2.0 * fo3 - fo4) / area
                t1 += sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                t2 += sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                vcum += sixth * (fo1 + 2.0 * fo2 + 2.0 * fo3 + fo4)
                buf_v.append(vcum)
                buf_t.append(t2)
        self._level, self._t1, self._t2, self._vcum = level, t1, t2, vcum
        self._time_s += cfg.sample_time_s
        # Forget water that has passed both thermocouples (amortised pruning).
        if len(buf_v) > 4096:
            keep_from = vcum - max(cfg.tc1_pipe_volume_cm3, cfg.tc2_pipe_volume_cm3) - 1.0
            cut = max(0, bisect.bisect_left(buf_v, keep_from) - 1)
            del buf_v[:cut]
            del buf_t[:cut]

    def _pipe_volume(self) -> float:
        cfg = self._cfg
        return cfg.tc1_pipe_volume_cm3 if self._thermocouple == 1 else cfg.tc2_pipe_volume_cm3

    def _thermocouple_temperature(self) -> float:
        # Plug flow: the T/C sees the water that left the tank pipe_volume ago.
        target = self._vcum - self._pipe_volume()
        buf_v, buf_t = self._buf_v, self._buf_t
        i = bisect.bisect_right(buf_v, target)
        if i <= 0:
            return buf_t[0]
        if i >= len(buf_v):
            return buf_t[-1]
        v0, v1 = buf_v[i - 1], buf_v[i]
        w = (target - v0) / (v1 - v0) if v1 > v0 else 1.0
        return buf_t[i - 1] + w * (buf_t[i] - buf_t[i - 1])

    def _fresh_mixing(self) -> float:
        """A draw from the stationary (unit-variance) mixing fluctuation, deflector off only."""
        if self._deflector or self._mixing_std <= 0.0:
            return 0.0
        return float(self._rng.standard_normal())

    def _noise(self, true_t: float) -> float:
        """Measurement noise: white T/C noise plus, without the deflector, mixing fluctuations.

        With the deflector the draws are those of a plain white sequence (one per sample).
        """
        cfg = self._cfg
        white_std = cfg.noise_std_deflector_on_degC
        noise = white_std * float(self._rng.standard_normal()) if white_std > 0.0 else 0.0
        if self._deflector or self._mixing_std <= 0.0:
            return noise
        # Unit-variance AR(1) m(t) = rho m(t-1) + sqrt(1 - rho^2) e(t), rho = exp(-T_s/tau_mix):
        # the exact sampling of a first-order (Ornstein-Uhlenbeck) fluctuation.
        rho = self._mixing_rho
        innovation = float(self._rng.standard_normal())
        self._mixing = rho * self._mixing + math.sqrt(1.0 - rho * rho) * innovation
        # Unmixed inlet water: the dip scales with the outlet-inlet temperature difference.
        scale = (true_t - self._t_in) / self._mixing_reference_degC
        return noise + self._mixing_std * scale * self._mixing

    def _sample(self, u_requested: float) -> PlantSample:
        cfg = self._cfg
        true_t = self._thermocouple_temperature()
        noise = self._noise(true_t)
        reading = min(max(true_t + noise, cfg.measurement_min_degC), cfg.measurement_max_degC)
        outlet_flow = self._outlet_flow(self._level)
        delay = self._pipe_volume() / outlet_flow if outlet_flow > 0.0 else math.inf
        signals = {
            'temperature_true_degC': true_t,
            'tank_outlet_temperature_degC': self._t2,
            'main_zone_temperature_degC': self._t1,
            'level_cm': self._level,
            'volume_cm3': self._area * self._level,
            'inlet_flow_cm3_s': self._flow,
            'outlet_flow_cm3_s': outlet_flow,
            'inlet_temperature_degC': self._t_in,
            'transport_delay_s': delay,
            'steam_heat_W': self.heat_input(self._valve) * RHO_CP_J_PER_CM3_K,
            'noise_degC': noise,
            'deflector': 1.0 if self._deflector else 0.0,
            'thermocouple': float(self._thermocouple),
            'u_requested': u_requested,
        }
        return PlantSample(y=reading, u_applied=self._valve, signals=signals)

    # -- settings switchable while running ----------------------------------------------------

    @property
    def inlet_flow_cm3_s(self) -> float:
        """Inlet cold-water flow; a step 53 -> 66 cm3/s is the standard disturbance."""
        return self._flow

    @inlet_flow_cm3_s.setter
    def inlet_flow_cm3_s(self, value: float) -> None:
        self._flow = in_range('inlet_flow_cm3_s', value, 1e-3, _MAX_FLOW_CM3_S)

    @property
    def inlet_temperature_degC(self) -> float:
        """Inlet water temperature."""
        return self._t_in

    @inlet_temperature_degC.setter
    def inlet_temperature_degC(self, value: float) -> None:
        self._t_in = in_range('inlet_temperature_degC', value, 0.0, 100.0)

    @property
    def deflector(self) -> bool:
        """Inlet deflector in place (well mixed) or not (bypass and mixing zones)."""
        return self._deflector

    @deflector.setter
    def deflector(self, value: bool) -> None:
        on = flag('deflector', value)
        if on and not self._deflector:
            # Merge the zones, conserving energy.
            alpha = self._cfg.outlet_zone_fraction
            merged = (1 - alpha) * self._t1 + alpha * self._t2
            self._t1 = self._t2 = merged
        turned_off = self._deflector and not on
        self._deflector = on
        if turned_off:  # the mixing fluctuation starts afresh (one draw)
            self._mixing = self._fresh_mixing()

    @property
    def thermocouple(self) -> int:
        """Measuring thermocouple: 1 (near the tank) or 2 (far along the pipe)."""
        return self._thermocouple

    @thermocouple.setter
    def thermocouple(self, value: int) -> None:
        self._thermocouple = _thermocouple(value)

    @property
    def state(self) -> StirredTankState:
        """A read-only snapshot of the internal state."""
        return StirredTankState(
            time_s=self._time_s,
            level_cm=self._level,
            main_zone_temperature_degC=self._t1,
            outlet_temperature_degC=self._t2,
            outlet_flow_cm3_s=self._outlet_flow(self._level),
            inlet_flow_cm3_s=self._flow,
            inlet_temperature_degC=self._t_in,
            deflector=self._deflector,
            thermocouple=self._thermocouple,
            valve_pct=self._valve,
        )

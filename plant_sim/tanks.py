"""The interacting tanks of thesis 7.4 as a physical two-tank model.

Thesis 7.4 [L3240-3269] gives the apparatus but no model (digest 3.2): tank 1 "conical"
(constant diameter above 18 cm, diameter decreasing linearly below), tank 2 cylindrical, an
adjustable resistance between them, an air-to-close inlet valve fed by a pump at 85 % speed
(negative gain), 52 % -> 18 cm (Table 7.4) and the local gains and dominant time constants of
Table 7.5 (12-18 cm: -5 cm/%, 200 s; 9-12 cm: -0.5 cm/%, 40 s; 6-9 cm: -0.15 cm/%, 15 s).

Reconstruction [RECON]
----------------------
Mass balances with square-root (turbulent) flow laws::

    A1(h1) dh1/dt = q_in(u) - q12,     q12   = (k12 / r) sgn(h1 - h2) sqrt|h1 - h2|
    A2     dh2/dt = q12 - q_out,       q_out = k2 sqrt(h2 - h_out)

``r`` is the relative inter-tank resistance (1 nominal; the thesis disturbance increases it).
Tank 2 discharges at ``h_out`` above the common datum. ``A1`` is the area of a cone frustum
below 18 cm whose (virtual) apex is at ``cone_apex_height_cm``, a cylinder above.

The geometry (tank 1 radius 18.12 cm, cone apex at 5.0 cm, tank 2 area 151.4 cm2, outlet at
3.625 cm, 59.6 % of the head across the outlet at the nominal point, 100 cm3/s at 18 cm) was
fitted (minimax of the log error) to the Table 7.5 time constants: linearised 63 % times
170 / 47 / 12.7 s against 200 / 40 / 15 s. A linear-diameter cone cannot do better: Table 7.5
wants tau to fall 5x from 15 to 10.5 cm but only 2.7x from 10.5 to 7.5 cm, while the cone area
ratio grows towards the apex, so the fit settles at about +-16 % on each range.
The gains cannot come from the tanks: with
square-root laws ``dh1/dq`` changes by only ~1.4x over 7.5-15 cm against 33x in Table 7.5, so
the **installed characteristic of the air-to-close valve** carries the static nonlinearity: the
inlet flow at signal ``u`` is the flow whose steady level (at nominal resistance) follows the
piecewise-linear map through 48 % -> 38 cm, 52 % -> 18 cm, 53.2 % -> 12 cm, 59.2 % -> 9 cm,
79.2 % -> 6 cm, 100 % -> closed (slopes -5, -5, -0.5, -0.15 cm/% in the ranges of Table 7.5).
That is a fitted valve curve, not a measured one; the thesis gives none.

The inlet flow scales with pump speed (``speed / 85 %``). No transport delay (thesis: < 2 s).
Integration: RK4 with the input held, the number of sub-steps chosen per sample from the
local fastest eigenvalue (|lambda dt| <= 0.4), since the small cone area at low levels makes
the inter-tank mode fast (~0.5 s at 6 cm).
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from gpc_ros.core.contracts import PlantSample
from plant_sim._validate import finite, in_range, integer, non_negative, positive

__all__ = [
    'STANDARD_DISTURBANCE_RESISTANCE',
    'InteractingTanks',
    'InteractingTanksConfig',
    'InteractingTanksState',
]

STANDARD_DISTURBANCE_RESISTANCE: Final[float] = 1.2
"""Relative inter-tank resistance of "the standard disturbance" [RECON: size not given]."""

_CONE_TOP_CM: Final[float] = 18.0
_LAMINAR_HEAD_CM: Final[float] = 0.02
_STEP_LAMBDA: Final[float] = 0.4
_MAX_SUBSTEPS: Final[int] = 400


def _valve_map_default() -> tuple[tuple[float, float], ...]:
    return ((48.0, 38.0), (52.0, 18.0), (53.2, 12.0), (59.2, 9.0), (79.2, 6.0), (100.0, 3.625))


@dataclass(frozen=True, slots=True)
class InteractingTanksConfig:
    """Settings of :class:`InteractingTanks`.

    Parameters
    ----------
    sample_time_s
        Sample time (8 s, thesis 7.4.2).
    valve_initial_pct
        Valve signal of the initial steady state (52 %, Table 7.4).
    inter_tank_resistance
        Initial relative resistance ``r`` (1 = nominal).
    pump_speed_pct
        Pump speed (85 %, Table 7.4); the inlet flow scales with ``speed / 85``.
    noise_std_cm, seed
        Optional Gaussian measurement noise on the level and its seed.
    tank1_radius_cm, cone_apex_height_cm, neck_radius_cm, tank2_area_cm2, outlet_height_cm
        Geometry (see the module notes).
    nominal_flow_cm3_s, nominal_outlet_head_fraction
        Flow at 18 cm and nominal resistance, and the fraction of the head ``h1 - h_out``
        across the tank-2 outlet there; they fix ``k12`` and ``k2``.
    valve_map
        ``(signal %, steady level cm)`` knots of the installed valve characteristic,
        signals increasing, levels decreasing; a level at or below ``outlet_height_cm`` means
        the valve is shut.
    valve_min_pct, valve_max_pct
        Actuator limits.
    min_substeps
        Fewest RK4 sub-steps per sample.
    """

    sample_time_s: float = 8.0
    valve_initial_pct: float = 52.0
    inter_tank_resistance: float = 1.0
    pump_speed_pct: float = 85.0
    noise_std_cm: float = 0.0
    seed: int = 0
    tank1_radius_cm: float = 18.12
    cone_apex_height_cm: float = 5.0
    neck_radius_cm: float = 0.5
    tank2_area_cm2: float = 151.4
    outlet_height_cm: float = 3.625
    nominal_flow_cm3_s: float = 100.0
    nominal_outlet_head_fraction: float = 0.596
    valve_map: tuple[tuple[float, float], ...] = _valve_map_default()
    valve_min_pct: float = 0.0
    valve_max_pct: float = 100.0
    min_substeps: int = 4

    def __post_init__(self) -> None:
        positive('sample_time_s', self.sample_time_s)
        _resistance(self.inter_tank_resistance)
        in_range('pump_speed_pct', self.pump_speed_pct, 0.0, 100.0)
        non_negative('noise_std_cm', self.noise_std_cm)
        integer('seed', self.seed, minimum=0)
        positive('tank1_radius_cm', self.tank1_radius_cm)
        apex = finite('cone_apex_height_cm', self.cone_apex_height_cm)
        if apex >= _CONE_TOP_CM:
            msg = f'cone_apex_height_cm: must be below {_CONE_TOP_CM} cm, got {apex!r}'
            raise ValueError(msg)
        positive('neck_radius_cm', self.neck_radius_cm)
        positive('tank2_area_cm2', self.tank2_area_cm2)
        h_out = non_negative('outlet_height_cm', self.outlet_height_cm)
        if h_out >= _CONE_TOP_CM:
            msg = f'outlet_height_cm: must be below {_CONE_TOP_CM} cm, got {h_out!r}'
            raise ValueError(msg)
        positive('nominal_flow_cm3_s', self.nominal_flow_cm3_s)
        in_range('nominal_outlet_head_fraction', self.nominal_outlet_head_fraction, 0.01, 0.99)
        knots = tuple((float(u), float(h)) for u, h in self.valve_map)
        if len(knots) < 2:
            msg = f'valve_map: needs at least two knots, got {self.valve_map!r}'
            raise ValueError(msg)
        for u, h in knots:
            finite('valve_map signal', u)
            finite('valve_map level', h)
        us = [u for u, _ in knots]
        hs = [h for _, h in knots]
        if any(b <= a for a, b in itertools.pairwise(us)) or any(
            b > a for a, b in itertools.pairwise(hs)
        ):
            msg = (
                'valve_map: signals must increase and levels must not increase (air-to-close), '
                f'got {self.valve_map!r}'
            )
            raise ValueError(msg)
        object.__setattr__(self, 'valve_map', knots)
        vmin = finite('valve_min_pct', self.valve_min_pct)
        vmax = finite('valve_max_pct', self.valve_max_pct)
        if not vmin < vmax:
            msg = f'valve_min_pct: must be < valve_max_pct, got {vmin!r}, {vmax!r}'
            raise ValueError(msg)
        in_range('valve_initial_pct', self.valve_initial_pct, vmin, vmax)
        integer('min_substeps', self.min_substeps, minimum=1)


def _resistance(value: object) -> float:
    return in_range('inter_tank_resistance', value, 0.05, 100.0)


@dataclass(frozen=True, slots=True)
class InteractingTanksState:
    """Read-only snapshot of :class:`InteractingTanks`."""

    time_s: float
    level1_cm: float
    level2_cm: float
    valve_pct: float
    inter_tank_resistance: float
    pump_speed_pct: float


def _sqrt_law(k: float, head: float) -> float:
    """``k sgn(head) sqrt|head|``, linear below a tiny head so the derivative stays finite."""
    if head >= _LAMINAR_HEAD_CM:
        return k * math.sqrt(head)
    if head <= -_LAMINAR_HEAD_CM:
        return -k * math.sqrt(-head)
    return k * head / math.sqrt(_LAMINAR_HEAD_CM)


class InteractingTanks:
    """Interacting tanks following :class:`gpc_ros.core.contracts.Plant`.

    ``u`` is the inlet valve signal (%, air-to-close), ``y`` the tank-1 level (cm).
    Signals: ``level_true_cm``, ``tank2_level_cm``, ``inlet_flow_cm3_s``,
    ``inter_tank_flow_cm3_s``, ``outlet_flow_cm3_s``, ``inter_tank_resistance``,
    ``noise_cm``, ``substeps``, ``u_requested``.
    """

    def __init__(self, config: InteractingTanksConfig | None = None) -> None:
        cfg = config if config is not None else InteractingTanksConfig()
        if not isinstance(cfg, InteractingTanksConfig):
            msg = f'config: must be an InteractingTanksConfig, got {cfg!r}'
            raise ValueError(msg)
        self._cfg = cfg
        h_out = cfg.outlet_height_cm
        head = _CONE_TOP_CM - h_out
        q = cfg.nominal_flow_cm3_s
        frac = cfg.nominal_outlet_head_fraction
        self._k2 = q / math.sqrt(frac * head)
        self._k12 = q / math.sqrt((1.0 - frac) * head)
        # Steady state at nominal resistance: h1 - h_out = q^2 (1/k12^2 + 1/k2^2).
        self._c_total = 1.0 / self._k12**2 + 1.0 / self._k2**2
        self._map_u = [u for u, _ in cfg.valve_map]
        self._map_h = [h for _, h in cfg.valve_map]
        self._rng = np.random.default_rng(cfg.seed)
        self._h1 = _CONE_TOP_CM
        self._h2 = _CONE_TOP_CM
        self._valve = cfg.valve_initial_pct
        self._resistance = cfg.inter_tank_resistance
        self._pump = cfg.pump_speed_pct
        self._time_s = 0.0
        self._substeps = 0
        self.reset()

    # -- model pieces -------------------------------------------------------------------------

    @property
    def config(self) -> InteractingTanksConfig:
        """The settings (frozen)."""
        return self._cfg

    def area1(self, level_cm: float) -> float:
        """Cross-section of tank 1 (cm2) at ``level_cm``: cone frustum below 18 cm."""
        cfg = self._cfg
        if level_cm >= _CONE_TOP_CM:
            radius = cfg.tank1_radius_cm
        else:
            apex = cfg.cone_apex_height_cm
            radius = cfg.tank1_radius_cm * (level_cm - apex) / (_CONE_TOP_CM - apex)
            radius = max(radius, cfg.neck_radius_cm)
        return math.pi * radius * radius

    def inlet_flow(self, valve_pct: float) -> float:
        """Installed air-to-close valve characteristic: inlet flow (cm3/s) at ``valve_pct``."""
        us, hs = self._map_u, self._map_h
        if valve_pct <= us[0]:
            level = hs[0]
        elif valve_pct >= us[-1]:
            level = hs[-1]
        else:
            i = bisect.bisect_right(us, valve_pct)
            w = (valve_pct - us[i - 1]) / (us[i] - us[i - 1])
            level = hs[i - 1] + w * (hs[i] - hs[i - 1])
        head = level - self._cfg.outlet_height_cm
        if head <= 0.0:
            return 0.0
        return math.sqrt(head / self._c_total) * self._pump / 85.0

    def steady_state(self, valve_pct: float) -> tuple[float, float]:
        """Steady ``(h1, h2)`` in cm at ``valve_pct`` and the current resistance and pump."""
        q = self.inlet_flow(valve_pct)
        h2 = self._cfg.outlet_height_cm + (q / self._k2) ** 2
        h1 = h2 + (q * self._resistance / self._k12) ** 2
        return h1, h2

    # -- contract -----------------------------------------------------------------------------

    @property
    def sample_time_s(self) -> float:
        """Sample time in seconds."""
        return self._cfg.sample_time_s

    def reset(self) -> PlantSample:
        """Initial steady state of the config's settings; report ``y(0)``."""
        cfg = self._cfg
        self._rng = np.random.default_rng(cfg.seed)
        self._valve = cfg.valve_initial_pct
        self._resistance = cfg.inter_tank_resistance
        self._pump = cfg.pump_speed_pct
        self._h1, self._h2 = self.steady_state(self._valve)
        self._time_s = 0.0
        self._substeps = 0
        return self._sample(self._valve)

    def step(self, u: float) -> PlantSample:
        """Hold the valve signal ``u`` (%) for one sample; report the tank-1 level.

        Raises
        ------
        ValueError
            If ``u`` is not a finite number.
        """
        u_requested = finite('u', u)
        cfg = self._cfg
        self._valve = min(max(u_requested, cfg.valve_min_pct), cfg.valve_max_pct)
        self._integrate(self.inlet_flow(self._valve))
        return self._sample(u_requested)

    def _fastest_rate(self, h1: float, h2: float) -> float:
        # Gershgorin bound on the Jacobian of the two mass balances.
        k12 = self._k12 / self._resistance
        g12 = k12 / (2.0 * math.sqrt(max(abs(h1 - h2), _LAMINAR_HEAD_CM)))
        g2 = self._k2 / (2.0 * math.sqrt(max(h2 - self._cfg.outlet_height_cm, _LAMINAR_HEAD_CM)))
        return max(2.0 * g12 / self.area1(h1), (2.0 * g12 + g2) / self._cfg.tank2_area_cm2)

    def _integrate(self, q_in: float) -> None:
        cfg = self._cfg
        h1, h2 = self._h1, self._h2
        k12 = self._k12 / self._resistance
        k2 = self._k2
        h_out = cfg.outlet_height_cm
        a2 = cfg.tank2_area_cm2
        area1 = self.area1
        ts = cfg.sample_time_s
        n = max(cfg.min_substeps, math.ceil(ts * self._fastest_rate(h1, h2) / _STEP_LAMBDA))
        n = min(n, _MAX_SUBSTEPS)
        dt = ts / n
        half = 0.5 * dt

        def rates(x1: float, x2: float) -> tuple[float, float]:
            q12 = _sqrt_law(k12, x1 - x2)
            q_out = _sqrt_law(k2, x2 - h_out) if x2 > h_out else 0.0
            # A1(h1) dh1/dt = q_in - q12;  A2 dh2/dt = q12 - q_out
            return (q_in - q12) / area1(x1), (q12 - q_out) / a2

        for _ in range(n):
            a1, b1 = rates(h1, h2)
            a2_, b2 = rates(h1 + half * a1, h2 + half * b1)
            a3, b3 = rates(h1 + half * a2_, h2 + half * b2)
            a4, b4 = rates(h1 + dt * a3, h2 + dt * b3)
            h1 += dt / 6.0 * (a1 + 2.0 * a2_ + 2.0 * a3 + a4)
            h2 += dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            h1 = max(h1, 0.0)
            h2 = max(h2, 0.0)
        self._h1, self._h2 = h1, h2
        self._substeps = n
        self._time_s += ts

    def _sample(self, u_requested: float) -> PlantSample:
        cfg = self._cfg
        sigma = cfg.noise_std_cm
        noise = sigma * float(self._rng.standard_normal()) if sigma > 0.0 else 0.0
        k12 = self._k12 / self._resistance
        h2 = self._h2
        signals = {
            'level_true_cm': self._h1,
            'tank2_level_cm': h2,
            'inlet_flow_cm3_s': self.inlet_flow(self._valve),
            'inter_tank_flow_cm3_s': _sqrt_law(k12, self._h1 - h2),
            'outlet_flow_cm3_s': (
                _sqrt_law(self._k2, h2 - cfg.outlet_height_cm)
                if h2 > cfg.outlet_height_cm
                else 0.0
            ),
            'inter_tank_resistance': self._resistance,
            'noise_cm': noise,
            'substeps': float(self._substeps),
            'u_requested': u_requested,
        }
        return PlantSample(y=self._h1 + noise, u_applied=self._valve, signals=signals)

    # -- settings switchable while running ----------------------------------------------------

    @property
    def inter_tank_resistance(self) -> float:
        """Relative inter-tank resistance (1 nominal; the thesis disturbance increases it)."""
        return self._resistance

    @inter_tank_resistance.setter
    def inter_tank_resistance(self, value: float) -> None:
        self._resistance = _resistance(value)

    @property
    def pump_speed_pct(self) -> float:
        """Pump speed (%); the inlet flow scales with ``speed / 85``."""
        return self._pump

    @pump_speed_pct.setter
    def pump_speed_pct(self, value: float) -> None:
        self._pump = in_range('pump_speed_pct', value, 0.0, 100.0)

    @property
    def state(self) -> InteractingTanksState:
        """A read-only snapshot of the internal state."""
        return InteractingTanksState(
            time_s=self._time_s,
            level1_cm=self._h1,
            level2_cm=self._h2,
            valve_pct=self._valve,
            inter_tank_resistance=self._resistance,
            pump_speed_pct=self._pump,
        )

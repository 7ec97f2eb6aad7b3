"""``make_plant(name, **settings)``: every simulated plant of the project by name."""

from __future__ import annotations

from dataclasses import fields
from typing import Final

from gpc_ros.core.contracts import Plant
from plant_sim.linear import make_linear_process
from plant_sim.stirred_tank import StirredTankConfig, StirredTankHeater
from plant_sim.tanks import InteractingTanks, InteractingTanksConfig

__all__ = ['PLANT_NAMES', 'PLANT_UNITS', 'make_plant']

PLANT_NAMES: Final[tuple[str, ...]] = (
    'A',
    'B',
    'C',
    'D',
    'E',
    'F',
    'C_time_varying',
    'stirred_tank',
    'tanks',
)
"""Valid names: Table 5.1 processes, Table 5.4, the STH (7.1) and the interacting tanks (7.4)."""

PLANT_UNITS: Final[dict[str, tuple[str, str]]] = {
    'stirred_tank': ('T/C temperature y [°C]', 'steam valve u [%]'),
    'tanks': ('tank 1 level y [cm]', 'inlet valve u [%]'),
}
"""Axis labels ``(output, control)`` with units of the physical plants (7.1, 7.4); the linear
processes of chapter 5 are in the thesis' dimensionless units."""


def _check_settings(name: str, settings: dict[str, object], allowed: set[str]) -> None:
    unknown = sorted(set(settings) - allowed)
    if unknown:
        msg = f'settings: unknown for plant {name!r}: {unknown}; valid: {sorted(allowed)}'
        raise ValueError(msg)


def make_plant(name: str, **settings: object) -> Plant:
    """Build a plant by name; ``settings`` are fields of the plant's config dataclass.

    - ``'A'`` .. ``'F'``, ``'C_time_varying'``: :class:`plant_sim.linear.LinearPlant`
      (settings ``noise_std``, ``seed``, ``u_min``, ``u_max``, ``u_initial``,
      ``input_disturbance``, ``output_disturbance``);
    - ``'stirred_tank'``: :class:`plant_sim.stirred_tank.StirredTankHeater`
      (fields of :class:`~plant_sim.stirred_tank.StirredTankConfig`);
    - ``'tanks'``: :class:`plant_sim.tanks.InteractingTanks`
      (fields of :class:`~plant_sim.tanks.InteractingTanksConfig`).

    Raises
    ------
    ValueError
        For an unknown name (the message lists the valid ones), an unknown setting or an
        invalid value (the message names the setting and the value).
    """
    if name in ('A', 'B', 'C', 'D', 'E', 'F', 'C_time_varying'):
        allowed = {
            'noise_std',
            'seed',
            'u_min',
            'u_max',
            'u_initial',
            'input_disturbance',
            'output_disturbance',
        }
        _check_settings(name, settings, allowed)
        return make_linear_process(name, **settings)
    if name == 'stirred_tank':
        _check_settings(name, settings, {f.name for f in fields(StirredTankConfig)})
        return StirredTankHeater(StirredTankConfig(**settings))  # type: ignore[arg-type]
    if name == 'tanks':
        _check_settings(name, settings, {f.name for f in fields(InteractingTanksConfig)})
        return InteractingTanks(InteractingTanksConfig(**settings))  # type: ignore[arg-type]
    msg = f'name: unknown plant {name!r}; valid names: {list(PLANT_NAMES)}'
    raise ValueError(msg)

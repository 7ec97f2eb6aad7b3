"""Simulated plants of McIntosh (1988): Table 5.1/5.4 linear processes, STH (7.1), tanks (7.4).

ROS-free. Every plant follows :class:`gpc_ros.core.contracts.Plant`; build one with
:func:`make_plant`.
"""

from __future__ import annotations

from plant_sim.linear import (
    TABLE_5_1,
    TABLE_5_4,
    LinearPlant,
    LinearPlantConfig,
    ModelSegment,
    Prbs,
    PrbsConfig,
    make_linear_process,
    table_5_1_model,
    time_varying_c_segments,
)
from plant_sim.registry import PLANT_NAMES, make_plant
from plant_sim.stirred_tank import StirredTankConfig, StirredTankHeater
from plant_sim.tanks import (
    STANDARD_DISTURBANCE_RESISTANCE,
    InteractingTanks,
    InteractingTanksConfig,
)

__all__ = [
    'PLANT_NAMES',
    'STANDARD_DISTURBANCE_RESISTANCE',
    'TABLE_5_1',
    'TABLE_5_4',
    'InteractingTanks',
    'InteractingTanksConfig',
    'LinearPlant',
    'LinearPlantConfig',
    'ModelSegment',
    'Prbs',
    'PrbsConfig',
    'StirredTankConfig',
    'StirredTankHeater',
    'make_linear_process',
    'make_plant',
    'table_5_1_model',
    'time_varying_c_segments',
]

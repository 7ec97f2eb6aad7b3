"""The instability monitor's floors measured on the loop it watches (issue 15 item 2).

The false-alarm test (:mod:`gpc_ros.supervision.noise_floor`): the growth test fires only
above a floor that a block mean of white noise of the measured σ exceeds with probability below
``p_hour · n T_s/3600`` per block, so below ``p_hour`` = 1e-4 per hour of operation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest

from gpc_ros.control.gpc import design_gpc
from gpc_ros.control.gpc_controller import GPCController
from gpc_ros.control.gpc_tuning import preset
from gpc_ros.control.pid import PIDConfig, PIDController
from gpc_ros.core.contracts import PlantSample
from gpc_ros.core.poly import zoh_discretize
from gpc_ros.sim import analysis
from gpc_ros.sim.simulator import ClosedLoop, Event, Schedule
from gpc_ros.supervision.config import SupervisorConfig
from gpc_ros.supervision.noise_floor import NoiseLevel, block_probability, white_noise_floor
from gpc_ros.supervision.supervised import SupervisedController
from gpc_ros.supervision.supervisor import Supervisor
from plant_sim.linear import LinearPlant, LinearPlantConfig

A_C, B_C, _ = analysis.thesis_process('C')
SIGMA_C = 0.05  # Process C's output noise in the chapter 10 simulations (10.3.1)


@dataclass(frozen=True)
class Load:
    """The settings a scenario event changes on :class:`LoadedPlant`."""

    input_disturbance: float = 0.0


class LoadedPlant:
    """``A y(t) = B u(t-1) + d_u(t)`` plus white output noise of σ (10.3.1); d_u by events."""

    def __init__(
        self, A: np.ndarray, B: np.ndarray, sigma: float, seed: int, ts: float = 1.0
    ) -> None:
        config = LinearPlantConfig.fixed(A, B, noise_std=sigma, seed=seed, sample_time_s=ts)
        self.inner = LinearPlant(config)
        self.sample_time_s = ts

    @property
    def config(self) -> Load:
        return Load(self.inner.input_disturbance)

    def retune(self, config: Load) -> None:
        self.inner.input_disturbance = config.input_disturbance

    def reset(self) -> PlantSample:
        return self.inner.reset()

    def step(self, u: float) -> PlantSample:
        return self.inner.step(u)


def monitor_only(**changes: Any) -> SupervisorConfig:
    return replace(
        SupervisorConfig(servo_objective='none', regulatory_objective='none'), **changes
    )


def test_white_noise_floor_is_a_bound_on_the_block_mean_tail() -> None:
    # Monte Carlo at probabilities it can resolve: the Chernoff level is exceeded less often
    rng = np.random.default_rng(1)
    means = np.abs(rng.standard_normal((400_000, 8))).mean(axis=1)
    for p in (1e-2, 1e-3, 1e-4):
        assert np.mean(means > white_noise_floor(1.0, 8, p)) <= p
    # scale: the floor is proportional to σ
    assert white_noise_floor(0.6, 8, 1e-6) == pytest.approx(0.6 * white_noise_floor(1.0, 8, 1e-6))
    # one block's share of 1e-4 per hour: 8 samples of 1 s
    assert block_probability(1e-4, 8, 1.0) == pytest.approx(1e-4 * 8 / 3600)


def test_noise_level_floor_follows_the_measured_sigma() -> None:
    rng = np.random.default_rng(2)
    levels = []
    for sigma in (0.05, 0.25):
        level = NoiseLevel()
        for _ in range(200):
            level.add_block(list(sigma * rng.standard_normal(8)))
        assert level.sigma == pytest.approx(sigma, rel=0.1)
        floor = level.floor(8, block_probability(1e-4, 8, 1.0))
        assert floor is not None
        levels.append(floor)
    assert levels[1] / levels[0] == pytest.approx(5.0, rel=0.15)


def _process_c_loop(sigma: float, seed: int, config: SupervisorConfig) -> Supervisor:
    """Process C under GPC-OH on its exact model (stable), 1 h of setpoint and load steps."""
    cc = preset('oh', na=3, nb=2, n2=10, C_c=np.array([1.0, -0.8]))
    plant = LoadedPlant(A_C, B_C, sigma, seed)
    sup = Supervisor(config, cc)
    setpoints = [(0, 0.0), *((300 * k, float(k % 2)) for k in range(1, 12))]
    events = [
        Event(300 * k + 150, 'plant', {'input_disturbance': 0.02 * (k % 2)}) for k in range(1, 12)
    ]
    ClosedLoop(plant, GPCController(cc), model=(A_C, B_C), supervisor=sup).run(
        Schedule(n_samples=3600, setpoints=setpoints, events=events)
    )
    return sup


def test_the_loop_under_test_is_stable() -> None:
    law = design_gpc(A_C, B_C, preset('oh', na=3, nb=2, n2=10, C_c=np.array([1.0, -0.8]))).law
    assert analysis.closed_loop(law, A_C, B_C).stable


@pytest.mark.parametrize('seed', range(5))
def test_quiet_on_a_stable_loop_with_five_times_the_nominal_noise(seed: int) -> None:
    """σ = 0.25 (5 x 0.05): no instability decision in one hour; the floors scale with σ."""
    sup = _process_c_loop(5 * SIGMA_C, seed, monitor_only())
    assert [d for d in sup.decisions if d.kind == 'instability'] == []
    sigma_e, _, samples = sup.measured_noise
    assert samples > 1000
    assert sigma_e == pytest.approx(5 * SIGMA_C, rel=0.3)
    e_floor, _ = sup.monitor_floors
    assert 1.5 * sigma_e < e_floor < 6.0 * sigma_e


def _loaded_loop(seed: int, load: float, *, noted: bool) -> Supervisor:
    """The loop of :func:`_process_c_loop` at the nominal σ with load steps of ``load``; with
    ``noted`` False the supervisor is not told of them (its ``note_disturbance`` ignored)."""
    cc = preset('oh', na=3, nb=2, n2=10, C_c=np.array([1.0, -0.8]))
    sup = Supervisor(monitor_only(), cc)
    if not noted:
        sup.note_disturbance = lambda: None  # type: ignore[method-assign]
    setpoints = [(0, 0.0), *((300 * k, float(k % 2)) for k in range(1, 12))]
    events = [
        Event(300 * k + 150, 'plant', {'input_disturbance': load * (k % 2)}) for k in range(1, 12)
    ]
    plant = LoadedPlant(A_C, B_C, SIGMA_C, seed)
    ClosedLoop(plant, GPCController(cc), model=(A_C, B_C), supervisor=sup).run(
        Schedule(n_samples=3600, setpoints=setpoints, events=events)
    )
    return sup


@pytest.mark.parametrize(('seed', 'load'), [(0, 0.1), (1, 0.3), (2, 1.0)])
def test_quiet_through_load_steps_the_supervisor_is_told_of(seed: int, load: float) -> None:
    """A scenario disturbance event restarts the trend and holds the level test off until
    the load response has come and settled (issue 15 item 2): no decision in the hour. Not
    told of the events, the monitor reads each load response as a burst (16-20 instability
    decisions in the hour, measured); told of them but settled at once (the event shows in e
    only a sample or more later), 9-10 at a load of 0.1."""
    quiet = _loaded_loop(seed, load, noted=True)
    assert [d for d in quiet.decisions if d.kind == 'instability'] == []
    alarmed = _loaded_loop(seed, load, noted=False)
    assert sum(d.kind == 'instability' for d in alarmed.decisions) >= 5


def test_the_old_constant_floors_alarm_on_that_loop() -> None:
    """The same loop with the floors of Process C's σ (0.1) and no measurement: alarms.

    This is what the measured floors remove (issue 15: false alarms on the noisy tank).
    """
    alarms = 0
    for seed in range(2):  # 4 alarms in the hour of seed 0, none in seed 1's
        cfg = monitor_only(error_floor=0.1, du_floor=0.1, false_alarm_per_hour=None)
        sup = _process_c_loop(5 * SIGMA_C, seed, cfg)
        alarms += sum(d.kind == 'instability' for d in sup.decisions)
    assert alarms > 0


# -- Rohrs' process F made unstable (5.19): still caught -------------------------------------

A_F, B_F = zoh_discretize([458.0], np.convolve([1.0, 1.0], [1.0, 30.0, 229.0]).tolist(), 0.1)
ROM_F = (np.array([1.0, -0.93]), np.array([0.145]))


@pytest.mark.parametrize('sigma', [0.0, 0.01])
def test_rohrs_instability_is_still_caught_within_three_blocks(sigma: float) -> None:
    """N2 = 10, C_c = 1 on the reduced model: unstable. The step at 2 s; growth seen at once.

    Noise-free (the existing test) and with output noise σ = 0.01 learned over the first
    10 s: the first instability decision comes at most 3 blocks after the servo transient of
    the step ends (blocks of 8 samples, transient 20 samples), before |w - y| exceeds the
    step of 1.
    """
    cc = preset('oh', na=1, nb=0, n2=10, sample_time_s=0.1)
    cfg = monitor_only(
        sample_time_s=0.1,
        n2_bounds=(2, 20),
        detune_regulatory=False,
        recovery_samples=30,
        growth_blocks=2,
        detune_step=None,
        backup=True,
        max_returns=1,
    )
    sup = Supervisor(cfg, cc)
    pi = PIDController(PIDConfig(K_c=0.2, tau_i_s=1.0, sample_time_s=0.1, form='i_on_sp'))
    ctrl = SupervisedController(GPCController(cc), pi, supervisor=sup, start_from='mean')
    step_at = 100 if sigma else 20
    plant = LoadedPlant(A_F, B_F, sigma, 0, ts=0.1)
    rec = ClosedLoop(plant, ctrl, model=ROM_F, supervisor=sup).run(
        Schedule(n_samples=400, setpoints=[(0, 0.0), (step_at, 1.0)])
    )
    first = next(d.sample for d in sup.decisions if d.kind == 'instability')
    transient_end = step_at + cfg.transient
    assert first <= transient_end + 3 * cfg.monitor_block
    assert np.abs(rec.w - rec.y)[: first + 1].max() <= 1.0 + 1e-9
    assert [d.kind for d in sup.decisions][:3] == ['instability', 'detune', 'backup']
    if sigma:
        assert 0 < sup.monitor_floors[0] < math.inf


def test_the_node_stacks_supervisor_is_told_the_samples_of_the_plant_events() -> None:
    """The supervisor node learns the scenario's plant events as ``disturbance_samples``
    (:func:`gpc_ros.scenario.handshake.handshake_parameters`, used by ``gpc-ros run`` and the
    tests' stacks): where the in-process loop calls ``note_disturbance``. Not given when the
    scenario has no plant event (an empty list has no type in a params file)."""
    from pathlib import Path

    from gpc_ros.scenario.handshake import handshake_parameters
    from gpc_ros.scenario.params_files import load_params_file
    from gpc_ros.scenario.stack import build_stack

    data = Path(__file__).resolve().parent / 'data'
    params = load_params_file(data / 'process_c_load_steps.yaml')
    stack = build_stack(params)
    assert handshake_parameters(stack)['supervisor']['disturbance_samples'] == [100, 130]
    params['scenario']['events'] = []
    assert 'disturbance_samples' not in handshake_parameters(build_stack(params))['supervisor']

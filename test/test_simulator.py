"""Unit tests of the in-process closed loop: schedules, start-up, settings changes, the order
of a sample and determinism."""

from __future__ import annotations

import numpy as np
import pytest

from gpc_ros.control.gpc import GPCConfig, GPCController
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.sim.simulator import ClosedLoop, Event, Schedule, StartupSequence, apply_changes
from plant_sim import make_plant


def test_schedule_setpoints_hold_from_their_sample() -> None:
    w = Schedule(6, setpoints=((0, 1.0), (3, 2.0))).setpoint_array()
    assert w.tolist() == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'n_samples': 0}, 'n_samples'),
        ({'n_samples': 5, 'setpoints': ((-1, 0.0),)}, 'setpoints'),
        ({'n_samples': 5, 'setpoints': ((0, float('nan')),)}, 'setpoints'),
    ],
)
def test_bad_schedules_are_rejected(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Schedule(**kwargs)  # type: ignore[arg-type]


def test_startup_sequence_switches_levels() -> None:
    seq = StartupSequence(levels=(1.0, 0.0), period=2, n_samples=5)
    assert [seq.manual_output(t) for t in range(6)] == [1.0, 1.0, 0.0, 0.0, 1.0, None]
    with pytest.raises(ValueError, match='levels'):
        StartupSequence(n_samples=3)


def test_apply_changes_parses_polynomials_and_names_unknown_settings() -> None:
    cfg = apply_changes(GPCConfig(), {'C_c': '1-0.8q^-1', 'n2': 7})
    assert cfg.C_c.tolist() == [1.0, -0.8] and cfg.n2 == 7
    with pytest.raises(ValueError, match='n3'):
        apply_changes(GPCConfig(), {'n3': 1})
    with pytest.raises(ValueError, match='n2'):
        apply_changes(GPCConfig(), {'n2': 0})  # the config's own validation


def _loop(seed: int) -> ClosedLoop:
    plant = make_plant('C', noise_std=0.05, seed=seed)
    estimator = RecursiveEstimator(EstimatorConfig(na=1, nb=0, C_e=(1.0, -1.8, 0.81), trace=0.02))
    controller = GPCController(GPCConfig(n2=10, C_c=np.array([1.0, -0.8])))
    return ClosedLoop(
        plant, controller, estimator=estimator,
        startup=StartupSequence(levels=(1.0, 0.0), period=5, n_samples=25),
    )  # fmt: skip


SCHEDULE = Schedule(
    300,
    setpoints=((0, 0.0), (100, 1.0), (200, 0.0)),
    events=(Event(150, 'controller', {'n2': 15}),),
)


def test_a_seeded_run_is_reproducible_and_another_seed_differs() -> None:
    a, b, c = _loop(1).run(SCHEDULE), _loop(1).run(SCHEDULE), _loop(2).run(SCHEDULE)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.u, b.u)
    assert not np.array_equal(a.y, c.y)


def test_startup_then_closed_loop_and_events_take_effect_at_their_sample() -> None:
    loop = _loop(1)
    rec = loop.run(SCHEDULE)
    assert rec.u[:25].tolist() == [1.0] * 5 + [0.0] * 5 + [1.0] * 5 + [0.0] * 5 + [1.0] * 5
    assert loop.controller.config.n2 == 15
    assert len(rec.theta) == SCHEDULE.n_samples and all(rec.accepted[1:])
    # the estimate has the right gain sign and the loop tracks the setpoint
    A, B = rec.theta[-1]
    assert sum(B) / sum(A) > 0
    assert abs(np.mean(rec.y[170:200]) - 1.0) < 0.1


def test_block_names_are_checked() -> None:
    loop = _loop(1)
    with pytest.raises(ValueError, match='supervisor'):
        loop.apply_event(Event(0, 'supervisor', {'x': 1}))
    with pytest.raises(ValueError, match='model'):
        ClosedLoop(
            make_plant('A'), GPCController(GPCConfig()),
            estimator=RecursiveEstimator(EstimatorConfig()), model=(np.ones(1), np.ones(1)),
        )  # fmt: skip

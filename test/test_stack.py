"""gpc_ros.scenario.stack and gpc_ros.core.settings: params files -> the cores, without ROS."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gpc_ros.control.gpc import GPCConfig
from gpc_ros.core.settings import apply_values, current_values, field_specs, parse_event
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.plant import LivePlant, PlantJournal, build_plant
from gpc_ros.scenario.stack import build_stack, controller_config, run_in_process

PARAMS = Path(__file__).resolve().parents[1] / 'params'


def test_load_params_file_merges_star_and_flattens(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text(
        '/**:\n  ros__parameters:\n    sample_time_s: 8.0\n'
        '/plant:\n  ros__parameters:\n    plant: stirred_tank\n'
        'controller:\n  ros__parameters:\n    limits: {u_max: 100.0}\n'
        '    sample_time_s: 4.0\n'
    )
    params = load_params_file(path)
    assert params['plant'] == {'sample_time_s': 8.0, 'plant': 'stirred_tank'}
    assert params['controller'] == {'sample_time_s': 4.0, 'limits.u_max': 100.0}
    assert params['/**'] == {'sample_time_s': 8.0}


def test_c_e_is_polynomial_text_and_round_trips() -> None:
    specs, _ = field_specs(EstimatorConfig())
    assert specs['C_e'].kind == 'poly_tuple'
    config = apply_values(EstimatorConfig(), {'C_e': '(1 - 0.8q^-1)^2'})
    assert config.C_e == pytest.approx((1.0, -1.6, 0.64), abs=1e-15)
    again = apply_values(EstimatorConfig(), {'C_e': current_values(config)['C_e']})
    assert again.C_e == config.C_e


def test_nested_and_optional_fields() -> None:
    config = apply_values(GPCConfig(), {'limits.u_max': 100.0, 'lam_rel': float('nan')})
    assert config.limits.u_max == 100.0
    assert config.lam_rel is None
    assert '_P_bar' not in field_specs(controller_config({'controller_type': 'pp'}))[0]


@pytest.mark.parametrize(
    ('values', 'words'),
    [
        ({'n2': 0}, ('n2', '0')),
        ({'C_c': '1 - 1.5q^-1'}, ('C_c',)),
        ({'no_such': 1.0}, ('no_such',)),
    ],
)
def test_invalid_values_name_the_parameter(values: dict[str, object], words: tuple[str]) -> None:
    with pytest.raises(ValueError, match=words[0]) as info:
        apply_values(GPCConfig(), values)
    assert all(w in str(info.value) for w in words)


def test_strict_types_follow_rclpy() -> None:
    with pytest.raises(ValueError, match='lam'):
        apply_values(GPCConfig(), {'lam': 1}, strict=True)


def test_parse_event() -> None:
    assert parse_event('750.0 plant inlet_flow_cm3_s 66.0') == (
        750.0,
        'plant',
        'inlet_flow_cm3_s',
        66.0,
    )
    assert parse_event("10 controller C_c '1 - 0.9q^-1'")[3] == '1 - 0.9q^-1'
    with pytest.raises(ValueError, match='TIME_S'):
        parse_event('soon plant x 1')


def test_live_plant_changes_only_what_it_can() -> None:
    plant = build_plant({'plant': 'stirred_tank'})
    plant.retune(apply_values(plant.config, {'inlet_flow_cm3_s': 66.0}))
    assert plant.inner.inlet_flow_cm3_s == 66.0
    with pytest.raises(ValueError, match='time_constant_s'):
        plant.retune(apply_values(plant.config, {'time_constant_s': 30.0}))


@pytest.mark.parametrize('path', sorted(PARAMS.glob('*.yaml')), ids=lambda p: p.stem)
def test_every_params_file_builds_and_runs(path: Path) -> None:
    params = load_params_file(path)
    params['scenario']['duration_s'] = 60 * build_stack(params).sample_time_s
    record = run_in_process(build_stack(params))
    assert record.y.size == 60
    assert np.all(np.isfinite(record.u)) and np.all(np.isfinite(record.y))
    again = run_in_process(build_stack(params))
    np.testing.assert_array_equal(again.u, record.u)  # deterministic for a seed


def test_inconsistent_sample_time_is_rejected() -> None:
    params = load_params_file(PARAMS / 'pid_comparison.yaml')
    params['controller']['sample_time_s'] = 1.0
    with pytest.raises(ValueError, match='sample_time_s'):
        build_stack(params)


def test_event_to_unknown_node_is_rejected() -> None:
    params = load_params_file(PARAMS / 'pid_comparison.yaml')
    params['scenario']['events'] = ['8.0 estimator trace 1.0']
    with pytest.raises(ValueError, match='estimator'):
        build_stack(params)


# -- measurement parameters and the plant journal ----------------------------------------------
def _tank(**extra: object) -> dict[str, object]:
    return {'plant': 'stirred_tank', 'seed': 5, **extra}


def test_build_plant_takes_fault_and_screen_parameters() -> None:
    plant = build_plant(_tank(**{'screen.enabled': True, 'screen.y_max': 30.0}))
    assert plant.measurement.screen.enabled and plant.measurement.screen.y_max == 30.0
    sample = plant.reset()
    assert set(sample.signals) >= {'y_raw', 'y_rejected', 'fault'}
    with pytest.raises(ValueError, match=r'fault\.mode'):
        build_plant(_tank(**{'fault.mode': 'melted'}))
    with pytest.raises(ValueError, match=r'screen\.y_min'):
        build_plant(_tank(**{'screen.y_min': 5.0, 'screen.y_max': 1.0}))


def test_plant_events_set_faults_in_process() -> None:
    """A ``fault.*`` event corrupts the readings from the next sample, as on the node."""
    params = load_params_file(PARAMS / 'demo_stirred_tank.yaml')
    params['scenario'].update(
        duration_s=40 * 8.0, events=['80.0 plant fault.samples 2', '80.0 plant fault.mode nan']
    )
    stack = build_stack(params)
    rec = run_in_process(stack)
    assert [t for t, m in stack.plant.events] == [11, 12]
    assert np.isnan(rec.y[11]) and np.isnan(rec.y[12]) and np.all(np.isfinite(rec.y[13:]))
    assert rec.u[11] == rec.u[10] and rec.u[12] == rec.u[10]  # held on the NaN


def _drive(plant: LivePlant, n: int, journal: PlantJournal | None) -> list[float]:
    """``n`` steps of a fixed input sequence with a settings change and a fault half-way."""
    ys = []
    for t in range(n):
        if t == n // 2:
            changes = {'inlet_flow_cm3_s': 7.5, 'fault.mode': 'offset', 'fault.value': 3.0}
            plant.apply_changes(changes)
            if journal is not None:
                journal.changed(changes)
        u = 40.0 + 10.0 * math.sin(0.3 * t)
        ys.append(plant.step(u).y)
        if journal is not None:
            journal.stepped(u)
            journal.published(t + 1)
    return ys


def test_journal_replay_gives_the_state_bit_for_bit(tmp_path: Path) -> None:
    """A plant rebuilt from its journal continues exactly as the one that was never stopped
    (noise, a settings change and an injected fault included)."""
    journal = PlantJournal(tmp_path / 'j')
    first = build_plant(_tank())
    first.reset()
    ys = _drive(first, 30, journal)
    journal.close()
    twin = build_plant(_tank())
    state = PlantJournal(tmp_path / 'j').replay(twin)
    assert (state.steps, state.published, state.u) == (30, 30, 40.0 + 10.0 * math.sin(0.3 * 29))
    assert state.last.y == ys[-1]
    assert twin.config.inlet_flow_cm3_s == 7.5 and twin.measurement.fault.mode == 'offset'
    for u in (33.0, 47.0, 52.0):
        assert twin.step(u).y == first.step(u).y


def test_journal_resume_holds_the_sample_whose_u_was_lost(tmp_path: Path) -> None:
    path = tmp_path / 'j'
    journal = PlantJournal(path)
    journal.stepped(42.0)
    journal.published(1)  # sample 1 is out: the dead node may have had u(1)
    journal.close()
    plant = build_plant(_tank())
    resume = PlantJournal(path).resume(plant)
    assert (resume.first_sample, resume.held_sample, resume.u_held) == (2, 1, 42.0)
    assert path.read_text().splitlines()[-1] == '{"u":42.0}'  # the hold is journaled
    # a node killed between a step and its publication: that sample was never seen
    with path.open('a') as f:
        f.write('{"u":41.0}\n{"p":')  # a partial last line
    resume = PlantJournal(path).resume(build_plant(_tank()))
    assert (resume.first_sample, resume.held_sample, resume.u_held) == (3, None, 41.0)


def test_journal_fresh_and_corrupt(tmp_path: Path) -> None:
    resume = PlantJournal(tmp_path / 'none').resume(build_plant(_tank()))
    assert (resume.first_sample, resume.replayed, resume.held_sample) == (0, 0, None)
    path = tmp_path / 'bad'
    path.write_text('{"u":1.0}\nnot json\n{"u":2.0}\n')
    with pytest.raises(ValueError, match=r'bad:2: not a journal record'):
        PlantJournal(path).replay(build_plant(_tank()))

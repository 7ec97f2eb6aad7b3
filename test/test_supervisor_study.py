"""The supervisor study (issue 15 item 7): it runs, and its table agrees with the decisions.

Short runs of two plants on two seeds (the full study is ``gpc-ros study supervisor``, its
numbers in docs/supervisor.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpc_ros.cli.main import main
from gpc_ros.control.gpc import design_gpc
from gpc_ros.scenario import study_plants
from gpc_ros.scenario import supervisor_study as study
from gpc_ros.scenario.stack import build_stack
from gpc_ros.sim.analysis import closed_loop_poles

PLANTS = ('A', 'stirred_tank_deflector')
SEEDS = 2
N_SAMPLES = 300


@pytest.fixture(scope='module')
def rows() -> list[study.PlantRow]:
    result, wall = study.run_study(PLANTS, SEEDS, n_samples=N_SAMPLES, workers=1)
    assert wall > 0.0
    return result


def test_open_loop_tau63_of_process_a_is_its_time_constant() -> None:
    # Process A: 1/(10 s + 1) at T_s = 1 s (ZOH): the continuous step crosses 63 % at 9.94 s
    # (1 - e^-0.994 = 0.63); the discrete one, interpolated between samples, just below that
    tau = study_plants.open_loop_tau63_s('A')
    assert 9.5 < tau <= 10.0 + 1e-9


def test_the_stirred_tank_tau63_is_near_its_nominal_time_constant() -> None:
    # StirredTankConfig.time_constant_s = 48 s, plus the thermocouple's transport delay
    tau = study_plants.open_loop_tau63_s('stirred_tank_deflector')
    assert 40.0 < tau < 70.0


def test_the_rows_count_what_the_decisions_say(rows: list[study.PlantRow]) -> None:
    assert [r.plant for r in rows] == list(PLANTS)
    for row in rows:
        assert row.n == SEEDS
        assert [s.seed for s in row.seeds] == list(range(SEEDS))
        for s in row.seeds:
            alarms = sum(d.kind == 'instability' for d in s.decisions)
            assert s.alarms == alarms
            stable = s.nominal_max_pole < 1.0 and not s.fixed_diverged
            assert s.false_alarms == (alarms if stable else 0)
            assert s.out_of_reach == tuple(
                d.reason for d in s.decisions if d.kind == 'servo' and 'out of reach' in d.reason
            )
            assert s.variance_reported == any(
                d.kind == 'regulatory' and 'out of reach' in d.reason for d in s.decisions
            )
            assert s.tau_met == (abs(s.tau_end_s - s.tau_target_s) <= 0.2 * s.tau_target_s)
            assert s.variance_met == (
                abs(s.variance_end - s.variance_target) <= 0.2 * s.variance_target
            )
            assert math.isfinite(s.variance_target)
            assert s.variance_target > 0.0
            assert np.isfinite([s.iae, s.iae_fixed, s.var_u, s.var_u_fixed]).all()
        assert row.false_alarms == sum(s.false_alarms for s in row.seeds)
        assert row.tau_met == sum(s.tau_met for s in row.seeds)
        assert row.tau_outside_reported == sum(
            (not s.tau_in_range) and bool(s.out_of_reach) for s in row.seeds
        )


def test_the_nominal_loop_is_the_initial_design_on_the_true_model(
    rows: list[study.PlantRow],
) -> None:
    stack = build_stack(study_plants.study_params('A', 0))
    A, B = stack.plant.true_model(0)
    law = design_gpc(A, B, stack.controller.config).law
    expected = float(np.max(np.abs(closed_loop_poles(law, A, B))))
    assert rows[0].seeds[0].nominal_max_pole == pytest.approx(expected, abs=1e-12)
    assert expected < 1.0


def test_the_table_has_its_columns_and_the_counts(rows: list[study.PlantRow]) -> None:
    text = study.format_table(rows)
    lines = text.splitlines()
    header = [c.strip() for c in lines[0].strip('|').split('|')]
    assert header == list(study.COLUMNS)
    for row, line in zip(rows, lines[2 : 2 + len(rows)], strict=True):
        cells = [c.strip() for c in line.strip('|').split('|')]
        assert len(cells) == len(study.COLUMNS)
        cell = dict(zip(study.COLUMNS, cells, strict=True))
        assert cell['plant'] == row.plant
        alarms = sum(s.alarms for s in row.seeds)
        assert cell['alarms: false / all'] == (
            f'{row.false_alarms} / {alarms} ({sum(s.false_alarms > 0 for s in row.seeds)}/'
            f'{sum(s.alarms > 0 for s in row.seeds)} seeds)'
        )
        assert cell['τ63 met'] == f'{sum(s.tau_met for s in row.seeds)}/{SEEDS}'
        assert cell['S_u² met'] == f'{sum(s.variance_met for s in row.seeds)}/{SEEDS}'
        outside = sum(not s.tau_in_range for s in row.seeds)
        reported = sum(not s.tau_in_range and bool(s.out_of_reach) for s in row.seeds)
        assert cell['outside range: reported'] == f'{reported}/{outside}'
        beyond = sum(not s.tau_reachable for s in row.seeds)
        beyond_reported = sum(not s.tau_reachable and bool(s.out_of_reach) for s in row.seeds)
        assert cell['unreachable: reported'] == f'{beyond_reported}/{beyond}'
        pinned = [s for s in row.seeds if s.variance_pinned]
        assert cell['c1 pinned: reported'] == (
            f'{sum(s.variance_reported for s in pinned)}/{len(pinned)}'
        )
        # a variance target out of c1's reach is said so (the regulatory out-of-reach)
        assert all(s.variance_reported for s in pinned), [s.seed for s in pinned]
    total = sum(r.false_alarms for r in rows)
    assert f'false alarms: {total} (goal 0)' in text


def test_bad_settings_name_the_setting() -> None:
    with pytest.raises(ValueError, match='plant: not in the study'):
        study_plants.study_params('Z', 0)
    with pytest.raises(ValueError, match='workers: 1 or 2'):
        study.run_study(('A',), 1, workers=3)
    with pytest.raises(ValueError, match='n_samples'):
        study.run_study(('A',), 1, n_samples=50)


def test_the_command_line_rejects_an_unknown_plant(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['study', 'supervisor', '--plants', 'Z']) == 2
    assert '--plants' in capsys.readouterr().err

"""Issue 15 item 7: the wall time of the supervisor study (``gpc-ros study supervisor``).

``make bench`` runs the study on one noise seed of every plant (the full study runs 10); the
baseline is the same runs with the supervisor disabled (the fixed controller), in the same
2-worker pool, so the ratio is the share of the study's time that is not the supervisor and
the study's own analysis. The full study's wall time is printed by the command and quoted in
docs/supervisor.md.
"""

from __future__ import annotations

import multiprocessing
import time

from gpc_ros.scenario.stack import build_stack, run_in_process
from gpc_ros.scenario.study_plants import PLANTS, study_params
from gpc_ros.scenario.supervisor_study import run_study

Row = dict[str, object]


def _fixed_run(plant: str) -> None:
    run_in_process(build_stack(study_params(plant, 0)))


def run() -> list[Row]:
    start = time.perf_counter()
    with multiprocessing.get_context('spawn').Pool(2) as pool:
        pool.map(_fixed_run, PLANTS)
    baseline = time.perf_counter() - start
    _, wall = run_study(PLANTS, 1, workers=2)
    return [
        {
            'name': f'supervisor study, {len(PLANTS)} plants x 1 seed (2 workers)',
            'value': wall,
            'unit': 's',
            'baseline': baseline,
            'baseline_name': 'the fixed-controller runs alone (supervisor disabled)',
            'goal': 'the 10-seed study in minutes',
        }
    ]

"""The final pole of Figure 10.9 (PP on the stirred tank) per servo measurement, over seeds.

``params/supervisor_10_9.yaml`` in process, the supervisor's ``overshoot_method`` set to each
step measure (:mod:`gpc_ros.supervision.step_response`); ``--estimator thesis`` drops the
estimator remedy of issue 15 item 4 and sets the monitor floors of
``params/supervisor_10_4.yaml``. Prints, per measure, the median [min, max] over the seeds of
the final p1 (in force at the end of the run), of the median p1 the tuner set in the last
third, and of the median τ63 it measured there (capped at the servo window). The numbers of
docs/supervisor.md ("One overshoot")::

    .venv/bin/python -m benchmarks.pole_10_9 --seeds 10
    .venv/bin/python -m benchmarks.pole_10_9 --seeds 10 --estimator thesis
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process
from gpc_ros.supervision.step_response import STEP_MEASURES

SCENARIO = Path(__file__).resolve().parents[1] / 'params' / 'supervisor_10_9.yaml'


def one_run(measure: str, seed: int, *, thesis_estimator: bool) -> dict[str, float]:
    """Final p1, median p1 and median τ63 of the last third of one run."""
    params: dict[str, Any] = load_params_file(SCENARIO)
    params['plant']['seed'] = seed
    params['supervisor']['overshoot_method'] = measure
    if thesis_estimator:
        for key in ('stable_radius', 'forgetting_min', 'setpoint_factor'):
            params['estimator'].pop(key, None)
        params['supervisor']['error_floor'] = 1.0
        params['supervisor']['du_floor'] = 5.0
    stack = build_stack(params)
    start = -float(np.asarray(stack.controller.config.P)[1])  # p1 of P = 1 - p1 q^-1
    run_in_process(stack)
    sup = stack.supervisor
    assert sup is not None
    n = stack.schedule.n_samples
    p1 = [
        (d.sample, -float(np.asarray(d.changes['P'])[1]))
        for d in sup.decisions
        if 'P' in d.changes
    ]
    final = p1[-1][1] if p1 else start
    last = [v for k, v in p1 if k >= 2 * n // 3]
    cap = sup.config.window * sup.config.sample_time_s
    rise = [min(m.rise_time_s, cap) for m in sup.servo_measurements if m.sample >= 2 * n // 3]
    return {
        'final p1': final,
        'p1, last third': float(np.median(last)) if last else final,
        'τ63 last third [s]': float(np.median(rise)) if rise else float('nan'),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=10, help='seeds 0..N-1 (default 10)')
    parser.add_argument('--estimator', choices=('demo', 'thesis'), default='demo')
    args = parser.parse_args()
    for measure in STEP_MEASURES:
        runs = [
            one_run(measure, s, thesis_estimator=args.estimator == 'thesis')
            for s in range(args.seeds)
        ]
        cells = []
        for key in runs[0]:
            v = np.array([r[key] for r in runs])
            cells.append(f'{key} {np.median(v):.3f} [{v.min():.3f}, {v.max():.3f}]')
        print(f'{measure:5}', ' | '.join(cells))


if __name__ == '__main__':
    main()

"""The default demo is the thesis' Figure 10.7 run (issue 15 item 6), in process, 10 seeds.

``params/demo_stirred_tank.yaml`` (what ``make demo`` runs) through :func:`run_in_process`,
as ``gpc-ros run demo_stirred_tank --in-process`` does, with the plant noise seeds 0-9. Each
seed is judged on its own, not by a median over seeds.

Measured (loaded machine, commit of this file): τ63 median of the last third 28.2-32.8 s on
every seed; no monitor decision on any seed; no valve end-to-end move after 1000 s; b0 within
a factor 2 of its median in 88-99.9 % of the samples after 1000 s (seeds 9 and 2 lowest);
S_u² median of the last third 0.27-0.46 (c1 near its 0.95 clamp); largest step-segment IAE
1.5-2.2 times the median segment's.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process

DEMO = Path(__file__).resolve().parents[1] / 'params' / 'demo_stirred_tank.yaml'
SEEDS = tuple(range(10))
RISE_TARGET_S, VARIANCE_TARGET = 30.0, 0.25
VALVE_SPAN = 100.0


@dataclass(frozen=True)
class Seed:
    kinds: tuple[str, ...]
    rise_s: tuple[float, ...]  # servo windows of the last third, capped at the window
    variance: tuple[float, ...]  # regulatory periods of the last third
    b0_within_2: float  # fraction of samples after 1000 s with b0 within x2 of its median
    valve_flips: int  # |Δu| > 90 % of the valve span after 1000 s
    iae_ratio: float  # largest step-segment IAE / median step-segment IAE, after 1000 s


@functools.cache
def run(seed: int) -> Seed:
    params = load_params_file(DEMO)
    params['plant']['seed'] = seed
    stack = build_stack(params)
    rec = run_in_process(stack)
    sup = stack.supervisor
    assert sup is not None
    ts, n = rec.sample_time_s, rec.y.size
    k0, last = int(1000.0 / ts), 2 * n // 3
    b0 = np.array([theta[1][0] for theta in rec.theta])[k0:]
    median = float(np.median(b0))
    cap = sup.config.window * ts
    w = rec.w
    starts = [0, *(int(i) for i in np.flatnonzero(np.diff(w)) + 1), n]
    iae = [
        float(np.sum(np.abs(w[a:b] - rec.y[a:b])) * ts)
        for a, b in itertools.pairwise(starts)
        if a >= k0
    ]
    return Seed(
        kinds=tuple(d.kind for d in sup.decisions),
        rise_s=tuple(min(m.rise_time_s, cap) for m in sup.servo_measurements if m.sample >= last),
        variance=tuple(v for t, v in sup.variance_measurements if t >= last),
        b0_within_2=float(np.mean((b0 > median / 2) & (b0 < 2 * median))),
        valve_flips=int(np.sum(np.abs(np.diff(rec.u[k0:])) > 0.9 * VALVE_SPAN)),
        iae_ratio=max(iae) / float(np.median(iae)),
    )


@pytest.mark.parametrize('seed', SEEDS)
def test_no_instability_alarm_and_the_rise_time_target_met(seed: int) -> None:
    result = run(seed)
    assert not {'instability', 'detune', 'alarm', 'backup'} & set(result.kinds)
    assert 'servo' in result.kinds and 'regulatory' in result.kinds  # the tuner worked
    assert np.median(result.rise_s) == pytest.approx(RISE_TARGET_S, rel=0.2)
    assert result.valve_flips == 0


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason='issue 15 targets not met on every seed: b0 within x2 of its median in 88-99.9 % of '
    'the samples (>= 95 % on 3 of 10 seeds); S_u² medians 0.27-0.46 against 0.25 ± 20 % (3 of '
    '10 within, c1 near its 0.95 clamp); largest step IAE over 2x the median step on 4 of 10',
)
def test_the_remaining_targets_of_issue_15_on_every_seed() -> None:
    for seed in SEEDS:
        result = run(seed)
        assert result.b0_within_2 >= 0.95, seed
        assert np.median(result.variance) == pytest.approx(VARIANCE_TARGET, rel=0.2), seed
        assert result.iae_ratio <= 2.0, seed

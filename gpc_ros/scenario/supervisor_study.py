"""The supervisor study (issue 15 item 7): the performance supervisor on every simulated plant.

Each plant runs twice per noise seed, in process (:func:`gpc_ros.scenario.stack.run_in_process`):
the **fixed** controller (the initial self-tuning GPC Output Horizon left untuned: the same run
with the supervisor disabled) and the **supervised** one (the supervisor with its default
settings, :class:`gpc_ros.supervision.config.SupervisorConfig`, and two targets derived from the
plant). The targets:

- **τ63**: the open-loop time constant, the first 63 % crossing of a noise-free open-loop step
  of the plant model (:func:`open_loop_tau63_s`), dead time included, measured as the supervisor
  measures a setpoint response (the step acts on ``y(1)``). The linear processes step their true
  model ``q^-1 B/A`` (the time-varying Process C: its first segment); the stirred tank and the
  tanks step the simulation itself, noise-free, 5 % (2 % for the tanks) of valve from their
  initial operating point. Process D is open-loop unstable and has no 63 % point: its target is
  the time constant ``-T_s/ln|z|`` of its unstable pole.
- **variance**: :data:`VARIANCE_FACTOR` times the mean S_u² (10.3.3, as the supervisor measures
  it) of the first regulatory period that ends at or after the tuner's ``start_sample``, in the
  fixed run of the same seed. The two runs are identical until the supervisor first acts, so
  this is the first regulatory period of the supervised run; S_u² is measured by a supervisor
  that only observes (objectives ``'none'``, no monitor) fed with the fixed run's ``w, y, u``.
  The factor asks for half the initial design's control activity: a target the regulatory knob
  c1 has to move for.

Counted per plant over the seeds (:class:`PlantRow`):

- **false alarms**: instability decisions (detections and failed recoveries, each followed by a
  detune, backup or alarm decision) on a loop whose nominal closed loop was stable: the initial
  GPC settings designed on the true plant model and closed on it (:func:`nominal_poles`, the
  roots of ``T A Δ + q^-1 B S``, 5.1.2), stable when every root lies inside the unit circle (on
  every segment for the time-varying Process C), and whose fixed run stayed bounded (an
  adaptive loop can diverge whatever its nominal design: :data:`DIVERGENCE_FACTOR`; an alarm
  there is a true one). The stirred tank and the tanks have no linear
  true model: theirs is a least-squares ARX (2, 3) fit to a noise-free open-loop test of steps
  around the operating point (:func:`fitted_model`).
- **targets met**: the median of the last :data:`END_MEASUREMENTS` measurements (τ63 capped at
  the servo window, as the tuner caps it; S_u² of the last regulatory periods) within
  ±:data:`MET_TOLERANCE` of the target.
- **out of reach**: a τ63 target outside the OH range of the true model
  (:func:`gpc_ros.supervision.reach.oh_range`: lowest admissible N2 to the clamp) is
  unreachable; reported when the run has a ``target out of reach`` decision, whose reachable end
  the table gives beside the true model's. The variance target's reach is not judged (the
  supervisor judges only the OH servo knob's range, docs/supervisor.md).
- **IAE and var(u)**: over the second half of the run, medians over the seeds, supervised
  beside fixed.

ROS-free; imports the scenario stack, the simulated plants, the analysis and the supervision.
"""

from __future__ import annotations

import math
import multiprocessing
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gpc_ros.scenario.stack import build_stack, run_in_process, supervisor_config
from gpc_ros.scenario.study_plants import (
    PLANTS,
    Scenario,
    nominal_poles,
    open_loop_tau63_s,
    study_params,
    true_models,
)
from gpc_ros.sim.simulator import Record
from gpc_ros.supervision import reach
from gpc_ros.supervision.supervisor import Decision, Supervisor

__all__ = [
    'PlantRow',
    'SeedResult',
    'format_table',
    'run_study',
]

VARIANCE_FACTOR = 0.5
"""The variance target: this times the first regulatory period's S_u² of the initial design."""

MET_TOLERANCE = 0.2
"""A target is met when the end measurement is within this fraction of it (±20 %)."""

END_MEASUREMENTS = 3
"""The end measurement: the median of this many last measurements."""

DIVERGENCE_FACTOR = 10.0
"""A run diverged when |w - y| exceeded this many times the setpoint range."""

ALARM_KINDS = ('instability',)
"""Decision kinds counted as an alarm: a detection or a failed recovery (each is followed by
its ``detune``, ``backup`` or ``alarm`` decision, not counted twice)."""


# ------------------------------------------------------------------------------------------
# One seed


@dataclass(frozen=True)
class SeedResult:
    """One seed of one plant: the targets, the nominal loop, both runs' measures."""

    plant: str
    seed: int
    tau_target_s: float
    variance_target: float
    nominal_max_pole: float
    alarms: int
    tau_end_s: float
    variance_end: float
    tau_met: bool
    variance_met: bool
    variance_pinned: bool
    variance_reported: bool
    """A regulatory ``target out of reach`` decision (c1 held at a bound) in the run."""
    tau_in_range: bool
    tau_reachable: bool
    true_range_s: tuple[float, float]
    out_of_reach: tuple[str, ...]
    iae: float
    iae_fixed: float
    var_u: float
    var_u_fixed: float
    final_n2: float
    final_c1: float
    decisions: tuple[Decision, ...] = field(repr=False, default=())
    fixed_diverged: bool = False

    @property
    def nominal_stable(self) -> bool:
        return self.nominal_max_pole < 1.0

    @property
    def false_alarms(self) -> int:
        """Alarms on a loop that was stable: nominally, and the fixed run stayed bounded."""
        return self.alarms if self.nominal_stable and not self.fixed_diverged else 0


def _observed_variances(
    params: Scenario, record: Record, controller_config: Any
) -> tuple[tuple[int, float], ...]:
    """S_u² per regulatory period of a run, as a supervisor that only observes measures it."""
    cfg = replace(
        supervisor_config(params['supervisor']),
        servo_objective='none',
        regulatory_objective='none',
        rise_time_target_s=None,
        variance_target=None,
        monitor=False,
    )
    observer = Supervisor(cfg, controller_config)
    for w, y, u in zip(record.w, record.y, record.u, strict=True):
        observer.observe(float(w), float(y), float(u))
    return observer.variance_measurements


def _end(values: Sequence[float]) -> float:
    tail = list(values)[-END_MEASUREMENTS:]
    return float(np.median(tail)) if tail else math.nan


def _met(value: float, target: float) -> bool:
    return math.isfinite(value) and abs(value - target) <= MET_TOLERANCE * target


def _diverged(record: Record) -> bool:
    """The run left all bounds: a non-finite y, or |w - y| above 10 times the setpoint range."""
    w, y = np.asarray(record.w), np.asarray(record.y)
    if not np.all(np.isfinite(y)):
        return True
    span = max(float(np.ptp(w)), 1e-9)
    return bool(np.max(np.abs(w - y)) > DIVERGENCE_FACTOR * span)


def _second_half(record: Record) -> tuple[float, float]:
    n = len(record.y)
    e = np.asarray(record.w[n // 2 :]) - np.asarray(record.y[n // 2 :])
    iae = float(np.sum(np.abs(e)) * record.sample_time_s)
    return iae, float(np.var(np.asarray(record.u_applied[n // 2 :])))


_OUT_OF_REACH_END = re.compile(r'holding N2 at (\S+)')


def run_seed(plant: str, seed: int, n_samples: int | None = None) -> SeedResult:
    """Run the fixed and the supervised loop of ``plant`` on noise seed ``seed``."""
    fixed_params = study_params(plant, seed, n_samples=n_samples)
    fixed = build_stack(fixed_params)
    controller_config = fixed.controller.config
    fixed_record = run_in_process(fixed)
    ts = fixed.sample_time_s
    tau_target = open_loop_tau63_s(plant)
    start = supervisor_config(fixed_params['supervisor']).start_sample
    variances = _observed_variances(fixed_params, fixed_record, controller_config)
    first = next((v for k, v in variances if k >= start), math.nan)
    var_target = VARIANCE_FACTOR * first

    params = study_params(plant, seed, n_samples=n_samples, targets=(tau_target, var_target))
    stack = build_stack(params)
    record = run_in_process(stack)
    sup = stack.supervisor
    if sup is None:  # pragma: no cover - enabled above
        msg = 'supervisor: the supervised run has none'
        raise RuntimeError(msg)
    cfg = sup.config
    window_s = cfg.window * ts
    rises = [
        min(m.rise_time_s, window_s) if math.isfinite(m.rise_time_s) else window_s
        for m in sup.servo_measurements
    ]
    var_end = _end([v for _, v in sup.variance_measurements])
    tau_end = _end(rises)

    models = true_models(plant)
    max_pole = max(float(np.max(nominal_poles(controller_config, A, B))) for A, B in models)
    A_end, B_end = models[-1]
    span = reach.oh_range(A_end, B_end, controller_config, cfg.n2_bounds, ts)
    true_range = (math.nan, math.nan) if span is None else (span.fast_rise_s, span.slowest_rise_s)
    in_range = span is not None and true_range[0] <= tau_target <= true_range[1]
    tol = 1.0 + MET_TOLERANCE
    reachable = span is not None and true_range[0] / tol <= tau_target <= true_range[1] * tol
    decisions = sup.decisions
    iae, var_u = _second_half(record)
    iae_fixed, var_u_fixed = _second_half(fixed_record)
    state = sup.state
    c_lo, c_hi = cfg.c1_bounds
    pinned = (state.c1 <= c_lo + 1e-6 and var_end < var_target) or (
        state.c1 >= c_hi - 1e-6 and var_end > var_target
    )
    return SeedResult(
        plant=plant,
        seed=seed,
        tau_target_s=tau_target,
        variance_target=var_target,
        nominal_max_pole=max_pole,
        alarms=sum(d.kind in ALARM_KINDS for d in decisions),
        tau_end_s=tau_end,
        variance_end=var_end,
        tau_met=_met(tau_end, tau_target),
        variance_met=_met(var_end, var_target),
        variance_pinned=pinned and not _met(var_end, var_target),
        variance_reported=any(
            d.kind == 'regulatory' and 'out of reach' in d.reason for d in decisions
        ),
        tau_in_range=in_range,
        tau_reachable=reachable,
        true_range_s=true_range,
        out_of_reach=tuple(
            d.reason for d in decisions if d.kind == 'servo' and 'out of reach' in d.reason
        ),
        iae=iae,
        iae_fixed=iae_fixed,
        var_u=var_u,
        var_u_fixed=var_u_fixed,
        final_n2=state.servo_knob,
        final_c1=state.c1,
        decisions=decisions,
        fixed_diverged=_diverged(fixed_record),
    )


def _run_job(job: tuple[str, int, int | None]) -> SeedResult:
    return run_seed(*job)


# ------------------------------------------------------------------------------------------
# The table


@dataclass(frozen=True)
class PlantRow:
    """One plant over its seeds (the table row)."""

    plant: str
    seeds: tuple[SeedResult, ...]

    @property
    def n(self) -> int:
        return len(self.seeds)

    @property
    def nominal_stable(self) -> bool:
        return all(s.nominal_stable for s in self.seeds)

    @property
    def false_alarms(self) -> int:
        return sum(s.false_alarms for s in self.seeds)

    @property
    def alarms(self) -> int:
        return sum(s.alarms for s in self.seeds)

    @property
    def seeds_with_alarm(self) -> int:
        return sum(s.alarms > 0 for s in self.seeds)

    @property
    def seeds_with_false_alarm(self) -> int:
        return sum(s.false_alarms > 0 for s in self.seeds)

    @property
    def tau_met(self) -> int:
        return sum(s.tau_met for s in self.seeds)

    @property
    def variance_met(self) -> int:
        return sum(s.variance_met for s in self.seeds)

    @property
    def tau_outside(self) -> int:
        """τ63 targets outside the OH range of the true model."""
        return sum(not s.tau_in_range for s in self.seeds)

    @property
    def tau_outside_reported(self) -> int:
        return sum(not s.tau_in_range and bool(s.out_of_reach) for s in self.seeds)

    @property
    def tau_unreachable(self) -> int:
        """τ63 targets no N2 meets within ±20 % on the true model (beyond the widened range)."""
        return sum(not s.tau_reachable for s in self.seeds)

    @property
    def tau_unreachable_reported(self) -> int:
        return sum(not s.tau_reachable and bool(s.out_of_reach) for s in self.seeds)

    @property
    def variance_pinned(self) -> int:
        return sum(s.variance_pinned for s in self.seeds)

    @property
    def variance_pinned_reported(self) -> int:
        return sum(s.variance_pinned and s.variance_reported for s in self.seeds)

    @property
    def reachable_met(self) -> tuple[int, int]:
        """(targets met, reachable targets): τ63 targets within ±20 % of the true model's OH
        range, and variance targets that did not end with c1 pinned at a bound."""
        met = sum(s.tau_met for s in self.seeds if s.tau_reachable)
        met += sum(s.variance_met for s in self.seeds if not s.variance_pinned)
        n = sum(s.tau_reachable for s in self.seeds)
        return met, n + sum(not s.variance_pinned for s in self.seeds)

    def median(self, name: str) -> float:
        return float(np.median([getattr(s, name) for s in self.seeds]))


def _reported_end(row: PlantRow) -> str:
    ends = {
        m.group(1)
        for s in row.seeds
        for reason in s.out_of_reach
        if (m := _OUT_OF_REACH_END.search(reason)) is not None
    }
    return 'N2 ' + '/'.join(sorted(ends, key=float)) if ends else '-'


COLUMNS: tuple[str, ...] = (
    'plant',
    'largest nominal pole',
    'alarms: false / all',
    'τ63 target s',
    'OH τ63 range s',
    'τ63 end s',
    'τ63 met',
    'outside range: reported',
    'unreachable: reported',
    'held at',
    'S_u² target',
    'S_u² end',
    'S_u² met',
    'c1 pinned',
    'c1 pinned: reported',
    'IAE sup / fixed',
    'var(u) sup / fixed',
)
"""The table's columns (:func:`format_table`): the nominal closed loop's largest pole (median
over seeds), instability decisions on a nominally stable loop (seeds with one), the τ63 target,
the OH range on the true model (fast end to slowest), the end τ63 (median over seeds), targets
met, τ63 targets outside the range with an ``out of reach`` decision, those no N2 meets within
±20 % (beyond the range widened by the tolerance) with one, the N2 the decisions held,
the variance target, its end, met, runs that ended with c1 at a bound and S_u² beyond the
target (a variance target out of c1's reach), those with a regulatory ``target out of reach``
decision, IAE and var(u) of the second half, medians."""


def table_rows(rows: Sequence[PlantRow]) -> list[list[str]]:
    """The cells of the table, one list per plant, in :data:`COLUMNS` order."""
    out = []
    for row in rows:
        fast, slow = row.seeds[0].true_range_s
        out.append(
            [
                row.plant,
                f'{row.median("nominal_max_pole"):.3f}',
                f'{row.false_alarms} / {row.alarms} ({row.seeds_with_false_alarm}/'
                f'{row.seeds_with_alarm} seeds)',
                f'{row.seeds[0].tau_target_s:.3g}',
                f'{fast:.3g}-{slow:.3g}',
                f'{row.median("tau_end_s"):.3g}',
                f'{row.tau_met}/{row.n}',
                f'{row.tau_outside_reported}/{row.tau_outside}',
                f'{row.tau_unreachable_reported}/{row.tau_unreachable}',
                _reported_end(row),
                f'{row.median("variance_target"):.3g}',
                f'{row.median("variance_end"):.3g}',
                f'{row.variance_met}/{row.n}',
                f'{row.variance_pinned}/{row.n}',
                f'{row.variance_pinned_reported}/{row.variance_pinned}',
                f'{row.median("iae"):.3g} / {row.median("iae_fixed"):.3g}',
                f'{row.median("var_u"):.3g} / {row.median("var_u_fixed"):.3g}',
            ]
        )
    return out


def format_table(rows: Sequence[PlantRow]) -> str:
    """The study's table (Markdown) and the goal line of issue 15."""
    lines = ['| ' + ' | '.join(COLUMNS) + ' |', '|' + '---|' * len(COLUMNS)]
    lines += ['| ' + ' | '.join(cells) + ' |' for cells in table_rows(rows)]
    false_alarms = sum(r.false_alarms for r in rows)
    met = sum(r.reachable_met[0] for r in rows)
    reachable = sum(r.reachable_met[1] for r in rows)
    outside = sum(r.tau_outside for r in rows)
    reported = sum(r.tau_outside_reported for r in rows)
    unreachable = sum(r.tau_unreachable for r in rows)
    unreachable_reported = sum(r.tau_unreachable_reported for r in rows)
    pinned = sum(r.variance_pinned for r in rows)
    pinned_reported = sum(r.variance_pinned_reported for r in rows)
    share = f'{met / reachable:.0%}' if reachable else 'n/a'
    lines += [
        '',
        f'false alarms: {false_alarms} (goal 0); reachable targets met within '
        f'±{MET_TOLERANCE:.0%}: {met}/{reachable} = {share} (goal >= 90 %); unreachable τ63 '
        f'targets reported: {unreachable_reported}/{unreachable} (goal all; outside the OH '
        f'range: {reported}/{outside}); variance targets out of the reach of c1 reported: '
        f'{pinned_reported}/{pinned}',
    ]
    return '\n'.join(lines)


def run_study(
    plants: Sequence[str] = PLANTS,
    seeds: int = 10,
    *,
    n_samples: int | None = None,
    workers: int = 2,
    progress: Callable[[SeedResult], None] | None = None,
) -> tuple[list[PlantRow], float]:
    """Run every plant on seeds ``0..seeds-1``; returns the rows and the wall time (s).

    Raises
    ------
    ValueError
        For an unknown plant, ``seeds`` below 1 or ``workers`` not 1 or 2.
    """
    for plant in plants:
        study_params(plant, 0, n_samples=n_samples)  # validates the plant and n_samples
    if seeds < 1:
        msg = f'seeds: at least 1, got {seeds!r}'
        raise ValueError(msg)
    if workers not in (1, 2):
        msg = f'workers: 1 or 2 (the machine has 2 cores), got {workers!r}'
        raise ValueError(msg)
    jobs = [(p, s, n_samples) for p in plants for s in range(seeds)]
    start = time.perf_counter()
    results: list[SeedResult] = []
    if workers == 1:
        for job in jobs:
            results.append(_run_job(job))
            if progress:
                progress(results[-1])
    else:
        with multiprocessing.get_context('spawn').Pool(workers) as pool:
            for result in pool.imap_unordered(_run_job, jobs):
                results.append(result)
                if progress:
                    progress(result)
    wall = time.perf_counter() - start
    rows = [
        PlantRow(p, tuple(sorted((r for r in results if r.plant == p), key=lambda r: r.seed)))
        for p in plants
    ]
    return rows, wall

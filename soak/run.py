"""``make soak``: the long checks of issue 7, with a progress display, a table and JSON.

Two parts, each sized by environment variables so that a short version can be checked:

1. **In-process** (``GPC_SOAK_SAMPLES``, default 2,000,000; ``GPC_SOAK_SEGMENT``, 20,000;
   ``GPC_SOAK_WORKERS``, 2): self-tuning GPC on every simulated plant (the linear processes
   A-F and the time-varying Process C of chapter 5, the stirred tank heater, the interacting
   tanks; :mod:`soak.plants`), in segments of ``GPC_SOAK_SEGMENT`` samples with a new noise seed
   each, spread over worker processes. Every y, u, u_applied and estimate is checked for a
   non-finite value; the table gives per plant the samples, the non-finite count, max |y|,
   max |u|, the segments whose |y| passed 1e6 (a loop that lost control: finite, but
   diverging), the share of accepted estimates and the speed. The time-varying Process C runs in
   segments of its Table 5.4 schedule (600 samples, :data:`soak.plants.SEGMENT_CAPS`): its last
   segment (from sample 450) is open-loop unstable (pole e^(1/3) = 1.3956) with a step response
   that starts the wrong way. Under the |u| <= 20 actuator of the soak, the self-tuner's
   transient after the switch can push the state out of the set any |u| <= 20 input can hold
   (:func:`soak.plants.escape_sample`, an exact test); from then on |y| grows as 1.3956^t (up to
   about 1e22 in the remaining 150 samples, finite: float64 would need about 2,100). The run
   asserts that every diverged segment had escaped first (``diverged_unexplained`` = 0), and
   runs the same loop with |u| <= 1e4 (``C_time_varying_wide``), where no segment may diverge;
   no other plant may pass 1e6.
2. **Real time** (``GPC_SOAK_REALTIME_S``, default 1200 s of wall clock; 0 skips it;
   ``GPC_SOAK_RATE_HZ``, 10): ``gpc-ros run`` of the demo scenario with ``--realtime`` at
   ``GPC_SOAK_RATE_HZ`` samples per second (``lockstep.realtime_scale = Ts * rate``). While it
   runs, the resident set size (``VmRSS`` of ``/proc/PID/status``) of every node process is
   sampled every ``GPC_SOAK_RSS_PERIOD_S`` (5 s); afterwards the bag gives the samples on the
   clock and the plant's final statistics and the controller's late-input warnings. A sample
   is **missed** when it is not on the clock or the plant stepped it with u held
   (``held_samples``); samples whose u came in time but an acknowledgement (estimator,
   scenario, supervisor) after the step are counted apart (``late_acks``), as are the late
   messages dropped (``dropped_inputs``). The RSS slope of each node is a least-squares line over
   the second half of the run (after the start-up allocations), in kB per minute.

Results go to ``GPC_SOAK_OUT`` (default ``soak/results.json``). The exit code is 1 when a
non-finite value was seen, a segment diverged that should not have (any plant but the
time-varying Process C, or that one without escaping first) or a real-time sample was missed,
else 0.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

from soak.plants import (
    PARAMS,
    PLANTS,
    SEGMENT_CAPS,
    U_LIMIT,
    WIDE,
    WIDE_U_LIMIT,
    escape_sample,
    soak_params,
)

DIVERGED = 1e6
"""|y| beyond this: a segment whose loop lost control (finite, but growing)."""

ROOT = Path(__file__).resolve().parents[1]


def _env_int(name: str, default: int) -> int:
    text = os.environ.get(name, str(default))
    try:
        value = int(float(text))
    except ValueError:
        print(f'soak: error: {name} must be a number, got {text!r}', file=sys.stderr)
        raise SystemExit(2) from None
    if value < 0:
        print(f'soak: error: {name} must be >= 0, got {text!r}', file=sys.stderr)
        raise SystemExit(2)
    return value


# -- part 1: in-process ---------------------------------------------------------------------
@dataclass
class SegmentResult:
    """What one in-process segment produced."""

    plant: str
    seed: int
    samples: int
    non_finite: int
    max_abs_y: float
    max_abs_u: float
    accepted: int
    estimates: int
    seconds: float
    first_non_finite: str = ''
    escaped_at: int = -1
    """Time-varying Process C: the first sample from which no admissible input could keep y
    bounded (:func:`soak.plants.escape_sample`); -1: never (or another plant)."""
    growth_rate: float = math.nan
    """|y| growth per sample over the last 50 samples of a diverged segment."""


def run_segment(job: tuple[str, int, int]) -> SegmentResult:
    """Run one segment ``(plant, n_samples, seed)`` in this process and check every value."""
    from gpc_ros.scenario.stack import build_stack, run_in_process  # noqa: PLC0415  (worker import)

    plant, n, seed = job
    start = time.perf_counter()
    rec = run_in_process(build_stack(soak_params(plant, n, seed)))
    seconds = time.perf_counter() - start
    arrays = {'y': rec.y, 'u': rec.u, 'u_applied': rec.u_applied}
    if rec.theta:
        arrays['theta'] = np.array([(*a, *b) for a, b in rec.theta], dtype=float)
    bad = {name: int(np.size(a) - np.count_nonzero(np.isfinite(a))) for name, a in arrays.items()}
    first = ''
    for name, values in arrays.items():
        if bad[name]:
            index = int(np.argmin(np.isfinite(values).reshape(len(values), -1).all(axis=1)))
            first = f'{name} at sample {index}'
            break
    escaped = -1
    if plant in ('C_time_varying', WIDE):
        limit = WIDE_U_LIMIT if plant == WIDE else U_LIMIT
        escaped = escape_sample(rec.y, rec.u_applied, limit)
    growth = math.nan
    if np.nanmax(np.abs(rec.y)) > DIVERGED and rec.y.size > 51:
        growth = float((abs(rec.y[-1]) / abs(rec.y[-51])) ** (1 / 50))
    y, u = rec.y[np.isfinite(rec.y)], rec.u[np.isfinite(rec.u)]
    return SegmentResult(
        plant=plant,
        seed=seed,
        samples=n,
        non_finite=sum(bad.values()),
        max_abs_y=float(np.max(np.abs(y))) if y.size else math.nan,
        max_abs_u=float(np.max(np.abs(u))) if u.size else math.nan,
        accepted=int(sum(rec.accepted)),
        estimates=len(rec.accepted),
        seconds=seconds,
        first_non_finite=first,
        escaped_at=escaped,
        growth_rate=growth,
    )


def segment_jobs(total: int, segment: int) -> list[tuple[str, int, int]]:
    """Split ``total`` samples over the plants into segments of at most ``segment``."""
    per_plant = math.ceil(total / len(PLANTS))
    jobs: list[tuple[str, int, int]] = []
    for plant in PLANTS:
        left, seed = per_plant, 1
        size = min(segment, SEGMENT_CAPS.get(plant, segment))
        while left > 0:
            n = min(size, left)
            jobs.append((plant, n, seed))
            left -= n
            seed += 1
    return jobs


def in_process_part(total: int, segment: int, workers: int) -> dict[str, Any]:
    """Part 1: run every segment, print the per-plant table, return the figures."""
    jobs = segment_jobs(total, segment)
    results: list[SegmentResult] = []
    start = time.perf_counter()
    ctx = multiprocessing.get_context('spawn')
    with (
        ctx.Pool(max(1, workers)) as pool,
        tqdm(total=sum(n for _, n, _ in jobs), unit='sample', unit_scale=True) as bar,
    ):
        for result in pool.imap_unordered(run_segment, jobs):
            results.append(result)
            bar.update(result.samples)
            bar.set_postfix(non_finite=sum(r.non_finite for r in results))
    wall = time.perf_counter() - start
    table: dict[str, dict[str, Any]] = {}
    for plant in PLANTS:
        rows = [r for r in results if r.plant == plant]
        samples = sum(r.samples for r in rows)
        table[plant] = {
            'samples': samples,
            'segments': len(rows),
            'non_finite': sum(r.non_finite for r in rows),
            'max_abs_y': max(r.max_abs_y for r in rows),
            'max_abs_u': max(r.max_abs_u for r in rows),
            'segments_beyond_1e6': sum(r.max_abs_y > DIVERGED for r in rows),
            # a diverged segment is explained when its state had left the set an admissible
            # input can hold (the actuator limit against an unstable process), not otherwise
            'segments_escaped': sum(r.escaped_at >= 0 for r in rows),
            'diverged_unexplained': sum(r.max_abs_y > DIVERGED and r.escaped_at < 0 for r in rows),
            'growth_rate_max': max(
                (r.growth_rate for r in rows if math.isfinite(r.growth_rate)), default=math.nan
            ),
            'accepted_share': sum(r.accepted for r in rows)
            / max(1, sum(r.estimates for r in rows)),
            'samples_per_s': samples / max(1e-9, sum(r.seconds for r in rows)),
            'first_non_finite': [
                f'seed {r.seed}: {r.first_non_finite}' for r in rows if r.first_non_finite
            ],
        }
    print('\nin-process self-tuning GPC soak')
    print(
        f'{"plant":<21}{"samples":>10}{"non-finite":>12}{"max|y|":>10}{"max|u|":>10}'
        f'{">1e6":>6}{"unexpl.":>8}{"accepted":>10}{"samples/s":>11}'
    )
    for plant, row in table.items():
        print(
            f'{plant:<21}{row["samples"]:>10}{row["non_finite"]:>12}{row["max_abs_y"]:>10.3g}'
            f'{row["max_abs_u"]:>10.3g}{row["segments_beyond_1e6"]:>6}'
            f'{row["diverged_unexplained"]:>8}{row["accepted_share"]:>10.4f}'
            f'{row["samples_per_s"]:>11.0f}'
        )
    total_samples = sum(r['samples'] for r in table.values())
    non_finite = sum(r['non_finite'] for r in table.values())
    print(
        f'total: {total_samples} samples, {non_finite} non-finite values, {wall:.0f} s wall, '
        f'{workers} workers'
    )
    # Only the time-varying Process C under the |u| <= 20 actuator may diverge, and only after
    # its state left the recoverable set; with the wide actuator no segment may.
    bounded_ok = all(
        row['segments_beyond_1e6'] == 0
        for plant, row in table.items()
        if plant != 'C_time_varying'
    )
    explained_ok = all(row['diverged_unexplained'] == 0 for row in table.values())
    print(
        f'diverged segments: {sum(r["segments_beyond_1e6"] for r in table.values())}, '
        f'unexplained {sum(r["diverged_unexplained"] for r in table.values())}; '
        f'every other plant bounded: {bounded_ok}'
    )
    return {
        'samples': total_samples,
        'non_finite': non_finite,
        'bounded_ok': bounded_ok,
        'explained_ok': explained_ok,
        'wall_s': wall,
        'workers': workers,
        'segment': segment,
        'plants': table,
    }


# -- part 2: real time ----------------------------------------------------------------------
@dataclass
class RssTrace:
    """VmRSS samples (kB) of one node process."""

    name: str
    pid: int
    times_s: list[float] = field(default_factory=list)
    rss_kb: list[int] = field(default_factory=list)

    def slope_kb_per_min(self) -> float:
        """Least-squares slope over the second half of the samples (kB/min)."""
        t = np.array(self.times_s)
        r = np.array(self.rss_kb, dtype=float)
        keep = t >= t[-1] / 2.0 if t.size else t.astype(bool)
        if np.count_nonzero(keep) < 3:
            return math.nan
        slope = np.polyfit(t[keep], r[keep], 1)[0]
        return float(slope * 60.0)


def _children(pid: int) -> Iterator[int]:
    """Every descendant of ``pid`` (``/proc/PID/task/*/children``)."""
    stack = [pid]
    while stack:
        parent = stack.pop()
        for task in Path(f'/proc/{parent}/task').glob('*'):
            try:
                text = (task / 'children').read_text()
            except OSError:
                continue
            for child in text.split():
                stack.append(int(child))
                yield int(child)


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _node_name(pid: int) -> str:
    try:
        args = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except OSError:
        return ''
    for arg in args:
        text = arg.decode(errors='replace')
        if text.startswith('gpc_ros.nodes.') or text.endswith('_node'):
            return text.rsplit('.', 1)[-1]
        if '/gpc_ros/nodes/' in text:
            return Path(text).stem
    return Path(args[0].decode(errors='replace')).name if args and args[0] else ''


def realtime_part(wall_s: float, rate_hz: float, rss_period_s: float, out: Path) -> dict[str, Any]:
    """Part 2: the demo stack on the wall clock, RSS of every node, the bag's statistics."""
    params = yaml.safe_load((PARAMS / 'demo_stirred_tank.yaml').read_text(encoding='utf-8'))
    ts = float(params['/**']['ros__parameters']['sample_time_s'])
    n_samples = round(wall_s * rate_hz)
    plant = params['plant']['ros__parameters']
    plant['lockstep.realtime_scale'] = ts * rate_hz
    workdir = Path(tempfile.mkdtemp(prefix='gpc_soak_'))
    scenario = workdir / 'soak_realtime.yaml'
    scenario.write_text(yaml.safe_dump(params, sort_keys=False), encoding='utf-8')
    bag = out.parent / f'soak_realtime-{time.strftime("%Y%m%d-%H%M%S")}'
    cmd = [
        str(Path(sys.executable).parent / 'gpc-ros'),
        'run',
        str(scenario),
        '--realtime',
        '--duration',
        repr(n_samples * ts),
        '--out',
        str(bag),
        '--quiet',
    ]
    print(f'\nreal time: {n_samples} samples at {rate_hz:g} Hz ({wall_s:.0f} s): {" ".join(cmd)}')
    log = (workdir / 'run.log').open('wb')
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    traces: dict[int, RssTrace] = {}
    start = time.monotonic()
    with tqdm(total=round(wall_s), unit='s') as bar:
        while proc.poll() is None:
            now = time.monotonic() - start
            for pid in _children(proc.pid):
                rss = _rss_kb(pid)
                if rss is None:
                    continue
                trace = traces.setdefault(pid, RssTrace(_node_name(pid), pid))
                trace.times_s.append(now)
                trace.rss_kb.append(rss)
            bar.n = min(round(now), bar.total)
            bar.refresh()
            time.sleep(rss_period_s)
    log.close()
    output = (workdir / 'run.log').read_text(errors='replace')
    result: dict[str, Any] = {
        'exit_code': proc.returncode,
        'samples_requested': n_samples,
        'rate_hz': rate_hz,
        'wall_s': time.monotonic() - start,
        'bag': str(bag),
        'log_tail': output[-2000:],
    }
    result.update(_bag_figures(bag, n_samples))
    nodes = {}
    for trace in traces.values():
        if len(trace.rss_kb) < 3 or not trace.name:
            continue
        nodes[f'{trace.name} ({trace.pid})'] = {
            'rss_start_kb': trace.rss_kb[0],
            'rss_end_kb': trace.rss_kb[-1],
            'rss_max_kb': max(trace.rss_kb),
            'slope_kb_per_min': trace.slope_kb_per_min(),
            'samples': len(trace.rss_kb),
        }
    result['rss'] = nodes
    print(f'{"process":<32}{"RSS start":>11}{"RSS end":>11}{"max":>11}{"slope kB/min":>14}')
    for name, row in nodes.items():
        print(
            f'{name:<32}{row["rss_start_kb"]:>11}{row["rss_end_kb"]:>11}'
            f'{row["rss_max_kb"]:>11}{row["slope_kb_per_min"]:>14.2f}'
        )
    print(
        f'exit {proc.returncode}; clock samples in the bag {result.get("clock_samples")}, '
        f'missed {result.get("missed_samples")} (u held {result.get("held_samples")}), '
        f'late acknowledgements {result.get("late_acks")}, late messages dropped '
        f'{result.get("dropped_inputs")}, controller late ticks '
        f'{result.get("controller_late_ticks")}'
    )
    return result


def _bag_figures(bag: Path, n_samples: int) -> dict[str, Any]:
    """Samples on the clock and the plant's final statistics from the bag."""
    from gpc_ros.bag.io import read_bag  # noqa: PLC0415

    try:
        data = read_bag(bag)
    except Exception as exc:  # a missing or unreadable bag is a result, not a crash
        return {'bag_error': f'{type(exc).__name__}: {exc}', 'missed_samples': None}
    figures: dict[str, Any] = {'clock_samples': data.n_samples}
    late = 0
    final: Mapping[str, str] = {}
    if '/diagnostics' in data:
        for msg in data.series('/diagnostics').values:
            for status in msg.status:
                keys = {kv.key: kv.value for kv in status.values}
                if status.message.startswith('finished'):
                    final = keys
                elif 'late' in keys:
                    late += 1
    figures['final_statistics'] = dict(final)
    figures['timeouts'] = int(final.get('timeouts', -1)) if final else None
    figures['controller_late_ticks'] = late
    # Missed: a sample not stepped (a gap on the clock) or stepped with u held (the plant's
    # held_samples). A sample whose u was on time but an acknowledgement (estimator,
    # scenario, supervisor) came after the step is counted apart (late_acks); without the
    # final report every sample is missed.
    missed = n_samples + 1 - data.n_samples
    missed += int(final['held_samples']) if final else n_samples
    figures['held_samples'] = int(final['held_samples']) if final else None
    figures['late_acks'] = int(final['late_acks']) if final else None
    figures['dropped_inputs'] = int(final['dropped_inputs']) if final else None
    figures['missed_samples'] = missed
    return figures


def main() -> int:
    """``make soak``: part 1, part 2, the JSON; exit 1 on a non-finite value or a miss."""
    total = _env_int('GPC_SOAK_SAMPLES', 2_000_000)
    segment = max(1, _env_int('GPC_SOAK_SEGMENT', 20_000))
    workers = max(1, _env_int('GPC_SOAK_WORKERS', 2))
    wall_s = float(_env_int('GPC_SOAK_REALTIME_S', 1200))
    rate = float(_env_int('GPC_SOAK_RATE_HZ', 10)) or 10.0
    rss_period = float(os.environ.get('GPC_SOAK_RSS_PERIOD_S', '5'))
    out = Path(os.environ.get('GPC_SOAK_OUT', str(ROOT / 'soak' / 'results.json')))
    results: dict[str, Any] = {'date': time.strftime('%Y-%m-%d %H:%M:%S %Z')}
    ok = True
    if total:
        part = in_process_part(total, segment, workers)
        results['in_process'] = part
        ok = ok and part['non_finite'] == 0 and part['bounded_ok'] and part['explained_ok']
    if wall_s:
        part = realtime_part(wall_s, rate, rss_period, out)
        results['realtime'] = part
        ok = ok and part.get('missed_samples') == 0 and part['exit_code'] == 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2, default=_json_default) + '\n', encoding='utf-8')
    print(f'\nresults: {out}')
    return 0 if ok else 1


def _json_default(value: object) -> object:
    if isinstance(value, SegmentResult):
        return asdict(value)
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


if __name__ == '__main__':
    sys.exit(main())

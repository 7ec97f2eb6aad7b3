"""``make bench``: print a table and write benchmarks/results/bench.json.

Every figure stands beside a baseline measured in the same run; quote medians and ratios
(the machine is noisy and has 2 cores).
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SUITES = (
    'benchmarks.bench_control',
    'benchmarks.bench_constrained',
    'benchmarks.bench_sim',
    'benchmarks.bench_stack',
    'benchmarks.bench_bag',
    'benchmarks.bench_study',
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--only', help='run only suites whose name contains this')
    parser.add_argument('--out', type=Path, default=ROOT / 'benchmarks' / 'results' / 'bench.json')
    args = parser.parse_args()
    rows: list[dict[str, object]] = []
    for suite in SUITES:
        if args.only and args.only not in suite:
            continue
        print(f'running {suite} ...', file=sys.stderr, flush=True)
        rows.extend(importlib.import_module(suite).run())
    print(f'\n{"benchmark":58} {"value":>12} {"baseline":>12} {"ratio":>7}  goal')
    print('(ratio = how many times better than the baseline measured in the same run)')
    for r in rows:
        value, base = float(r['value']), float(r['baseline'])  # type: ignore[arg-type]
        # ratio > 1 means ours is better: faster for times, more for rates (unit '.../s')
        if str(r['unit']).endswith('/s'):
            ratio = value / base if base else float('nan')
        else:
            ratio = base / value if value else float('nan')
        r['ratio'] = ratio
        print(
            f'{r["name"]:58} {value:10.3g} {r["unit"]!s:>1} {base:10.3g}   {ratio:6.2f}x  '
            f'{r["goal"]}  (baseline: {r["baseline_name"]})'
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        'python': platform.python_version(),
        'machine': platform.machine(),
        'time': time.strftime('%Y-%m-%dT%H:%M:%S'),
    }
    args.out.write_text(json.dumps({'meta': meta, 'results': rows}, indent=2))
    print(f'\nwrote {args.out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())

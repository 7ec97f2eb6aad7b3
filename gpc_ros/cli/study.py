"""``gpc-ros study supervisor``: the performance supervisor on every simulated plant (issue 15).

Runs :mod:`gpc_ros.scenario.supervisor_study` (the fixed and the supervised loop of each plant
on noise seeds 0..N-1, in process, at most 2 worker processes) and prints its table; the
definitions of the targets and of every column are in that module and in docs/supervisor.md.

Examples
--------
The full study (about 10 plants x 10 seeds, minutes)::

    gpc-ros study supervisor

Two plants, two seeds, short runs::

    gpc-ros study supervisor --plants A stirred_tank --seeds 2 --samples 400
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from gpc_ros.cli.main import UsageError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        'study',
        help='studies over plants and noise seeds (supervisor)',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    studies = parser.add_subparsers(dest='study', metavar='STUDY', required=True)
    p = studies.add_parser(
        'supervisor',
        help='the performance supervisor on every plant: alarms, targets met, reach, IAE',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument('--plants', nargs='+', default=None, help='plants (default: all of the study)')
    p.add_argument('--seeds', type=int, default=10, help='noise seeds 0..N-1 (default 10)')
    p.add_argument(
        '--samples', type=int, default=None, help="samples per run (default: each plant's own)"
    )
    p.add_argument('--workers', type=int, default=2, help='worker processes, 1 or 2 (default 2)')
    p.add_argument('--quiet', action='store_true', help='no progress line per seed')
    p.set_defaults(func=run_supervisor)


def run_supervisor(args: argparse.Namespace) -> int:
    from gpc_ros.scenario import study_plants  # noqa: PLC0415 - SciPy on demand
    from gpc_ros.scenario import supervisor_study as study  # noqa: PLC0415

    plants = tuple(args.plants) if args.plants else study_plants.PLANTS
    unknown = [p for p in plants if p not in study_plants.PLANTS]
    if unknown:
        msg = f'--plants: not in the study: {unknown}; plants: {", ".join(study_plants.PLANTS)}'
        raise UsageError(msg)

    def progress(r: study.SeedResult) -> None:
        print(
            f'{r.plant} seed {r.seed}: {r.alarms} alarms, τ63 {r.tau_end_s:.3g} s '
            f'(target {r.tau_target_s:.3g}), S_u² {r.variance_end:.3g} '
            f'(target {r.variance_target:.3g})',
            file=sys.stderr,
            flush=True,
        )

    rows, wall = study.run_study(
        plants,
        args.seeds,
        n_samples=args.samples,
        workers=args.workers,
        progress=None if args.quiet else progress,
    )
    print(study.format_table(rows))
    print(f'\nwall time {wall:.1f} s ({len(plants)} plants x {args.seeds} seeds)')
    return 0

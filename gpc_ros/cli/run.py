"""``gpc-ros run [SCENARIO]``: run a scenario on the node stack, record a bag, print the results.

SCENARIO is a params file or the name of one in ``params/`` (the repository's, the current
directory's, or ``share/gpc_ros/params`` of an installed package found through the ament index).

Examples
--------
Every node in its own process, lock-step (as fast as the loop goes), a plot at the end::

    gpc-ros run demo_stirred_tank --plot bags/demo.png

All nodes in one process; on the wall clock; or without ROS, through the in-process loop::

    gpc-ros run demo_stirred_tank --single-process
    gpc-ros run demo_stirred_tank --realtime
    gpc-ros run demo_stirred_tank --in-process --out bags/offline

The bag (``--out``, default ``bags/<scenario>-<time>``; an existing path is an error) is a
rosbag2 Jazzy bag (metadata version 9, MCAP storage). The results table is computed from the
bag (:mod:`gpc_ros.sim.metrics`). Exit codes: 0 done, 1 a node failed, 2 bad input, 130
interrupted (Ctrl-C: every node is stopped and the bag is closed and readable).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import math
import os
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from gpc_ros.cli.main import UsageError

_HELP = 'run a scenario on the node stack, record a bag and print the results'
DEFAULT_SCENARIO = 'demo_stirred_tank'
_BAR_FORMAT = '{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]'
_PACKAGE_ROOT = Path(__file__).resolve().parents[1]
_NO_RCLPY = 'rclpy is not installed (pip install .[ros]); use --in-process to run without ROS'


def register(subparsers: Any) -> None:
    """Add ``run`` to the ``gpc-ros`` parser."""
    parser = subparsers.add_parser(
        'run',
        help=_HELP,
        description=_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='exit codes: 0 done, 1 a node failed, 2 bad input, 130 interrupted',
    )
    parser.add_argument(
        'scenario',
        nargs='?',
        default=DEFAULT_SCENARIO,
        help=f'params file or scenario name in params/ (default {DEFAULT_SCENARIO})',
    )
    parser.add_argument('--out', type=Path, help='bag directory (default bags/<scenario>-<time>)')
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        '--single-process', action='store_true', help='host every node in this one process'
    )
    mode.add_argument(
        '--in-process',
        action='store_true',
        help='no ROS: the same scenario through the in-process loop, into the same bag format',
    )
    parser.add_argument(
        '--realtime', action='store_true', help='run on the wall clock (lockstep.mode realtime)'
    )
    parser.add_argument(
        '--realtime-scale',
        type=float,
        metavar='X',
        help='with --realtime (implied): samples run X times faster than Ts '
        '(lockstep.realtime_scale; default 1)',
    )
    parser.add_argument(
        '--domain-id',
        default=None,
        help="ROS_DOMAIN_ID, or 'free': one no other gpc-ros run uses (default: the "
        "environment's ROS_DOMAIN_ID if set, else 'free')",
    )
    parser.add_argument(
        '--nodes',
        metavar='NAME,...',
        help='start only these nodes (e.g. plant,recorder); the others run on another machine '
        '(same scenario and --domain-id); the side with the recorder prints the results',
    )
    parser.add_argument(
        '--duration', type=float, metavar='SECONDS', help='override the scenario duration_s'
    )
    parser.add_argument('--plot', metavar='FILE.png', help='output, setpoint and control plot')
    parser.add_argument('--quiet', action='store_true', help='no progress display')
    parser.set_defaults(func=run)


# -- scenario -------------------------------------------------------------------------------
def _share_params_dir() -> Path | None:
    if not os.environ.get('AMENT_PREFIX_PATH'):
        return None
    try:
        from ament_index_python.packages import (  # noqa: PLC0415
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory('gpc_ros')) / 'params'
    except (PackageNotFoundError, ValueError, LookupError):
        return None


def scenario_dirs() -> list[Path]:
    """Where scenario names are looked up, in order."""
    dirs = [Path.cwd() / 'params', _PACKAGE_ROOT / 'params']
    share = _share_params_dir()
    if share is not None:
        dirs.append(share)
    unique: list[Path] = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in {u.resolve() for u in unique}:
            unique.append(d)
    return unique


def find_scenario(scenario: str) -> Path:
    """The params file of ``scenario`` (a path, or a name in :func:`scenario_dirs`)."""
    as_path = Path(scenario)
    if as_path.is_file():
        return as_path.resolve()
    if (as_path.suffix in ('.yaml', '.yml') or os.sep in scenario) and not as_path.exists():
        msg = f'scenario file {scenario} does not exist'
        raise UsageError(msg)
    name = as_path.name if as_path.suffix not in ('.yaml', '.yml') else as_path.stem
    dirs = scenario_dirs()
    for d in dirs:
        for candidate in (d / f'{name}.yaml', d / f'{name}.yml'):
            if candidate.is_file():
                return candidate.resolve()
    known = sorted({p.stem for d in dirs for p in d.glob('*.y*ml')})
    where = ', '.join(str(d) for d in dirs) or 'no params/ folder found'
    msg = f'unknown scenario {scenario!r} (looked in {where}; known: {", ".join(known) or "none"})'
    raise UsageError(msg)


def apply_duration(params: dict[str, dict[str, Any]], duration_s: float) -> None:
    """Override the run length: ``scenario.duration_s`` (and the plant's ``max_samples``)."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        msg = f'--duration: must be positive, got {duration_s!r}'
        raise UsageError(msg)
    params.setdefault('scenario', {})['duration_s'] = float(duration_s)


def default_bag_path(scenario_file: Path) -> Path:
    stamp = time.strftime('%Y%m%d-%H%M%S')
    return Path('bags') / f'{scenario_file.stem}-{stamp}'


# -- results --------------------------------------------------------------------------------
def results(
    bag: Path, n_samples: int | None = None, breaks: Sequence[int] = ()
) -> tuple[str, bool]:
    """The results table of a bag, and whether the bag has complete samples to plot.

    The cut of ``gpc-ros bag report``: ``n_samples`` cuts the run to the scenario's length (both
    bags hold exactly that many samples; a bag of an older version holds one more); ``breaks``
    start regulatory periods (the scenario's disturbances), so a load step is not counted as the
    overshoot of the setpoint step before it. Rise time and overshoot by the run's supervisor's
    measure (:func:`gpc_ros.bag.report.bag_step_measure`), named in the header. With the
    constrained GPC, the table has its active-limit and QP-fallback counts per segment
    (``controller/diagnostics``).
    """
    from gpc_ros.bag.io import BagError, read_bag  # noqa: PLC0415
    from gpc_ros.bag.report import (  # noqa: PLC0415
        bag_step_measure,
        complete_signals,
        constraint_counts,
        decision_rows,
        run_metrics,
        supervisor_targets,
    )
    from gpc_ros.sim.metrics import format_table, target_verdicts  # noqa: PLC0415

    topics = ['y', 'u', 'setpoint', 'controller/diagnostics']
    topics += ['supervisor/decision', 'supervisor/performance']  # decisions, S_u²
    try:
        # A run that failed before sample 0 leaves a bag that may not read as one.
        data = read_bag(bag, topics=topics)
        measure = bag_step_measure(data)
        rows, (k0, k1) = run_metrics(
            data, n_samples=n_samples, breaks=breaks, step_measure=measure
        )
        complete_signals(data, n_samples)  # a BagError without a complete sample
    except BagError as exc:
        return f'({exc})', False
    targets = supervisor_targets(data, rows)
    table = format_table(rows, measure, constraints=constraint_counts(data, rows), targets=targets)
    if targets is not None:
        decisions = decision_rows(data, k0, k1)
        verdicts = reach_notes(target_verdicts(rows, targets), decisions)
        table += '\n\n' + '\n'.join(verdicts)
        table += '\n\n' + '\n'.join(decision_lines(decisions, bag))
    return table, True


def reach_notes(verdicts: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The target verdicts, each unmet one followed by the supervisor's own word on it when
    its last decision on that loop (servo for τ63, regulatory for S_u²) was that the target is
    out of reach (10.2.2; :mod:`gpc_ros.supervision.reach`)."""
    from gpc_ros.scenario.layouts import parse_decision  # noqa: PLC0415

    last: dict[str, tuple[float, str]] = {}
    for row in rows:
        parts = parse_decision(str(row['decision']))
        if parts is None or parts.kind not in {'servo', 'regulatory'}:
            continue
        if parts.changes or parts.reason.startswith('target out of reach'):
            last[parts.kind] = (float(row['t_s']), parts.reason)
    out = []
    for line in verdicts:
        out.append(line)
        loop = 'servo' if line.startswith('τ63') else 'regulatory'
        t_s, reason = last.get(loop, (math.nan, ''))
        if ': not met' in line and reason.startswith('target out of reach'):
            out.append(f'  the supervisor at {t_s:.5g} s: {reason}')
    return out


DECISIONS_SHOWN = 12
"""At most this many decision lines under the results table (the first and the last ones)."""
REASON_WIDTH = 72
"""A decision's reason is cut to this many characters in the results table."""


def decision_lines(rows: Sequence[Mapping[str, Any]], bag: Path) -> list[str]:
    """The supervisor's decisions under the results table: time, what changed, the reason
    (cut to :data:`REASON_WIDTH`); the first and last of more than :data:`DECISIONS_SHOWN`."""
    from gpc_ros.scenario.layouts import parse_decision  # noqa: PLC0415

    if not rows:
        return ['supervisor decisions: none (the supervisor changed nothing)']
    lines = [
        f'supervisor decisions: {len(rows)}',
        f'{"t [s]":>9}  {"changed":<24} reason',
    ]
    shown = list(rows)
    if len(rows) > DECISIONS_SHOWN:
        half = DECISIONS_SHOWN // 2
        shown = [*rows[:half], {}, *rows[-half:]]
    for row in shown:
        if not row:
            lines.append(f'{"...":>9}  {len(rows) - 2 * half} more')
            continue
        parts = parse_decision(str(row['decision']))
        if parts is None:  # an older in-process bag: the changes only
            changed, reason = str(row['decision']), ''
        else:
            changed = ', '.join(f'{k} = {_short(v)}' for k, v in parts.changes.items()) or '-'
            reason = f'{parts.kind}: {parts.reason}'
        if len(reason) > REASON_WIDTH:
            reason = reason[: REASON_WIDTH - 1] + '…'
        lines.append(f'{float(row["t_s"]):>9.5g}  {changed:<24} {reason}')
    lines.append(f'(in full: gpc-ros bag report {bag})')
    return lines


def _short(value: Any) -> str:
    """A changed value as the decision lines print it (numbers to 4 digits)."""
    if isinstance(value, float):
        return f'{value:.4g}'
    if isinstance(value, list | tuple):
        return '[' + ', '.join(_short(v) for v in value) + ']'
    return str(value)


def plot(path: str, bag: Path, title: str) -> None:
    """The output figure of ``gpc-ros bag plot`` (:func:`gpc_ros.bag.plot.output_figure_of_bag`:
    setpoint and output, control, the supervisor's decisions marked, the plant's units)."""
    from gpc_ros.bag.io import read_bag  # noqa: PLC0415
    from gpc_ros.bag.plot import (  # noqa: PLC0415
        FIGURE_TOPICS,
        TimeAxis,
        output_figure_of_bag,
        save_figure,
    )

    data = read_bag(bag, topics=FIGURE_TOPICS['output'])
    save_figure(output_figure_of_bag(data, TimeAxis.of(data), title), path, option='--plot')


# -- progress -------------------------------------------------------------------------------
@contextlib.contextmanager
def progress_bar(total_s: float, *, quiet: bool) -> Iterator[Any]:
    """A tqdm bar of simulated time on stderr (off with ``quiet`` or when not a TTY).

    tqdm is imported at the first update (the launcher calls it once the node processes are
    started), and not at all when the bar is off: its import would delay every node's start.
    """
    bars: list[Any] = []
    disable = quiet or not sys.stderr.isatty()

    def update(sim_time_s: float) -> None:
        if disable:
            return
        if not bars:
            from tqdm import tqdm  # noqa: PLC0415

            bars.append(
                tqdm(
                    total=round(total_s, 6),
                    unit='s',
                    desc='simulated',
                    file=sys.stderr,
                    bar_format=_BAR_FORMAT,
                )
            )
        bar = bars[0]
        value = min(sim_time_s, total_s)
        if value > bar.n:
            bar.update(value - bar.n)

    try:
        yield update
    finally:
        for bar in bars:
            bar.close()


# -- the command ----------------------------------------------------------------------------
def run(args: argparse.Namespace) -> int:
    """``gpc-ros run``; returns the exit code."""
    from gpc_ros.scenario.params_files import load_params_file  # noqa: PLC0415
    from gpc_ros.scenario.stack import build_stack  # noqa: PLC0415

    scenario_file = find_scenario(args.scenario)
    try:
        params = load_params_file(scenario_file)
    except (OSError, ValueError) as exc:
        msg = f'scenario {scenario_file}: {exc}'
        raise UsageError(msg) from None
    overrides: dict[str, dict[str, Any]] = {}
    if args.duration is not None:
        apply_duration(params, args.duration)
        overrides['scenario'] = {'duration_s': float(args.duration)}
    if args.realtime_scale is not None:
        scale = args.realtime_scale
        if not (math.isfinite(scale) and scale > 0.0):
            msg = f'--realtime-scale: must be positive and finite, got {scale!r}'
            raise UsageError(msg)
        args.realtime = True
        overrides.setdefault('plant', {})['lockstep.realtime_scale'] = float(scale)
    stack = build_stack(params)
    bag = Path(args.out) if args.out is not None else default_bag_path(scenario_file)
    if bag.exists():
        msg = f'--out: {bag} exists already; not overwriting (choose a new directory)'
        raise UsageError(msg)
    if args.plot and not str(args.plot).lower().endswith('.png'):
        msg = f'--plot: expected a .png file name, got {args.plot!r}'
        raise UsageError(msg)
    n_samples = stack.schedule.n_samples
    ts = stack.sample_time_s
    external = stack.plant.name == 'external'
    if external and (args.in_process or args.single_process):
        option = '--in-process' if args.in_process else '--single-process'
        msg = (
            f'{option}: not with an outside plant (plant: external, or no plant section in '
            f'{scenario_file}): it runs on the node stack, in real time'
        )
        raise UsageError(msg)
    if external:
        _announce_external(stack, scenario_file)
    if args.in_process:
        if args.nodes is not None:
            msg = '--nodes: not with --in-process (the in-process loop has no nodes)'
            raise UsageError(msg)
        code = _run_in_process(stack, params, bag, scenario_file)
        first_sample = None
    else:
        code, first_sample = _run_stack(args, stack, scenario_file, bag, overrides, n_samples, ts)
        if args.nodes is not None and 'recorder' not in args.nodes.replace(' ', '').split(','):
            if code == 0:
                print(f'gpc-ros run: {args.nodes} done (the bag and results: recorder side)')
            return code
    if not bag.exists():
        print('gpc-ros run: no bag was written', file=sys.stderr)
        return code or 1
    table, complete = results(bag, n_samples, stack.schedule.disturbance_samples())
    print(table)
    print(f'bag: {bag}')
    if first_sample is not None:
        print(f'first sample after {first_sample:.2f} s')
    if args.plot and complete:
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot(args.plot, bag, scenario_file.stem)
        print(f'plot: {args.plot}')
    return code


def _announce_external(stack: Any, scenario_file: Path) -> None:
    """What an outside-plant run does and waits for (docs/outside-plant.md)."""
    duration = stack.params.get('scenario', {}).get('duration_s')
    until = f'for {duration} s' if duration is not None else 'until Ctrl-C'
    print(
        f'gpc-ros run: outside plant ({scenario_file.name}): every node but the plant, in real '
        f'time, Ts = {stack.sample_time_s} s, {until}; your plant publishes std_msgs/Float64 '
        "'y' (and optionally 'u_applied') and applies 'u'",
        file=sys.stderr,
    )


def _run_in_process(
    stack: Any, params: Mapping[str, Mapping[str, Any]], bag: Path, scenario_file: Path
) -> int:
    from gpc_ros.bag.io import run_info_document  # noqa: PLC0415
    from gpc_ros.bag.write import write_record  # noqa: PLC0415
    from gpc_ros.scenario.stack import run_in_process  # noqa: PLC0415

    initial = stack.plant.reset()  # sample 0 as the plant node publishes it
    record = run_in_process(stack)  # resets the plant again: the same run
    bag.parent.mkdir(parents=True, exist_ok=True)
    info = run_info_document(source='in-process', scenario_file=scenario_file)
    write_record(record, bag, params=params, initial=initial, topics=stack.topics, run_info=info)
    return 0


def _run_stack(  # noqa: PLR0917  (a private helper of run)
    args: argparse.Namespace,
    stack: Any,
    scenario_file: Path,
    bag: Path,
    overrides: dict[str, dict[str, Any]],
    n_samples: int,
    ts: float,
) -> tuple[int, float | None]:
    from gpc_ros.nodes import launch_env, launcher, run_plan  # noqa: PLC0415

    # Only looked up here: the launcher imports rclpy once the node processes are started.
    if importlib.util.find_spec('rclpy') is None:
        raise UsageError(_NO_RCLPY)
    plan = run_plan.make_plan(
        stack, scenario_file=scenario_file, bag_path=bag.resolve(), overrides=overrides,
        realtime=args.realtime, nodes=args.nodes,
    )  # fmt: skip
    lease = launch_env.lease_domain(args.domain_id, partial=plan.partial)
    work_dir = Path(tempfile.mkdtemp(prefix='gpc_ros_run_'))
    try:
        with progress_bar(n_samples * ts, quiet=args.quiet) as update:
            result = launcher.run_stack(
                plan,
                domain_id=lease.domain_id,
                work_dir=work_dir,
                single_process=args.single_process,
                on_progress=update,
            )
    except ImportError as exc:  # rclpy found but broken (the [fastrtps] extra missing, ...)
        msg = f'{_NO_RCLPY} ({exc})'
        raise UsageError(msg) from None
    finally:
        lease.release()
    if result.interrupted and plan.external and not result.failures:
        print('gpc-ros run: stopped (Ctrl-C); every node stopped', file=sys.stderr)
        return 0, result.first_sample_s
    if result.interrupted:
        print('gpc-ros run: interrupted; every node stopped', file=sys.stderr)
    for failure in result.failures:
        print(f'gpc-ros run: {failure}', file=sys.stderr)
    if result.failures:
        print(f'gpc-ros run: node logs in {result.log_dir}', file=sys.stderr)
        return 1, result.first_sample_s
    return (130 if result.interrupted else 0), result.first_sample_s

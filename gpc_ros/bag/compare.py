"""``gpc-ros bag compare BAG1 BAG2 ...``: the report's metrics side by side, and an overlay.

Every bag is cut and segmented as by ``gpc-ros bag report`` (its own scenario's length and
plant events, ``--start``/``--end`` alike for all), τ63 and the overshoot by one measure for
all bags (``--step-measure``; default: the measure of the bags' supervisors if they agree,
else ``fit``), named in the metric. Segments are matched by position: row
``segment i`` compares the i-th segment of each bag (the kind and start time are shown, so
bags of different scenarios are visibly not comparable). The ``total`` rows sum IAE, ISE,
ITAE and TV(u) over the segments and give the run's variance of u and of the prediction error.
When a bag is of the constrained GPC, every segment also has its ``active`` row (samples with
at least one active limit) and ``fallback`` row (QP failures; ``-`` for a bag without it).

``--plot FILE.png`` overlays the bags: output and setpoint (top) and control signal
(bottom) against time.

Examples
--------
::

    gpc-ros bag compare bags/gpc bags/pp
    gpc-ros bag compare bags/run1 bags/run2 --markdown --plot compare.png
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpc_ros.bag.command import add_command, add_format_arguments, add_range_arguments, load
from gpc_ros.bag.io import BagError
from gpc_ros.bag.report import (
    REPORT_TOPICS,
    SEGMENT_COLUMNS,
    Report,
    bag_step_measure,
    build_report,
    complete_signals,
    scenario_cut,
)
from gpc_ros.bag.report_text import json_text, markdown_table
from gpc_ros.sim.metrics import step_columns
from gpc_ros.supervision.step_response import DEFAULT_STEP_MEASURE, STEP_MEASURES

HELP = 'report metrics of several bags side by side, and an overlay figure'

METRICS = SEGMENT_COLUMNS[4:]
"""The measures compared: the report's columns from IAE on."""


@dataclass
class Comparison:
    """Rows ``(segment, what, metric, values per bag)``."""

    bags: list[str]
    rows: list[tuple[str, str, str, list[float]]]

    def as_dict(self) -> dict[str, Any]:
        return {
            'bags': self.bags,
            'rows': [
                {'segment': s, 'kind': k, 'metric': m, 'values': v} for s, k, m, v in self.rows
            ],
        }


def _value(report: Report, index: int, key: str) -> float:
    if index >= len(report.segments):
        return math.nan
    return float(getattr(report.segments[index], key))


def _count(report: Report, index: int, which: int) -> float:
    """Active-limit samples (0) or QP fallbacks (1) of a segment; nan without them."""
    if report.constraints is None or index >= len(report.constraints):
        return math.nan
    return float(report.constraints[index][which])


def _segment_label(reports: Sequence[Report], index: int) -> str:
    labels = {
        (r.segments[index].kind, round(r.segments[index].start_s, 9))
        for r in reports
        if index < len(r.segments)
    }
    if len(labels) == 1:
        kind, start = labels.pop()
        return f'{kind} @ {start:g} s'
    return 'differs: ' + ', '.join(f'{k} @ {s:g} s' for k, s in sorted(labels))


def compare(reports: Sequence[Report]) -> Comparison:
    """The side-by-side rows of several reports."""
    rows: list[tuple[str, str, str, list[float]]] = []
    n_segments = max(len(r.segments) for r in reports)
    measures = {r.step_measure for r in reports}
    measure = measures.pop() if len(measures) == 1 else 'mixed'
    named = dict(zip(('overshoot', 'τ63 [s]'), step_columns(measure), strict=True))
    for i in range(n_segments):
        label = _segment_label(reports, i)
        for name, key in METRICS:
            rows.append(
                (str(i), label, named.get(name, name), [_value(r, i, key) for r in reports])
            )
        if any(r.constraints is not None for r in reports):
            for j, name in enumerate(('active', 'fallback')):
                rows.append((str(i), label, name, [_count(r, i, j) for r in reports]))
    for name, key in (
        ('IAE', 'iae'),
        ('ISE', 'ise'),
        ('ITAE', 'itae'),
        ('TV(u)', 'u_total_variation'),
    ):
        rows.append(
            (
                'total',
                'sum over segments',
                name,
                [sum(getattr(s, key) for s in r.segments) for r in reports],
            )
        )
    rows.append(
        (
            'total',
            'run',
            'var(ε)',
            [float(r.estimator.get('prediction_error_variance', math.nan)) for r in reports],
        )
    )
    return Comparison([r.bag for r in reports], rows)


def _fmt(value: float, metric: str) -> str:
    if math.isnan(value):
        return '-'
    return f'{100 * value:.1f} %' if metric.startswith('overshoot') else f'{value:.4g}'


def render(comparison: Comparison, *, markdown: bool = False) -> str:
    names = [f'[{i + 1}]' for i in range(len(comparison.bags))]
    legend = [f'{n} {b}' for n, b in zip(names, comparison.bags, strict=True)]
    if markdown:
        table = markdown_table(
            ['segment', 'kind', 'metric', *names],
            [[s, k, m, *(_fmt(v, m) for v in vs)] for s, k, m, vs in comparison.rows],
        )
        return '\n'.join(['## Comparison', '', *(f'- {x}' for x in legend), '', table])
    width = max(len(k) for _, k, _, _ in comparison.rows)
    header = f'{"segment":>7}  {"kind":<{width}}  {"metric":<10}' + ''.join(
        f' {n:>11}' for n in names
    )
    lines = [*legend, '', header, '-' * len(header)]
    for s, k, m, vs in comparison.rows:
        lines.append(f'{s:>7}  {k:<{width}}  {m:<10}' + ''.join(f' {_fmt(v, m):>11}' for v in vs))
    return '\n'.join(lines)


def overlay_plot(
    path: Path, bags: Sequence[Path], *, start_s: float | None, end_s: float | None
) -> None:
    """Output and setpoint (top), control (bottom) of every bag on one time axis."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415
    from matplotlib.figure import Figure  # noqa: PLC0415

    figure = Figure(figsize=(7.5, 5.0), dpi=100)
    FigureCanvasAgg(figure)
    top, bottom = figure.subplots(2, 1, sharex=True, gridspec_kw={'height_ratios': [3, 2]})
    for i, bag in enumerate(bags):
        data = load(bag, ('y', 'u', 'setpoint'))
        y, w, u = complete_signals(data, scenario_cut(data)[0])
        t = np.arange(y.size) * data.sample_time_s
        keep = np.ones(t.size, dtype=bool)
        if start_s is not None:
            keep &= t >= start_s
        if end_s is not None:
            keep &= t <= end_s
        color = f'C{i % 10}'
        label = f'[{i + 1}] {bag.name}'
        top.plot(t[keep], y[keep], color=color, linewidth=1.0, label=label)
        top.step(t[keep], w[keep], where='post', color=color, linestyle='--', linewidth=0.8)
        bottom.step(t[keep], u[keep], where='post', color=color, linewidth=0.9)
    top.set_ylabel('output y (dashed: setpoint w)')
    top.legend(loc='best', frameon=False, fontsize='small')
    bottom.set_ylabel('control u')
    bottom.set_xlabel('time [s]')
    for ax in (top, bottom):
        ax.tick_params(direction='in', top=True, right=True)
    figure.tight_layout()
    try:
        figure.savefig(path)
    except OSError as exc:
        msg = f'--plot: cannot write {path} ({exc.strerror or exc})'
        raise BagError(msg) from None


def register(subparsers: Any) -> None:
    parser = add_command(subparsers, 'compare', HELP, __doc__)
    parser.add_argument('bags', type=Path, nargs='+', metavar='BAG', help='two or more bags')
    add_range_arguments(parser)
    add_format_arguments(parser)
    parser.add_argument('--plot', type=Path, metavar='FILE.png', help='write an overlay figure')
    parser.add_argument(
        '--step-measure',
        choices=STEP_MEASURES,
        default=None,
        help="rise time and overshoot of every bag: 'fit' or 'peak' (default: the bags' "
        f'supervisors measure if they agree, else {DEFAULT_STEP_MEASURE})',
    )
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if len(args.bags) < 2:
        msg = f'compare: needs at least two bags, got {len(args.bags)}'
        raise BagError(msg)
    if args.plot is not None and args.plot.suffix.lower() != '.png':
        msg = f'--plot: expected a .png file name, got {str(args.plot)!r}'
        raise BagError(msg)
    data = [load(bag, REPORT_TOPICS) for bag in args.bags]
    measure = args.step_measure
    if measure is None:
        measures = {bag_step_measure(d) for d in data}
        measure = measures.pop() if len(measures) == 1 else DEFAULT_STEP_MEASURE
    reports = [
        build_report(d, start_s=args.start, end_s=args.end, step_measure=measure) for d in data
    ]
    comparison = compare(reports)
    if args.json:
        text = json_text(comparison.as_dict())
    else:
        text = render(comparison, markdown=args.markdown)
    sys.stdout.write(text + '\n')
    if args.plot is not None:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        overlay_plot(args.plot, args.bags, start_s=args.start, end_s=args.end)
        print(f'plot: {args.plot}', file=sys.stderr)
    return 0

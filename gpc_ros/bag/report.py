"""``gpc-ros bag report BAG``: the performance of a recorded run (ROS-free).

Per setpoint step and per regulatory period (:mod:`gpc_ros.sim.metrics`: IAE, ISE, ITAE, overshoot,
63 % rise time, 2 % settling time, control variance and total variation), the estimator's
health (prediction-error variance, per segment and overall; the drift of every model
parameter: first, last, last - first, range), the supervisor's decisions
(``/supervisor/decision``) and the tuning history (every ``changed_parameters`` entry of
``/parameter_events``, at the sample it was recorded in, and what differs between the start
and end parameter snapshots).

How the run is cut (the same rules as ``gpc-ros run``'s results table): the scenario's length
``scenario.duration_s / Ts`` (from the parameter snapshot; a bag of an older version, whose
plant also published the sample after its last step, is cut to it) and only complete samples
(``y``, ``u`` and ``setpoint`` all recorded); the scenario's plant events (``scenario.events``)
start regulatory periods, so a load step is not counted as the overshoot of the setpoint step
before it. ``--start``/``--end`` keep the
samples with ``start <= k Ts <= end`` (seconds on the sample clock): the run's segments clipped
to that range (:func:`gpc_ros.sim.metrics.segment_metrics`'s ``window``; a segment the range cuts
into is measured from the range's start as a regulatory period).

Examples
--------
::

    gpc-ros bag report bags/demo
    gpc-ros bag report bags/demo --start 400 --end 1000 --markdown
    gpc-ros bag report bags/demo --json > demo.json
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gpc_ros.bag.command import (
    add_bag_argument,
    add_command,
    add_format_arguments,
    add_range_arguments,
    load,
    sample_range,
)
from gpc_ros.bag.io import (
    PARAMETER_EVENTS,
    BagData,
    BagError,
    FloatArray,
    same_parameter_value,
)
from gpc_ros.bag.report_text import _fmt, json_text, markdown_table
from gpc_ros.sim.metrics import (
    SegmentMetrics,
    Targets,
    format_table,
    segment_metrics,
    step_columns,
)
from gpc_ros.supervision.step_response import DEFAULT_STEP_MEASURE, STEP_MEASURES

HELP = 'performance per setpoint step and regulatory period, estimator health, tuning'

REPORT_TOPICS = (
    'y',
    'u',
    'setpoint',
    'prediction_error',
    'model',
    'estimator/health',
    'controller/diagnostics',
    'supervisor/decision',
    'supervisor/performance',
    PARAMETER_EVENTS,
)
"""What a report reads (the rest of the bag is skipped)."""


# -- shared by the bag commands -------------------------------------------------------------
def scenario_cut(data: BagData) -> tuple[int | None, list[int]]:
    """``(n_samples, plant event samples)`` of the scenario in the parameter snapshot.

    ``(None, [])`` when the bag has no usable ``/scenario`` snapshot.
    """
    from gpc_ros.scenario.stack import ScenarioConfig, build_schedule  # noqa: PLC0415

    values = data.params.get('/scenario')
    if not values:
        return None, []
    names = {f.name for f in dataclasses.fields(ScenarioConfig)}
    known = {k: v for k, v in values.items() if k in names}
    try:
        schedule = build_schedule(known)
    except (ValueError, TypeError):
        return None, []
    return schedule.n_samples, schedule.disturbance_samples()


def bag_step_measure(data: BagData) -> str:
    """The step-response measure of the run's supervisor (its ``overshoot_method`` in the
    parameter snapshot), so the table shows the numbers the supervisor acted on; the default
    measure without an enabled supervisor or snapshot."""
    values = data.params.get('/supervisor') or {}
    method = values.get('overshoot_method')
    if values.get('enabled') and method in STEP_MEASURES:
        return str(method)
    return DEFAULT_STEP_MEASURE


def supervisor_targets(data: BagData, segments: Sequence[SegmentMetrics] = ()) -> Targets | None:
    """The targets of the run's supervisor (its parameter snapshot at the start): the rise
    time with ``servo_objective: rise_time``, the overshoot limit when set, the variance of u
    with ``regulatory_objective: variance``, and with ``segments`` the supervisor's S_u² at
    each one's last sample (``supervisor/performance``); None without an enabled
    supervisor."""
    values = data.params.get('/supervisor') or {}
    if not values.get('enabled'):
        return None

    def number(name: str) -> float | None:
        value = values.get(name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            return None
        return float(value) if math.isfinite(value) else None

    servo = values.get('servo_objective', 'rise_time') == 'rise_time'
    regulatory = values.get('regulatory_objective', 'variance') == 'variance'
    measured: tuple[float, ...] = ()
    if segments and 'supervisor/performance' in data:
        perf = data.series('supervisor/performance')
        if 'variance' in perf.labels and len(perf):
            n = max(seg.stop for seg in segments)
            variance = np.full(n, math.nan)
            keep = (perf.samples >= 0) & (perf.samples < n)
            variance[perf.samples[keep]] = perf.column('variance')[keep]
            measured = tuple(float(variance[seg.stop - 1]) for seg in segments)
    return Targets(
        rise_time_s=number('rise_time_target_s') if servo else None,
        overshoot=number('overshoot_limit'),
        variance=number('variance_target') if regulatory else None,
        variance_measured=measured,
    )


def complete_signals(
    data: BagData, n_samples: int | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(y, w, u)`` over the complete samples (cut to ``n_samples``)."""
    missing = [t for t in ('/y', '/u', '/setpoint') if t not in data.topics]
    if missing:
        msg = f'bag {data.path}: no {", ".join(missing)}: nothing to measure'
        raise BagError(msg)
    y, u, w = (np.asarray(data.series(t).values, dtype=float) for t in ('y', 'u', 'setpoint'))
    if y.ndim != 1 or u.ndim != 1 or w.ndim != 1:
        msg = f'bag {data.path}: y, u and setpoint must be std_msgs/Float64 topics'
        raise BagError(msg)
    n = min(y.size, u.size, w.size, n_samples if n_samples is not None else y.size)
    if n == 0:
        msg = f'bag {data.path}: no complete sample (y, u and setpoint)'
        raise BagError(msg)
    return y[:n], w[:n], u[:n]


def run_metrics(
    data: BagData,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    n_samples: int | None = None,
    breaks: Sequence[int] | None = None,
    step_measure: str | None = None,
) -> tuple[list[SegmentMetrics], tuple[int, int]]:
    """The segment measures of a bag (see the module docstring), sample numbers absolute.

    ``n_samples`` and ``breaks`` default to the scenario's (:func:`scenario_cut`),
    ``step_measure`` (rise time and overshoot, ``'fit'`` or ``'peak'``) to the run's
    supervisor's (:func:`bag_step_measure`).
    """
    scenario_n, scenario_breaks = scenario_cut(data)
    n_cut = n_samples if n_samples is not None else scenario_n
    cuts = list(scenario_breaks if breaks is None else breaks)
    y, w, u = complete_signals(data, n_cut)
    ts = data.sample_time_s if math.isfinite(data.sample_time_s) else 1.0
    k0, k1 = sample_range(y.size, ts, start_s, end_s)
    inside = sorted({k for k in cuts if 0 < k < y.size})
    measure = bag_step_measure(data) if step_measure is None else step_measure
    rows = segment_metrics(y, w, u, ts, breaks=inside, window=(k0, k1), step_measure=measure)
    return rows, (k0, k1)


CONSTRAINT_LIMITS = ('u_min', 'u_max', 'du_max', 'y_min', 'y_max')
"""The controller's ``constraints.*`` limits (set = finite: the constrained GPC plans)."""


def constraints_set(data: BagData) -> bool:
    """Whether the controller's start or end parameter snapshot sets a ``constraints.*`` limit."""
    for snapshot in (data.params, data.params_end):
        for node, values in snapshot.items():
            if node.rsplit('/', 1)[-1] != 'controller':
                continue
            for name in CONSTRAINT_LIMITS:
                value = values.get(f'constraints.{name}')
                if isinstance(value, int | float) and math.isfinite(value):
                    return True
    return False


def constraint_counts(
    data: BagData, segments: Sequence[SegmentMetrics]
) -> list[tuple[int, int]] | None:
    """Per segment: the constrained GPC's samples with at least one active limit and its QP
    fallbacks, from ``controller/diagnostics`` (``constraints_active``, ``qp_fallback``).

    None when the bag has no such diagnostics, or when no limit was set and none was active
    (an unconstrained GPC reports 0, PP and PID nan).
    """
    name = '/controller/diagnostics'
    if name not in data.topics:
        return None
    diag = data.series(name)
    if 'constraints_active' not in diag.labels or len(diag) == 0:
        return None
    n = max((seg.stop for seg in segments), default=0)
    active, fallback = np.full(n, math.nan), np.full(n, math.nan)
    keep = (diag.samples >= 0) & (diag.samples < n)
    active[diag.samples[keep]] = diag.column('constraints_active')[keep]
    if 'qp_fallback' in diag.labels:
        fallback[diag.samples[keep]] = diag.column('qp_fallback')[keep]
    if not (constraints_set(data) or np.any(active >= 1.0) or np.any(fallback == 1.0)):
        return None
    return [
        (
            int(np.sum(active[seg.start : seg.stop] >= 1.0)),
            int(np.sum(fallback[seg.start : seg.stop] == 1.0)),
        )
        for seg in segments
    ]


# -- the report -----------------------------------------------------------------------------
@dataclass
class Report:
    """Everything ``bag report`` shows (JSON: :meth:`as_dict`)."""

    bag: str
    sample_time_s: float
    samples: tuple[int, int]
    segments: list[SegmentMetrics]
    prediction_error_variance: list[float] = field(default_factory=list)
    """Per segment (NaN without ``/prediction_error``)."""
    estimator: dict[str, Any] = field(default_factory=dict)
    decisions: list[dict[str, Any]] = field(default_factory=list)
    tuning: list[dict[str, Any]] = field(default_factory=list)
    parameter_changes: list[dict[str, Any]] = field(default_factory=list)
    run_info: dict[str, Any] = field(default_factory=dict)
    constraints: list[tuple[int, int]] | None = None
    """Per segment: samples with an active limit and QP fallbacks (:func:`constraint_counts`);
    None without the constrained GPC."""
    step_measure: str = DEFAULT_STEP_MEASURE
    """The measure of the segments' rise time and overshoot (``'fit'`` or ``'peak'``)."""

    def as_dict(self) -> dict[str, Any]:
        rows = []
        for i, (seg, pe_var) in enumerate(
            zip(self.segments, self.prediction_error_variance, strict=True)
        ):
            row = {**seg.as_dict(), 'prediction_error_variance': pe_var}
            if self.constraints is not None:
                active, fallback = self.constraints[i]
                row.update(constraints_active_samples=active, qp_fallbacks=fallback)
            rows.append(row)
        info = {k: v for k, v in self.run_info.items() if k != 'scenario'}
        return {
            'bag': self.bag,
            'sample_time_s': self.sample_time_s,
            'samples': list(self.samples),
            'step_measure': self.step_measure,
            'segments': rows,
            'estimator': self.estimator,
            'decisions': self.decisions,
            'tuning': self.tuning,
            'parameter_changes': self.parameter_changes,
            'run_info': info,
        }


def _variance(values: FloatArray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.var(finite)) if finite.size else math.nan


def _estimator_health(data: BagData, k0: int, k1: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if '/prediction_error' in data.topics:
        pe = data.signal('prediction_error')[k0:k1]
        out['prediction_error_variance'] = _variance(pe)
        out['prediction_error_rms'] = (
            float(np.sqrt(np.nanmean(pe**2))) if np.isfinite(pe).any() else math.nan
        )
    if '/model' in data.topics:
        model = data.series('model')
        keep = (model.samples >= k0) & (model.samples < k1)
        values = np.asarray(model.values, dtype=float)[keep]
        drift: dict[str, dict[str, float]] = {}
        for i, label in enumerate(model.labels):
            if label == 'accepted' or values.size == 0:
                continue
            column = values[:, i]
            finite = column[np.isfinite(column)]
            if finite.size == 0:
                continue
            drift[model_label(label)] = {
                'first': float(finite[0]),
                'last': float(finite[-1]),
                'change': float(finite[-1] - finite[0]),
                'range': float(finite.max() - finite.min()),
            }
        out['parameter_drift'] = drift
        if 'accepted' in model.labels and values.size:
            accepted = values[:, model.labels.index('accepted')]
            out['rejected_updates'] = int(np.sum(accepted == 0.0))
    if '/estimator/health' in data.topics:
        health = data.series('estimator/health')
        keep = (health.samples >= k0) & (health.samples < k1)
        values = np.asarray(health.values, dtype=float)[keep]
        if values.size:
            out['health_last'] = {
                label: float(values[-1, i]) for i, label in enumerate(health.labels)
            }
    return out


def decision_rows(data: BagData, k0: int, k1: int) -> list[dict[str, Any]]:
    """The supervisor's decisions taken in samples ``k0 <= k < k1``: ``sample``, ``t_s`` and
    the ``decision`` on one line (the node stack's text; an older in-process bag's YAML of the
    changes in flow style)."""
    if '/supervisor/decision' not in data.topics:
        return []
    series = data.series('supervisor/decision')
    ts = data.sample_time_s if math.isfinite(data.sample_time_s) else 1.0
    rows = []
    for k, text in zip(series.samples, series.values, strict=True):
        # the node stack's '720 instability: reason {...}' is text, not YAML (it would parse
        # as a one-key mapping); only the in-process bag's mappings are read as YAML
        document = None if _node_sample(str(text)) is not None else _load_yaml(str(text))
        sample = decision_sample(str(text), int(k), document)
        if k0 <= sample < k1:
            line = _one_line(str(text), document)
            rows.append({'sample': sample, 't_s': sample * ts, 'decision': line})
    return rows


_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _load_yaml(text: str) -> Any:
    """The YAML of a decision text (libyaml when available), None if it is not YAML."""
    try:
        return yaml.load(text, Loader=_LOADER)  # a safe loader (SafeLoader or its C twin)
    except yaml.YAMLError:
        return None


def decision_sample(text: str, received: int, document: Any = None) -> int:
    """The sample a decision was taken at: the supervisor node's text starts with it
    (``'70 servo: ...'``), the in-process bag's YAML (``document``) has a ``sample`` key; else
    the sample it was recorded in (``received``: a decision arrives a little after its
    sample)."""
    node_sample = _node_sample(text)
    if node_sample is not None:
        return node_sample
    if isinstance(document, Mapping) and isinstance(document.get('sample'), int):
        return int(document['sample'])
    return received


def _node_sample(text: str) -> int | None:
    """The sample a node stack's decision text starts with (``'70 servo: ...'``), else None."""
    first = text.split(maxsplit=1)[0] if text.split() else ''
    return int(first) if first.isdigit() else None


def _one_line(text: str, document: Any) -> str:
    """A decision on one line: the node stack's text as is, a YAML mapping (the in-process
    bag's tuning changes) in flow style without its ``sample`` key."""
    if isinstance(document, Mapping):
        changes = {k: v for k, v in document.items() if k != 'sample'}
        return str(yaml.safe_dump(changes, default_flow_style=True, width=10**6)).strip()
    return ' '.join(text.split())


def model_label(label: str) -> str:
    """Thesis names of ``/model`` columns: ``a[0]`` -> ``a1``, ``b[0]`` -> ``b0``, ``c[0]`` ->
    ``c1`` (A and C are monic; B starts at b0); other labels unchanged."""
    part, _, rest = label.partition('[')
    if not rest.endswith(']') or not rest[:-1].isdigit():
        return label
    index = int(rest[:-1])
    return f'{part}{index if part == "b" else index + 1}'


def _parameter_value(value: Any) -> Any:
    """The set member of an rcl_interfaces ParameterValue (by its ``type``)."""
    kinds = {
        1: 'bool_value',
        2: 'integer_value',
        3: 'double_value',
        4: 'string_value',
        5: 'byte_array_value',
        6: 'bool_array_value',
        7: 'integer_array_value',
        8: 'double_array_value',
        9: 'string_array_value',
    }
    name = kinds.get(int(value.type))
    if name is None:
        return None
    python = getattr(value, name)
    if isinstance(python, np.ndarray):
        return python.tolist()
    if isinstance(python, list | tuple):
        return [v.item() if isinstance(v, np.generic) else v for v in python]
    return python.item() if isinstance(python, np.generic) else python


def _tuning(data: BagData, k0: int, k1: int) -> list[dict[str, Any]]:
    if PARAMETER_EVENTS not in data.topics:
        return []
    series = data.series(PARAMETER_EVENTS)
    ts = data.sample_time_s if math.isfinite(data.sample_time_s) else 1.0
    rows = []
    for k, event in zip(series.samples, series.values, strict=True):
        if not k0 <= k < k1:
            continue
        for parameter in event.changed_parameters:
            rows.append(
                {
                    'sample': int(k),
                    't_s': float(k * ts),
                    'node': str(event.node),
                    'parameter': str(parameter.name),
                    'value': _parameter_value(parameter.value),
                }
            )
    return rows


def _snapshot_changes(data: BagData) -> list[dict[str, Any]]:
    rows = []
    for node in sorted(data.params_end):
        start, end = data.params.get(node, {}), data.params_end[node]
        for name in sorted(set(start) | set(end)):
            if not same_parameter_value(start.get(name), end.get(name)):
                rows.append(
                    {
                        'node': node,
                        'parameter': name,
                        'start': start.get(name),
                        'end': end.get(name),
                    }
                )
    return rows


def build_report(
    data: BagData,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    step_measure: str | None = None,
) -> Report:
    """The report of a bag read with (at least) :data:`REPORT_TOPICS`; ``step_measure`` as
    :func:`run_metrics`."""
    measure = bag_step_measure(data) if step_measure is None else step_measure
    segs, (k0, k1) = run_metrics(data, start_s=start_s, end_s=end_s, step_measure=measure)
    pe = data.signal('prediction_error') if '/prediction_error' in data.topics else None
    pe_var = [
        _variance(pe[s.start : s.stop]) if pe is not None else math.nan for s in segs
    ]  # per segment
    return Report(
        bag=str(data.path),
        sample_time_s=data.sample_time_s,
        samples=(k0, k1),
        segments=segs,
        prediction_error_variance=pe_var,
        estimator=_estimator_health(data, k0, k1),
        decisions=decision_rows(data, k0, k1),
        tuning=_tuning(data, k0, k1),
        parameter_changes=_snapshot_changes(data),
        run_info=data.run_info,
        constraints=constraint_counts(data, segs),
        step_measure=measure,
    )


# -- output ---------------------------------------------------------------------------------
SEGMENT_COLUMNS = (
    ('kind', 'kind'),
    ('t0 [s]', 'start_s'),
    ('w', 'setpoint'),
    ('step', 'step'),
    ('IAE', 'iae'),
    ('ISE', 'ise'),
    ('ITAE', 'itae'),
    ('overshoot', 'overshoot'),
    ('τ63 [s]', 'rise_time_s'),
    ('settle [s]', 'settling_time_s'),
    ('var(u)', 'u_variance'),
    ('TV(u)', 'u_total_variation'),
)


def _plain_text(report: Report) -> str:
    k0, k1 = report.samples
    ts = report.sample_time_s
    lines = [
        f'bag: {report.bag}',
        f'samples {k0}..{k1 - 1} ({k0 * ts:g}..{(k1 - 1) * ts:g} s, Ts = {ts:g} s)',
        '',
        format_table(report.segments, report.step_measure, constraints=report.constraints),
    ]
    if report.constraints is not None:
        lines.append(
            'active: samples with at least one active constrained-GPC limit; '
            'fallback: samples whose QP failed (the clipped unconstrained move went out)'
        )
    lines.append('')
    lines.append('estimator:')
    est = report.estimator
    if not est:
        lines.append('  (no /prediction_error or /model in the bag)')
    lines.append(
        '  prediction-error variance per segment: '
        + ', '.join(_fmt(v) for v in report.prediction_error_variance)
    )
    for key in ('prediction_error_variance', 'prediction_error_rms', 'rejected_updates'):
        if key in est:
            lines.append(f'  {key.replace("_", " ")}: {_fmt(est[key])}')
    if est.get('parameter_drift'):
        lines.append(
            f'  {"parameter":<12} {"first":>11} {"last":>11} {"change":>11} {"range":>11}'
        )
        for label, d in est['parameter_drift'].items():
            lines.append(
                f'  {label:<12} {d["first"]:>11.5g} {d["last"]:>11.5g} {d["change"]:>11.4g} '
                f'{d["range"]:>11.4g}'
            )
    if est.get('health_last'):
        health = ', '.join(f'{k} {_fmt(v)}' for k, v in est['health_last'].items())
        lines.append(f'  health at the end: {health}')
    lines.append('')
    lines.append(f'supervisor decisions: {len(report.decisions) or "none"}')
    lines += [f'  {d["t_s"]:>9g} s  {d["decision"]}' for d in report.decisions]
    lines.append(f'tuning history (/parameter_events): {len(report.tuning) or "none"}')
    lines += [
        f'  {t["t_s"]:>9g} s  {t["node"]} {t["parameter"]} = {t["value"]}' for t in report.tuning
    ]
    if report.parameter_changes:
        lines.append('parameters changed between the start and end snapshots:')
        lines += [
            f'  {c["node"]} {c["parameter"]}: {c["start"]} -> {c["end"]}'
            for c in report.parameter_changes
        ]
    return '\n'.join(lines)


def _markdown(report: Report) -> str:
    k0, k1 = report.samples
    ts = report.sample_time_s
    named = dict(zip(('overshoot', 'τ63 [s]'), step_columns(report.step_measure), strict=True))
    header = ['segment', *(named.get(h, h) for h, _ in SEGMENT_COLUMNS), 'var(ε)']
    rows = [
        [i, *(getattr(seg, key) for _, key in SEGMENT_COLUMNS), pe]
        for i, (seg, pe) in enumerate(
            zip(report.segments, report.prediction_error_variance, strict=True)
        )
    ]
    if report.constraints is not None:
        header += ['active', 'fallback']
        rows = [[*row, *counts] for row, counts in zip(rows, report.constraints, strict=True)]
    out = [
        f'## Report: `{report.bag}`',
        '',
        f'Samples {k0}..{k1 - 1} ({k0 * ts:g}..{(k1 - 1) * ts:g} s), Ts = {ts:g} s.',
        '',
        markdown_table(header, rows),
    ]
    drift = report.estimator.get('parameter_drift') or {}
    if drift:
        out += ['', '### Parameter drift', '']
        out.append(
            markdown_table(
                ['parameter', 'first', 'last', 'change', 'range'],
                [[k, d['first'], d['last'], d['change'], d['range']] for k, d in drift.items()],
            )
        )
    if report.decisions:
        out += ['', '### Supervisor decisions', '']
        out.append(
            markdown_table(
                ['t [s]', 'decision'], [[d['t_s'], d['decision']] for d in report.decisions]
            )
        )
    if report.tuning:
        out += ['', '### Tuning history', '']
        out.append(
            markdown_table(
                ['t [s]', 'node', 'parameter', 'value'],
                [[t['t_s'], t['node'], t['parameter'], t['value']] for t in report.tuning],
            )
        )
    return '\n'.join(out)


def render(report: Report, *, as_json: bool = False, markdown: bool = False) -> str:
    if as_json:
        return json_text(report.as_dict())
    if markdown:
        return _markdown(report)
    return _plain_text(report)


def report_bag(
    path: Path,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    step_measure: str | None = None,
) -> Report:
    """Read a bag (only :data:`REPORT_TOPICS`) and build its :class:`Report`."""
    return build_report(
        load(path, REPORT_TOPICS), start_s=start_s, end_s=end_s, step_measure=step_measure
    )


# -- the command ----------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    parser = add_command(subparsers, 'report', HELP, __doc__)
    add_bag_argument(parser)
    add_range_arguments(parser)
    add_format_arguments(parser)
    parser.add_argument(
        '--step-measure',
        choices=STEP_MEASURES,
        default=None,
        help="rise time and overshoot: 'fit' (fitted second-order curve) or 'peak' (the "
        "thesis' first crossing and first peak, filtered); default: the run's supervisor's "
        f'overshoot_method, else {DEFAULT_STEP_MEASURE}',
    )
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    report = report_bag(
        args.bag, start_s=args.start, end_s=args.end, step_measure=args.step_measure
    )
    sys.stdout.write(render(report, as_json=args.json, markdown=args.markdown) + '\n')
    return 0

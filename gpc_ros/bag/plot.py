"""``gpc-ros bag plot BAG``: the figures of a recorded run, in the style of the thesis' figures.

Figures (each only when the bag has its data; PNG through matplotlib's Agg canvas, no display):

``output``
    Output ``y`` with the setpoint ``w`` (top) and the control signal ``u`` (bottom) on a
    shared time axis: the thesis' standard run figure (:func:`output_figure`), with the
    supervisor's decisions marked (:func:`decision_marks`) and the plant's units on the axes.
``parameters``
    The estimated model ``a_i``, ``b_i``, ``c_i`` per sample (``/model``), one axis per
    polynomial.
``performance``
    What the performance supervisor measured against what it was asked for
    (``/supervisor/performance`` against the ``/supervisor`` targets): 63 % rise time against
    ``rise_time_target_s``, overshoot against ``overshoot_limit``, S_u² against
    ``variance_target`` (thesis chapter 10).
``tuning``
    The tuning parameters of the controller over the run: every controller parameter that
    changed (``/parameter_events`` of ``/controller``; an in-process bag's
    ``/supervisor/decision``), held from the parameter snapshot through each change, each
    drawn from the first sample it applies to (:func:`tuning_changes`). Polynomial knobs
    (``P``, ``C_c``) are drawn as their z-plane roots (``C_c = 1 - c1 q^-1`` shows ``c1``).
``topics``
    Any recorded numeric signals (``--topics y u model:b[0] controller/diagnostics``).

Every figure builder returns a :class:`matplotlib.figure.Figure` (tests read its lines back).
This module does not import rclpy.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import yaml

from gpc_ros.bag.io import (
    MULTI_ARRAY,
    SAMPLER_SIGNALS,
    BagData,
    BagError,
    TopicSeries,
    outside_samples,
    read_bag,
)
from gpc_ros.scenario.layouts import NOT_APPLIED, DecisionParts, parse_decision

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FloatArray = npt.NDArray[np.float64]

FIGURES = ('output', 'parameters', 'performance', 'tuning')
"""The standard figures, in the order they are written (``topics`` only with ``--topics``)."""

PARAMETER_EVENTS = '/parameter_events'
FIGURE_TOPICS: dict[str, tuple[str, ...]] = {
    'output': ('/y', '/setpoint', '/u', SAMPLER_SIGNALS, '/supervisor/decision'),
    'parameters': ('/model',),
    'performance': ('/supervisor/performance',),
    'tuning': (PARAMETER_EVENTS, '/supervisor/decision'),
}
"""The topics each figure reads (a plot reads only these and ``--topics``)."""
NUMERIC_TYPES = frozenset(
    {'std_msgs/msg/Float64', MULTI_ARRAY, 'std_msgs/msg/UInt64', 'rosgraph_msgs/msg/Clock'}
)
_PERFORMANCE = (
    ('rise_time_s', 'rise_time_target_s', '63 % rise time [s]'),
    ('overshoot', 'overshoot_limit', 'overshoot'),
    ('variance', 'variance_target', 'S_u² (variance)'),
)
"""``(supervisor/performance column, supervisor target parameter, axis label)``."""


class NothingToPlotError(BagError):
    """The bag has none of the data a figure needs."""


# -- figure basics ----------------------------------------------------------------------------
def new_figure(
    n_axes: int, *, height_s: float | None = None, ratios: Sequence[float] | None = None
) -> tuple[Figure, list[Axes]]:
    """A figure on an Agg canvas with ``n_axes`` stacked axes sharing the time axis."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415
    from matplotlib.figure import Figure  # noqa: PLC0415

    height = height_s if height_s is not None else max(3.0, 1.0 + 2.0 * n_axes)
    figure = Figure(figsize=(7.0, height), dpi=100)
    FigureCanvasAgg(figure)
    grid = {'height_ratios': list(ratios)} if ratios is not None else None
    axes = figure.subplots(n_axes, 1, sharex=True, squeeze=False, gridspec_kw=grid)[:, 0]
    for ax in axes:
        ax.tick_params(direction='in', top=True, right=True)
    return figure, list(axes)


def _finish(figure: Figure, axes: Sequence[Axes], title: str, time_label: str) -> Figure:
    axes[-1].set_xlabel(time_label)
    if title:
        axes[0].set_title(title, fontsize='medium')
    figure.tight_layout()
    return figure


def save_figure(figure: Figure, path: str | Path, *, option: str = '--out') -> Path:
    """Write ``figure`` as PNG; an unwritable path is a :class:`BagError` naming ``option``
    and the path."""
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(out, format='png')
    except OSError as exc:
        msg = f'{option}: cannot write {out} ({exc.strerror or exc})'
        raise BagError(msg) from None
    return out


@dataclass(frozen=True)
class TimeAxis:
    """Sample index -> x value: time in s (``scale = Ts``) or samples (``scale = 1``).

    An outside plant's bag (:func:`outside_samples`) is drawn on its wall-clock sample instants
    (``instants``, in s; in samples: the index), and its gaps as gaps: a missed sample (no
    fresh ``y``: NaN) and a sample instant the stack skipped (its timer fired more than 1.5 Ts
    after the sample before) break the output line (:meth:`broken`), and both are shaded
    (:meth:`shade`).
    """

    scale: float
    label: str
    instants: FloatArray | None = None
    """The x value of each sample (an outside plant's bag), or None: ``sample * scale``."""
    missed: npt.NDArray[np.bool_] | None = None
    """Per sample: missed (an outside plant's bag), or None."""

    @classmethod
    def of(cls, data: BagData, *, samples: bool = False) -> TimeAxis:
        ts = data.sample_time_s
        if samples or not (math.isfinite(ts) and ts > 0):
            scale, label = 1.0, 'sample'
        else:
            scale, label = ts, 'time [s]'
        outside = outside_samples(data)
        if outside is None:
            return cls(scale, label)
        wall, missed = outside
        if samples:
            return cls(scale, label, np.arange(wall.size, dtype=float), missed)
        return cls(scale, 'time [s] (wall clock)', wall, missed)

    def at(self, samples: npt.ArrayLike) -> FloatArray:
        """The x values of these samples (past the last instant: one ``scale`` apart)."""
        k = np.asarray(samples, dtype=float)
        if self.instants is None or self.instants.size == 0:
            return np.asarray(k * self.scale, dtype=float)
        last = self.instants.size - 1
        index = np.clip(k, 0, last).astype(np.int64)
        beyond = np.maximum(k - last, 0.0)
        return np.asarray(self.instants[index] + beyond * self.scale, dtype=float)

    def x(self, series: TopicSeries) -> FloatArray:
        return self.at(series.samples)

    def gaps(self) -> list[tuple[float, float]]:
        """``(from, to)`` x spans with no measurement: each run of missed samples (from its
        first sample to the next fresh one) and each skipped sample instant."""
        if self.instants is None or self.missed is None:
            return []
        x, missed = self.instants, self.missed
        spans: list[tuple[float, float]] = []
        k = 0
        while k < x.size:
            if missed[k]:
                end = k
                while end < x.size and missed[end]:
                    end += 1
                spans.append((float(x[k]), float(x[end] if end < x.size else x[-1] + self.scale)))
                k = end
                continue
            if k + 1 < x.size and x[k + 1] - x[k] > 1.5 * self.scale:
                spans.append((float(x[k]), float(x[k + 1])))
            k += 1
        return spans

    def broken(self, series: TopicSeries) -> tuple[FloatArray, FloatArray]:
        """``(x, values)`` of a per-sample Float64 series, drawn with its gaps: NaN at the
        missed samples and a NaN point inside each skipped sample instant, so the line breaks
        there instead of joining the samples either side."""
        x = self.x(series)
        values = np.asarray(series.values, dtype=float).copy()
        if self.missed is None:
            return x, values
        samples = np.asarray(series.samples, dtype=np.int64)
        inside = samples < self.missed.size
        values[inside] = np.where(self.missed[samples[inside]], np.nan, values[inside])
        skipped = np.flatnonzero(np.diff(x) > 1.5 * self.scale)
        if skipped.size:
            x = np.insert(x, skipped + 1, (x[skipped] + x[skipped + 1]) / 2.0)
            values = np.insert(values, skipped + 1, np.nan)
        return x, values

    def shade(self, axes: Sequence[Axes]) -> None:
        """Shade :meth:`gaps` on every axis (labelled once, on the first)."""
        for ax in axes:
            for i, (start, end) in enumerate(self.gaps()):
                label = 'missed' if ax is axes[0] and i == 0 else None
                ax.axvspan(start, end, color='0.85', linewidth=0, zorder=0, label=label)


# -- (a) output, setpoint, control --------------------------------------------------------------
def output_figure(
    time: npt.ArrayLike,
    setpoint: npt.ArrayLike | None,
    y: npt.ArrayLike,
    u: npt.ArrayLike | None,
    *,
    title: str = '',
    time_label: str = 'time [s]',
    setpoint_time: npt.ArrayLike | None = None,
    u_time: npt.ArrayLike | None = None,
    labels: tuple[str, str] = ('output y', 'control u'),
    decisions: Sequence[DecisionMark] = (),
) -> Figure:
    """Output with setpoint (top) and control (bottom) on a shared time axis (thesis style).

    Parameters
    ----------
    time
        The x values of ``y`` (and of ``setpoint`` and ``u`` unless given separately).
    setpoint, y, u
        ``w(t)`` (drawn held, dashed; None: not drawn), ``y(t)``, ``u(t)`` (held; None: one
        axis only).
    title, time_label
        Title of the top axis and the x label.
    setpoint_time, u_time
        The x values of ``setpoint`` and ``u`` when they differ from ``time``.
    labels
        The y-axis labels of output and control (with units: :func:`axis_labels`).
    decisions
        The supervisor's decisions to mark (:func:`decision_marks`): a dotted line through
        both axes at each, and a marker on the top edge of the output axis per kind.

    Returns
    -------
    Figure
        Lines: top axis ``setpoint`` (if given) then ``output``, then one line per decision
        kind (label: the kind, its markers at the decisions' x); bottom axis ``control``.
    """
    t = np.asarray(time, dtype=float)
    if u is None:
        figure, axes = new_figure(1, height_s=3.5)
    else:
        figure, axes = new_figure(2, height_s=5.0, ratios=(3, 2))
    top = axes[0]
    if setpoint is not None:
        tw = t if setpoint_time is None else np.asarray(setpoint_time, dtype=float)
        top.step(tw, np.asarray(setpoint, dtype=float), where='post', color='black',
                 linestyle='--', linewidth=0.9, label='setpoint')  # fmt: skip
    top.plot(t, np.asarray(y, dtype=float), color='black', linewidth=1.0, label='output')
    top.set_ylabel(labels[0])
    if u is not None:
        tu = t if u_time is None else np.asarray(u_time, dtype=float)
        axes[1].step(tu, np.asarray(u, dtype=float), where='post', color='black',
                     linewidth=0.9, label='control')  # fmt: skip
        axes[1].set_ylabel(labels[1])
    _mark_decisions(axes, decisions)
    top.legend(loc='best', frameon=False, fontsize='small')
    return _finish(figure, axes, title, time_label)


@dataclass(frozen=True, slots=True)
class DecisionMark:
    """One supervisor decision on the output figure: its x value and its kind
    (:data:`DECISION_MARKERS`)."""

    x: float
    kind: str


DECISION_MARKERS: dict[str, str] = {
    'servo decision': 'v',
    'regulatory decision': 's',
    'target out of reach': 'o',
    'safety net': 'X',
}
"""Marker of each kind of decision the output figure shows (:func:`decision_kind`)."""
SAFETY_KINDS = frozenset({'instability', 'detune', 'backup', 'alarm', 'return', 'recovered'})
"""The supervisor's decision kinds of its operations safety nets (thesis 10.5)."""


def decision_kind(text: str) -> str | None:
    """The marked kind of a ``supervisor/decision`` text, or None for one not marked: a
    rejected or unanswered change, a measurement screened, a servo window interrupted."""
    return _kind_of(parse_decision(text))


def _kind_of(parts: DecisionParts | None) -> str | None:
    if parts is None or parts.kind in NOT_APPLIED:
        return None
    if parts.reason.startswith('target out of reach'):
        return 'target out of reach'
    if parts.kind in SAFETY_KINDS:
        return 'safety net'
    if parts.kind in {'servo', 'regulatory'} and parts.changes:
        return f'{parts.kind} decision'
    return None


def decision_marks(data: BagData, axis: TimeAxis) -> list[DecisionMark]:
    """The marked decisions of a bag (:func:`decision_kind`), each at the x of the sample it
    was taken in (the sample its text starts with)."""
    if 'supervisor/decision' not in data:
        return []
    marks = []
    for text in data.series('supervisor/decision').values:
        parts = parse_decision(str(text))
        kind = _kind_of(parts)
        if kind is not None and parts is not None:
            marks.append(DecisionMark(float(axis.at([parts.sample])[0]), kind))
    return marks


def _mark_decisions(axes: Sequence[Axes], decisions: Sequence[DecisionMark]) -> None:
    for ax in axes:
        for mark in decisions:
            ax.axvline(mark.x, color='0.55', linestyle=':', linewidth=0.8, zorder=0)
    top = axes[0]
    for kind, marker in DECISION_MARKERS.items():
        xs = [m.x for m in decisions if m.kind == kind]
        if xs:  # on the top edge: x in data, y in axes coordinates
            top.plot(xs, [1.0] * len(xs), linestyle='none', marker=marker, markersize=6,
                     markerfacecolor='white' if kind == 'target out of reach' else '0.3',
                     markeredgecolor='black', clip_on=False, transform=top.get_xaxis_transform(),
                     label=kind)  # fmt: skip


def axis_labels(plant: object) -> tuple[str, str]:
    """``(output, control)`` axis labels of a plant by its name, with units where it has
    physical ones (:data:`plant_sim.registry.PLANT_UNITS`)."""
    from plant_sim.registry import PLANT_UNITS  # noqa: PLC0415

    return PLANT_UNITS.get(str(plant), ('output y', 'control u'))


def output_figure_of_bag(data: BagData, axis: TimeAxis, title: str = '') -> Figure:
    """:func:`output_figure` of the bag's ``/y``, ``/setpoint`` and ``/u``."""
    if 'y' not in data or len(data.series('y')) == 0:
        msg = f'output: {data.path} has no /y'
        raise NothingToPlotError(msg)
    y = data.series('y')
    w = data.series('setpoint') if 'setpoint' in data else None
    u = data.series('u') if 'u' in data else None
    y_time, y_values = axis.broken(y)
    figure = output_figure(
        y_time, None if w is None else w.values, y_values, None if u is None else u.values,
        title=title, time_label=axis.label,
        setpoint_time=None if w is None else axis.x(w), u_time=None if u is None else axis.x(u),
        labels=axis_labels(data.params.get('/plant', {}).get('plant')),
        decisions=decision_marks(data, axis),
    )  # fmt: skip
    if axis.gaps():
        axis.shade(figure.axes)
        figure.axes[0].legend(loc='best', frameon=False, fontsize='small')
    return figure


# -- (b) parameter estimates --------------------------------------------------------------------
def _part_labels(name: str, size: int) -> list[str]:
    first = 0 if name == 'b' else 1  # a1..a_na, b0..b_nb, c1..c_nc
    return [f'{name}{first + i}' for i in range(size)]


def parameter_figure(data: BagData, axis: TimeAxis, title: str = '') -> Figure:
    """The estimated ``a_i``, ``b_i``, ``c_i`` of ``/model`` over the run, one axis per part."""
    if 'model' not in data:
        msg = f'parameters: {data.path} has no /model (the run had no estimator)'
        raise NothingToPlotError(msg)
    model = data.series('model')
    parts = [(name, size) for name, size in model.parts if name in 'abc' and size > 0]
    if not parts or len(model) == 0:
        msg = f'parameters: /model of {data.path} holds no a, b or c estimates'
        raise NothingToPlotError(msg)
    figure, axes = new_figure(len(parts))
    x = axis.x(model)
    styles = ('-', '--', ':', '-.')
    for ax, (name, size) in zip(axes, parts, strict=True):
        block = model.part(name)
        for i, label in enumerate(_part_labels(name, size)):
            ax.plot(x, block[:, i], color='black', linestyle=styles[i % len(styles)],
                    linewidth=1.0, label=label)  # fmt: skip
        ax.set_ylabel(f'{name}_i')
        ax.legend(loc='best', frameon=False, fontsize='small', ncol=min(size, 4))
    return _finish(figure, axes, title or 'parameter estimates', axis.label)


# -- (c) measured against specified performance ---------------------------------------------------
def _finite_number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def performance_figure(data: BagData, axis: TimeAxis, title: str = '') -> Figure:
    """The supervisor's measurements (solid) against its targets (dashed), thesis ch. 10."""
    if 'supervisor/performance' not in data:
        msg = f'performance: {data.path} has no /supervisor/performance (no supervisor ran)'
        raise NothingToPlotError(msg)
    perf = data.series('supervisor/performance')
    targets = data.params.get('/supervisor', {})
    rows = []
    for column, target_name, label in _PERFORMANCE:
        if column not in perf.labels:
            continue
        values = perf.column(column)
        target = _finite_number(targets.get(target_name))
        if np.isfinite(values).any() or target is not None:
            rows.append((column, target_name, label, values, target))
    if not rows:
        msg = f'performance: /supervisor/performance of {data.path} measured nothing'
        raise NothingToPlotError(msg)
    figure, axes = new_figure(len(rows))
    x = axis.x(perf)
    for ax, (column, target_name, label, values, target) in zip(axes, rows, strict=True):
        ax.step(x, values, where='post', color='black', linewidth=1.0, label=f'measured {column}')
        if target is not None:
            ax.axhline(target, color='black', linestyle='--', linewidth=0.9, label=target_name)
        ax.set_ylabel(label)
        ax.legend(loc='best', frameon=False, fontsize='small')
    return _finish(figure, axes, title or 'measured against specified performance', axis.label)


# -- (d) tuning parameters ----------------------------------------------------------------------
def knob_values(value: Any) -> list[float]:
    """A tuning parameter's value as numbers: a number itself; a polynomial (text or a list of
    coefficients) its z-plane roots (real part when real, else the modulus), largest first."""
    from gpc_ros.core.poly import parse_poly, roots  # noqa: PLC0415

    if isinstance(value, bool):
        return [float(value)]
    if isinstance(value, int | float):
        return [float(value)]
    if isinstance(value, str):
        try:
            return [float(value)]
        except ValueError:
            pass
    try:
        poly = parse_poly(value if isinstance(value, str) else [float(v) for v in value])
    except (TypeError, ValueError):
        return []
    zs = sorted(roots(poly), key=lambda z: -abs(z))
    return [float(z.real) if abs(z.imag) < 1e-12 else float(abs(z)) for z in zs]


def _parameter_value(value: Any) -> Any:
    """The Python value of an ``rcl_interfaces/msg/ParameterValue`` (deserialised by rosbags)."""
    kind = int(value.type)
    fields = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
              6: 'bool_array_value', 7: 'integer_array_value', 8: 'double_array_value',
              9: 'string_array_value'}  # fmt: skip
    name = fields.get(kind)
    if name is None:
        return None
    raw = getattr(value, name)
    return list(raw) if kind >= 6 else raw


def supervisor_decisions(data: BagData) -> list[tuple[int, dict[str, Any]]]:
    """``(first sample the change applies to, {parameter: value})`` of each supervisor decision
    that changed the controller (``/supervisor/decision``).

    The supervisor node, and the in-process run since issue 15 item 8, write
    ``'<t> <kind>: <reason> {...}'`` (:func:`gpc_ros.scenario.layouts.parse_decision`) with
    ``t`` the sample it decided in (the change applies from ``t + 1``); only the names are
    taken from it, the values come from ``/parameter_events``. An older in-process bag stores
    the YAML of ``{sample: t, name: value}`` with ``t`` the first sample under the new tuning.
    """
    if 'supervisor/decision' not in data:
        return []
    out: list[tuple[int, dict[str, Any]]] = []
    for text in data.series('supervisor/decision').values:
        parts = parse_decision(text)
        if parts is not None:
            if parts.kind not in NOT_APPLIED:
                out.append((parts.sample + 1, dict.fromkeys(parts.changes)))
            continue
        try:
            document = yaml.safe_load(text)
        except yaml.YAMLError:
            continue
        if isinstance(document, Mapping) and isinstance(document.get('sample'), int):
            changes = {str(k): v for k, v in document.items() if k != 'sample'}
            out.append((int(document['sample']), changes))
    return out


def tuning_changes(data: BagData, node: str = '/controller') -> list[tuple[int, str, Any]]:
    """``(sample, parameter, value)`` of every change of ``node``'s parameters in the run;
    ``sample`` is the first sample under the new value.

    From ``/parameter_events`` (a node-stack bag). A change the supervisor made is placed by
    its decision (:func:`supervisor_decisions`: exact); any other change by the receive stamp
    of its event (the sample during which the recorder got it, which may lag under load).
    Without parameter events (an in-process bag): the supervisor decisions themselves.
    """
    decisions = supervisor_decisions(data)
    changes: list[tuple[int, str, Any]] = []
    if PARAMETER_EVENTS in data:
        events = data.series(PARAMETER_EVENTS)
        unmatched = [(sample, set(names)) for sample, names in decisions]
        for stamp_sample, msg in zip(events.samples, events.values, strict=True):
            if getattr(msg, 'node', '') != node or not msg.changed_parameters:
                continue
            names = {str(p.name) for p in msg.changed_parameters}
            match = next((d for d in unmatched if d[1] == names), None)
            sample = int(stamp_sample)
            if match is not None:
                unmatched.remove(match)
                sample = match[0]
            for param in msg.changed_parameters:
                changes.append((sample, str(param.name), _parameter_value(param.value)))
        if changes:
            return changes
    return [(sample, name, v) for sample, values in decisions for name, v in values.items()]


@dataclass(frozen=True)
class Knob:
    """One tuning parameter over the run: ``values[i]`` (one column per number, see
    :func:`knob_values`) holds from ``samples[i]`` on."""

    name: str
    samples: FloatArray
    values: FloatArray
    polynomial: bool


def _is_polynomial(value: Any) -> bool:
    # Number parameters are numbers; polynomial parameters are text ('1.0' is the constant 1)
    # or, in an in-process bag's decisions, coefficient lists.
    return isinstance(value, str | list | tuple | np.ndarray)


def tuning_trajectories(data: BagData) -> list[Knob]:
    """Every changed controller parameter, held from the snapshot (sample 0) through each
    change."""
    changes = tuning_changes(data)
    start = data.params.get('/controller', {})
    knobs: list[Knob] = []
    for name in dict.fromkeys(name for _, name, _ in changes):
        points = [(0, start[name])] if name in start else []
        points += [(s, v) for s, n, v in changes if n == name]
        rows = [knob_values(v) for _, v in points]
        width = max((len(r) for r in rows), default=0)
        if width == 0:
            continue
        values = np.full((len(rows), width), np.nan)
        for i, row in enumerate(rows):
            values[i, : len(row)] = row
        polynomial = any(_is_polynomial(v) for _, v in points)
        samples = np.asarray([s for s, _ in points], dtype=float)
        knobs.append(Knob(name, samples, values, polynomial))
    return knobs


def tuning_figure(data: BagData, axis: TimeAxis, title: str = '') -> Figure:
    """The controller's tuning parameters over the run (held between changes, to the end)."""
    knobs = tuning_trajectories(data)
    if not knobs:
        msg = (
            f'tuning: {data.path} records no change of a controller parameter '
            '(no /parameter_events of /controller, no supervisor decisions)'
        )
        raise NothingToPlotError(msg)
    figure, axes = new_figure(len(knobs))
    last = max(data.n_samples - 1, 0)
    for ax, knob in zip(axes, knobs, strict=True):
        # One more point at the end of the run, so the last value is drawn as held.
        x = axis.at(np.append(knob.samples, max(last, knob.samples[-1])))
        for i in range(knob.values.shape[1]):
            label = f'{knob.name} root {i + 1}' if knob.polynomial else knob.name
            ax.step(x, np.append(knob.values[:, i], knob.values[-1, i]), where='post',
                    color='black', linewidth=1.0, linestyle=('-', '--', ':')[i % 3],
                    label=label)  # fmt: skip
        ax.set_ylabel(f'{knob.name} roots' if knob.polynomial else knob.name)
        ax.legend(loc='best', frameon=False, fontsize='small')
    return _finish(figure, axes, title or 'tuning parameters', axis.label)


# -- any topics ---------------------------------------------------------------------------------
def parse_topic_spec(spec: str) -> tuple[str, str | None]:
    """``'model:b[0]'`` -> ``('model', 'b[0]')``; ``'y'`` -> ``('y', None)``."""
    topic, sep, column = spec.partition(':')
    if not topic or (sep and not column):
        msg = f'--topics: expected TOPIC or TOPIC:COLUMN, got {spec!r}'
        raise BagError(msg)
    return topic, column or None


def check_topics(data: BagData, specs: Sequence[str]) -> list[tuple[TopicSeries, str | None]]:
    """The series (and column) of each ``--topics`` entry; an unknown or non-numeric topic or
    column is a :class:`BagError` naming it."""
    chosen = []
    for spec in specs:
        topic, column = parse_topic_spec(spec)
        if topic not in data:
            numeric = sorted(t for t, s in data.topics.items() if s.msgtype in NUMERIC_TYPES)
            msg = f'--topics: no topic {topic!r} in {data.path} (numeric topics: {numeric})'
            raise BagError(msg)
        series = data.series(topic)
        if series.msgtype not in NUMERIC_TYPES:
            msg = f'--topics: {series.topic} is {series.msgtype}, not a numeric signal'
            raise BagError(msg)
        if column is not None and column not in series.labels:
            msg = f'--topics: {series.topic} has no column {column!r} (columns: {series.labels})'
            raise BagError(msg)
        if len(series) == 0:
            msg = f'--topics: {series.topic} has no messages in {data.path}'
            raise BagError(msg)
        chosen.append((series, column))
    return chosen


def topics_figure(data: BagData, specs: Sequence[str], axis: TimeAxis, title: str = '') -> Figure:
    """One axis per ``--topics`` entry: a Float64 topic, every column of a Float64MultiArray,
    or one column (``TOPIC:COLUMN``)."""
    chosen = check_topics(data, specs)
    figure, axes = new_figure(len(chosen))
    for ax, (series, column) in zip(axes, chosen, strict=True):
        x = axis.x(series)
        values = np.asarray(series.values, dtype=float)
        if values.ndim == 1:
            ax.plot(x, values, color='black', linewidth=1.0, label=series.topic)
        else:
            columns = [column] if column is not None else list(series.labels)
            for label in columns:
                ax.plot(x, series.column(label), linewidth=1.0, label=label)
        ax.set_ylabel(series.topic if column is None else f'{series.topic}:{column}')
    axis.shade(axes)
    for ax in axes:
        ax.legend(loc='best', frameon=False, fontsize='small', ncol=2)
    return _finish(figure, axes, title, axis.label)


# -- all of them --------------------------------------------------------------------------------
_BUILDERS = {
    'output': output_figure_of_bag,
    'parameters': parameter_figure,
    'performance': performance_figure,
    'tuning': tuning_figure,
}


def bag_figures(
    data: BagData,
    *,
    figures: Sequence[str] | None = None,
    topics: Sequence[str] = (),
    samples: bool = False,
) -> dict[str, Figure]:
    """The figures of a bag by name (:data:`FIGURES`, plus ``topics`` for ``topics``).

    ``figures=None`` builds every standard figure the bag has data for (``topics`` given: only
    that one); named figures must all be possible.

    Raises
    ------
    BagError
        A named figure without its data, an unknown figure or topic, or nothing to plot.
    """
    axis = TimeAxis.of(data, samples=samples)
    title = data.path.name
    out: dict[str, Figure] = {}
    if figures is not None:
        unknown = [f for f in figures if f not in _BUILDERS]
        if unknown:
            msg = f'--figures: unknown {unknown} (figures: {", ".join(FIGURES)})'
            raise BagError(msg)
    if topics:
        out['topics'] = topics_figure(data, topics, axis, title)
    wanted = list(figures) if figures is not None else ([] if topics else list(FIGURES))
    missing: list[str] = []
    for name in wanted:
        try:
            out[name] = _BUILDERS[name](data, axis, title if name == 'output' else '')
        except NothingToPlotError as exc:
            if figures is not None:
                raise
            missing.append(str(exc))
    if not out:
        msg = f'nothing to plot in {data.path}: ' + '; '.join(missing)
        raise NothingToPlotError(msg)
    return out


def figure_paths(names: Sequence[str], out: Path) -> dict[str, Path]:
    """Where each figure goes: ``out/<name>.png`` for a directory; a ``.png`` ``out`` takes a
    single figure itself, several as ``<stem>-<name>.png`` beside it."""
    if out.suffix.lower() == '.png':
        if len(names) == 1:
            return {names[0]: out}
        return {name: out.with_name(f'{out.stem}-{name}.png') for name in names}
    return {name: out / f'{name}.png' for name in names}


# -- the command --------------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    """Add ``plot`` to the ``gpc-ros bag`` parser."""
    helptext = 'PNG figures of a run: output/control, estimates, performance, tuning'
    parser = subparsers.add_parser('plot', help=helptext, description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', type=Path, help='bag directory or .mcap file')
    parser.add_argument(
        '--out', type=Path,
        help='directory for <figure>.png, or FILE.png (default: <BAG>-plots next to the bag)',
    )  # fmt: skip
    parser.add_argument(
        '--figures', nargs='+', metavar='FIGURE',
        help=f'only these (of {", ".join(FIGURES)}); default every one the bag has data for',
    )  # fmt: skip
    parser.add_argument(
        '--topics', nargs='+', default=[], metavar='TOPIC[:COLUMN]',
        help='plot these recorded numeric signals (topics.png)',
    )  # fmt: skip
    parser.add_argument('--samples', action='store_true', help='x axis in samples, not s')
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``gpc-ros bag plot``; returns the exit code."""
    names = args.figures if args.figures is not None else ([] if args.topics else FIGURES)
    wanted = [t for name in names for t in FIGURE_TOPICS.get(name, ())]
    wanted += [parse_topic_spec(spec)[0] for spec in args.topics]
    data = read_bag(args.bag, topics=wanted)
    figures = bag_figures(data, figures=args.figures, topics=args.topics, samples=args.samples)
    out = args.out if args.out is not None else args.bag.with_name(args.bag.name + '-plots')
    for name, path in figure_paths(list(figures), out).items():
        print(f'{name}: {save_figure(figures[name], path)}')
    return 0

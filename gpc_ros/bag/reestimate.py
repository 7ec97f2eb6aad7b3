"""``gpc-ros bag reestimate BAG``: the estimator run offline on a recorded run, other settings.

The what-if the thesis did by repeating experiments: the recorded ``y`` and ``u_applied`` go
through :class:`gpc_ros.estimation.recursive.RecursiveEstimator` with the recorded estimator
settings (the
``/estimator`` parameter snapshot) overridden by the options (``--C_e``, ``--trace``, ``--na``,
``--nb``, ``--els``/``--nc``, ``--set NAME=VALUE`` for any other
:class:`gpc_ros.estimation.config.EstimatorConfig` field), and the resulting parameter
trajectories
and prediction errors are shown beside the recorded ones (``/model``, ``/prediction_error``).

Sample alignment (the estimator node's, :mod:`gpc_ros.core.contracts`): message ``t`` of ``/y`` is
``y(t)``, message ``t`` of ``/u_applied`` is ``u_applied(t-1)`` (the plant publishes what it held
over the last sample) and message ``t`` of ``/setpoint`` is ``w(t)``; sample ``t`` is one
``estimator.update(u_applied(t-1), y(t), setpoint=w(t))``, whose estimate is message ``t`` of
``/model``. The scenario's timed estimator settings changes (``events`` of the ``/scenario``
snapshot addressed to ``estimator``) are applied before the update of their sample, as the
in-process loop applies them; the options override the settings at the start only.

This module does not import rclpy.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import yaml

from gpc_ros.bag.io import BagData, BagError, read_bag
from gpc_ros.core.settings import apply_values, current_values, field_specs, parse_event
from gpc_ros.estimation.config import EstimatorConfig
from gpc_ros.estimation.recursive import RecursiveEstimator
from gpc_ros.scenario.layouts import model_parts
from gpc_ros.scenario.params_files import coerce_value

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FloatArray = npt.NDArray[np.float64]

INPUT_TOPICS = ('/y', '/u_applied')
READ_TOPICS = ('/y', '/u_applied', '/setpoint', '/model', '/prediction_error')


@dataclass(frozen=True)
class Estimates:
    """Parameter trajectories of one estimator run: ``theta[t]`` is the estimate after sample
    ``t``, columns named ``labels`` (``a1.. b0.. c1..``)."""

    labels: tuple[str, ...]
    theta: FloatArray
    prediction_error: FloatArray
    accepted: npt.NDArray[np.bool_]

    @property
    def n_samples(self) -> int:
        return int(self.theta.shape[0])

    def final(self) -> dict[str, float]:
        return {k: float(v) for k, v in zip(self.labels, self.theta[-1], strict=True)}

    def prediction_error_variance(self) -> float:
        finite = self.prediction_error[np.isfinite(self.prediction_error)]
        return float(np.var(finite)) if finite.size else math.nan


def part_labels(parts: Sequence[tuple[str, int]]) -> tuple[str, ...]:
    """``a1..a_na, b0..b_nb, c1..c_nc`` of a ``model`` layout (``accepted`` left out)."""
    labels: list[str] = []
    for name, size in parts:
        if name in ('a', 'b', 'c'):
            first = 0 if name == 'b' else 1
            labels += [f'{name}{first + i}' for i in range(size)]
    return tuple(labels)


# -- settings -----------------------------------------------------------------------------------
def recorded_config(data: BagData) -> EstimatorConfig:
    """The estimator's settings at the start of the run (``/estimator`` snapshot; defaults for
    what the snapshot does not hold, and for a bag without one)."""
    values = data.params.get('/estimator', {})
    try:
        config: EstimatorConfig = apply_values(EstimatorConfig(), values, ignore_unknown=True)
    except ValueError as exc:
        msg = f'bag {data.path}: the /estimator snapshot is not a valid estimator config ({exc})'
        raise BagError(msg) from None
    return config


def estimator_events(data: BagData) -> dict[int, list[tuple[str, Any]]]:
    """Sample -> ``[(parameter, value)]`` of the scenario's events addressed to the estimator."""
    scenario = data.params.get('/scenario', {})
    texts = scenario.get('events', [])
    ts = scenario.get('sample_time_s', data.sample_time_s)
    if not isinstance(texts, list) or not texts:
        return {}
    if not (isinstance(ts, int | float) and math.isfinite(ts) and ts > 0):
        msg = f'bag {data.path}: scenario events but no sample time to place them'
        raise BagError(msg)
    events: dict[int, list[tuple[str, Any]]] = {}
    for text in texts:
        time_s, node, param, value = parse_event(str(text))
        if node == 'estimator':
            events.setdefault(round(time_s / float(ts)), []).append((param, value))
    return events


def _coerced(config: EstimatorConfig, changes: Mapping[str, Any]) -> dict[str, Any]:
    specs, _ = field_specs(config)
    out: dict[str, Any] = {}
    for name, value in changes.items():
        spec = specs.get(name)
        if spec is None:
            msg = f'{name}: not an estimator setting (settings: {", ".join(sorted(specs))})'
            raise BagError(msg)
        out[name] = coerce_value(spec.kind, value)
    return out


def override(config: EstimatorConfig, changes: Mapping[str, Any]) -> EstimatorConfig:
    """``config`` with parameter-form values applied (YAML values coerced as the scenario node
    does); an unknown name or a bad value is a :class:`BagError` naming it."""
    try:
        new: EstimatorConfig = apply_values(config, _coerced(config, changes))
    except ValueError as exc:
        msg = f'estimator setting: {exc}'
        raise BagError(msg) from None
    return new


def changed_settings(old: EstimatorConfig, new: EstimatorConfig) -> dict[str, tuple[Any, Any]]:
    """Parameter name -> ``(recorded, new)`` for every setting that differs."""
    a, b = current_values(old), current_values(new)
    return {k: (a.get(k), b[k]) for k in b if not _same(a.get(k), b[k])}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


# -- the runs -----------------------------------------------------------------------------------
def _inputs(data: BagData) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    missing = [t for t in INPUT_TOPICS if t not in data]
    if missing:
        msg = f'bag {data.path}: no {", ".join(missing)} (reestimate needs /y and /u_applied)'
        raise BagError(msg)
    y = np.asarray(data.series('y').values, dtype=float)
    u = np.asarray(data.series('u_applied').values, dtype=float)
    n = min(y.size, u.size)
    if n == 0:
        msg = f'bag {data.path}: /y and /u_applied hold no sample'
        raise BagError(msg)
    w: FloatArray | None = None
    if 'setpoint' in data:
        w = np.full(n, np.nan)
        values = np.asarray(data.series('setpoint').values, dtype=float)[:n]
        w[: values.size] = values
    return y[:n], u[:n], w


def reestimate(
    data: BagData, config: EstimatorConfig, *, events: bool = True, n_samples: int | None = None
) -> Estimates:
    """Run :class:`RecursiveEstimator` with ``config`` over the bag's samples (module docstring).

    Parameters
    ----------
    data
        The bag (needs ``/y`` and ``/u_applied``; ``/setpoint`` drives the setpoint inflation).
    config
        The settings at sample 0.
    events
        Apply the scenario's estimator events (see :func:`estimator_events`).
    n_samples
        Stop after this many samples (default: every sample with both ``y`` and ``u_applied``).
    """
    y, u, w = _inputs(data)
    n = y.size if n_samples is None else min(y.size, n_samples)
    timed = estimator_events(data) if events else {}
    estimator = RecursiveEstimator(config)
    rows: list[list[float]] = []
    errors = np.empty(n)
    accepted = np.empty(n, dtype=bool)
    labels: tuple[str, ...] = ()
    for t in range(n):
        for name, value in timed.get(t, ()):
            estimator.retune(override(estimator.config, {name: value}))
        setpoint = None if w is None else float(w[t])
        est = estimator.update(float(u[t]), float(y[t]), setpoint=setpoint)
        # The layout the node publishes (model_parts): the same floats the bag holds.
        parts = model_parts(est, estimator.config)
        labels = part_labels([(k, len(v)) for k, v in parts])
        rows.append([v for k, vs in parts if k != 'accepted' for v in vs])
        errors[t] = float(est.prediction_error)
        accepted[t] = bool(est.accepted)
    return Estimates(labels, np.asarray(rows, dtype=float), errors, accepted)


def recorded_estimates(data: BagData) -> Estimates | None:
    """The estimates the run's estimator published (``/model``, ``/prediction_error``)."""
    if 'model' not in data or len(data.series('model')) == 0:
        return None
    model = data.series('model')
    parts = [(k, s) for k, s in model.parts if k in ('a', 'b', 'c')]
    theta = np.hstack([model.part(k) for k, _ in parts]) if parts else np.zeros((len(model), 0))
    n = theta.shape[0]
    errors = np.full(n, np.nan)
    if 'prediction_error' in data:
        values = np.asarray(data.series('prediction_error').values, dtype=float)[:n]
        errors[: values.size] = values
    accepted = np.ones(n, dtype=bool)
    if 'accepted' in model.labels:
        accepted = model.column('accepted') > 0.5
    return Estimates(part_labels(parts), theta, errors, accepted)


@dataclass(frozen=True)
class Comparison:
    """A reestimate beside the recorded estimates."""

    bag: Path
    config: EstimatorConfig
    changed: dict[str, tuple[Any, Any]]
    new: Estimates
    recorded: Estimates | None

    def max_difference(self) -> float:
        """Largest ``|θ_new - θ_recorded|`` over the common samples and parameters (NaN when
        the structures differ or nothing was recorded)."""
        if self.recorded is None or self.recorded.labels != self.new.labels:
            return math.nan
        n = min(self.new.n_samples, self.recorded.n_samples)
        if n == 0 or not self.new.labels:
            return math.nan
        return float(np.max(np.abs(self.new.theta[:n] - self.recorded.theta[:n])))

    def as_dict(self) -> dict[str, Any]:
        def side(est: Estimates | None) -> dict[str, Any] | None:
            if est is None:
                return None
            return {
                'samples': est.n_samples,
                'final': est.final(),
                'prediction_error_variance': _json_float(est.prediction_error_variance()),
                'rejected_updates': int(np.count_nonzero(~est.accepted)),
            }

        return {
            'bag': str(self.bag),
            'settings': {k: _plain(v) for k, v in current_values(self.config).items()},
            'changed': {k: [_plain(a), _plain(b)] for k, (a, b) in self.changed.items()},
            'reestimated': side(self.new),
            'recorded': side(self.recorded),
            'max_abs_difference': _json_float(self.max_difference()),
        }


def _json_float(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _plain(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def compare(
    data: BagData, changes: Mapping[str, Any] | None = None, *, events: bool = True
) -> Comparison:
    """Reestimate with the recorded settings overridden by ``changes`` (parameter form)."""
    base = recorded_config(data)
    config = override(base, changes or {})
    new = reestimate(data, config, events=events)
    return Comparison(
        data.path, config, changed_settings(base, config), new, recorded_estimates(data)
    )


# -- output -------------------------------------------------------------------------------------
def _cell(value: float | None) -> str:
    return '-' if value is None or not math.isfinite(value) else f'{value:.6g}'


def format_comparison(result: Comparison) -> str:
    """The terminal table: final estimates, prediction-error variance, largest difference."""
    lines = [f'reestimate of {result.bag}: {result.new.n_samples} samples']
    if result.changed:
        for name, (old, new) in result.changed.items():
            lines.append(f'  {name}: {old!r} -> {new!r}')
    else:
        lines.append('  the recorded estimator settings')
    rec = result.recorded
    rec_final = rec.final() if rec is not None else {}
    new_final = result.new.final()
    labels = list(dict.fromkeys([*(rec.labels if rec else ()), *result.new.labels]))
    header = f'{"":<28}{"recorded":>14}{"reestimated":>14}{"difference":>14}'
    lines += ['', header]
    for label in labels:
        a, b = rec_final.get(label), new_final.get(label)
        diff = b - a if a is not None and b is not None else None
        lines.append(f'{"final " + label:<28}{_cell(a):>14}{_cell(b):>14}{_cell(diff):>14}')
    a_var = rec.prediction_error_variance() if rec is not None else None
    b_var = result.new.prediction_error_variance()
    lines.append(f'{"prediction-error variance":<28}{_cell(a_var):>14}{_cell(b_var):>14}')
    a_rej = int(np.count_nonzero(~rec.accepted)) if rec is not None else None
    b_rej = int(np.count_nonzero(~result.new.accepted))
    lines.append(f'{"rejected updates":<28}{"-" if a_rej is None else a_rej:>14}{b_rej:>14}')
    lines.append(f'{"max |θ - θ_recorded|":<28}{"":>14}{_cell(result.max_difference()):>14}')
    if rec is None:
        lines.append('(the bag has no /model: nothing recorded to compare with)')
    return '\n'.join(lines)


def comparison_figure(result: Comparison, sample_time_s: float) -> Figure:
    """Parameter trajectories (one axis per polynomial) and prediction errors, recorded
    (thick grey) beside reestimated (thin black)."""
    from gpc_ros.bag.plot import new_figure  # noqa: PLC0415

    ts = sample_time_s if math.isfinite(sample_time_s) and sample_time_s > 0 else 1.0
    rec = result.recorded
    groups = list(dict.fromkeys(label[0] for label in result.new.labels))
    figure, axes = new_figure(len(groups) + 1)
    # Recorded: thick grey; reestimated: thin black; the parameters of a polynomial by style.
    styles = ('-', '--', ':', '-.')
    for side, est, color, width in (
        ('recorded', rec, '0.6', 2.2),
        ('reestimated', result.new, 'black', 1.0),
    ):
        if est is None:
            continue
        x = np.arange(est.n_samples) * ts
        for ax, group in zip(axes, groups, strict=False):
            members = [i for i, label in enumerate(est.labels) if label[0] == group]
            for k, i in enumerate(members):
                ax.plot(x, est.theta[:, i], color=color, linestyle=styles[k % len(styles)],
                        linewidth=width, label=f'{est.labels[i]} {side}')  # fmt: skip
        axes[-1].plot(x, est.prediction_error, color=color, linewidth=width * 0.9, label=side)
    for ax, group in zip(axes, groups, strict=False):
        ax.set_ylabel(f'{group}_i')
        ax.legend(loc='best', frameon=False, fontsize='x-small', ncol=2)
    axes[-1].set_ylabel('prediction error')
    axes[-1].legend(loc='best', frameon=False, fontsize='small')
    axes[-1].set_xlabel('time [s]' if ts == sample_time_s else 'sample')
    axes[0].set_title(f'reestimate of {result.bag.name}', fontsize='medium')
    figure.tight_layout()
    return figure


# -- the command --------------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    """Add ``reestimate`` to the ``gpc-ros bag`` parser."""
    helptext = 'run the estimator offline on the recorded y and u with other settings'
    parser = subparsers.add_parser(
        'reestimate', help=helptext, description=__doc__.split('\n\n')[0]
    )
    parser.add_argument('bag', type=Path, help='bag directory or .mcap file')
    parser.add_argument('--C_e', help="regressor filter C_e, e.g. '(1-0.8q^-1)^2'")
    parser.add_argument('--trace', type=float, help='target trace tr_0 of P')
    parser.add_argument('--na', type=int, help='order of A')
    parser.add_argument('--nb', type=int, help='order of B (dead time included)')
    method = parser.add_mutually_exclusive_group()
    method.add_argument('--els', action='store_true', help='extended least squares (nc 1)')
    method.add_argument('--rls', action='store_true', help='recursive least squares')
    parser.add_argument('--nc', type=int, help='order of C_hat (ELS)')
    parser.add_argument(
        '--set', action='append', default=[], metavar='NAME=VALUE',
        help='any other estimator setting, VALUE as YAML (repeatable)',
    )  # fmt: skip
    parser.add_argument(
        '--no-events', action='store_true',
        help="ignore the scenario's timed estimator settings changes",
    )  # fmt: skip
    parser.add_argument('--json', action='store_true', help='print the comparison as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='trajectories beside the recorded')
    parser.set_defaults(func=run)


def changes_of(args: argparse.Namespace) -> dict[str, Any]:
    """The settings the options change (parameter form)."""
    changes: dict[str, Any] = {}
    for entry in args.set:
        name, sep, text = entry.partition('=')
        if not sep or not name.strip():
            msg = f'--set: expected NAME=VALUE, got {entry!r}'
            raise BagError(msg)
        try:
            changes[name.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            changes[name.strip()] = text
    for name in ('C_e', 'trace', 'na', 'nb', 'nc'):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    if args.els:
        changes['method'] = 'els'
        changes.setdefault('nc', 1)
    if args.rls:
        changes['method'] = 'rls'
        changes.setdefault('nc', 0)
    return changes


def run(args: argparse.Namespace) -> int:
    """``gpc-ros bag reestimate``; returns the exit code."""
    if args.plot and not str(args.plot).lower().endswith('.png'):
        msg = f'--plot: expected a .png file name, got {args.plot!r}'
        raise BagError(msg)
    changes = changes_of(args)
    data = read_bag(args.bag, topics=READ_TOPICS)
    result = compare(data, changes, events=not args.no_events)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(format_comparison(result))
    if args.plot:
        from gpc_ros.bag.plot import save_figure  # noqa: PLC0415

        path = save_figure(comparison_figure(result, data.sample_time_s), args.plot)
        if not args.json:
            print(f'plot: {path}')
    return 0


__all__ = [
    'Comparison',
    'Estimates',
    'compare',
    'comparison_figure',
    'estimator_events',
    'format_comparison',
    'recorded_config',
    'recorded_estimates',
    'reestimate',
]

"""The output of ``gpc-ros analyze``: the records the command builds and their text and figures.

It holds the records :mod:`gpc_ros.cli.analyze` hands on (the true process, the sweep, the built
controller), the text report of a design and of a sweep (plain or one JSON record per sweep
point), and the figures in the style of the thesis (root loci 5.1.3, Bode magnitudes 5.1.4).
It may import :mod:`gpc_ros.cli.main` (for ``UsageError``), the control and analysis layers below
``cli``, NumPy, SciPy and (lazily, for ``--plot``) matplotlib; never the command module.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from gpc_ros.cli.main import UsageError
from gpc_ros.control.constrained_gpc import GPCConstraints
from gpc_ros.control.control_law import RSTLaw
from gpc_ros.core.poly import Poly, format_poly, roots
from gpc_ros.sim import analysis

# ------------------------------------------------------------------------------------------
# The records the command builds.


@dataclass(frozen=True)
class _Process:
    A: Poly
    B: Poly
    sample_time_s: float
    label: str


@dataclass(frozen=True)
class _SweepSpec:
    name: str
    values: list[float]
    integer: bool


@dataclass(frozen=True)
class _Built:
    """A controller for the model: the nominal law and a design function for sweeps."""

    law: RSTLaw
    names: analysis.LawNames
    design: Callable[..., RSTLaw]
    lam: float | None = None
    lam_start: float | None = None
    extra: dict[str, analysis.JSONValue] = dataclasses.field(default_factory=dict)
    constraints: GPCConstraints = dataclasses.field(default_factory=GPCConstraints)


# ------------------------------------------------------------------------------------------
# Text output.


def _point_report(
    point: analysis.SweepPoint,
    *,
    spec: _SweepSpec,
    built: _Built,
    plant: _Process,
    model: tuple[Poly, Poly],
    extra: dict[str, analysis.JSONValue],
) -> dict[str, analysis.JSONValue]:
    value: analysis.JSONValue = int(point.value) if spec.integer else point.value
    head: dict[str, analysis.JSONValue] = {'parameter': spec.name, 'value': value}
    if point.law is None:
        failed: dict[str, analysis.JSONValue] = {
            'poles': [],
            'max_abs_pole': None,
            'stable': False,
            'error': point.error,
        }
        return {**head, **failed, **extra}
    report = analysis.design_report(
        point.law, plant.A, plant.B, model=model, names=built.names, extra=extra
    )
    return {**head, **report}


def _format_pole(z: complex) -> str:
    if abs(z.imag) < 5e-5:
        return f'{z.real:.4f}'
    sign = '+' if z.imag >= 0 else '-'
    return f'{z.real:.4f}{sign}{abs(z.imag):.4f}i'


def _format_poles(poles: analysis.ComplexArray) -> str:
    return ', '.join(_format_pole(complex(z)) for z in poles) or 'none'


def _print_report(built: _Built, plant: _Process, model: tuple[Poly, Poly]) -> None:
    loop = analysis.closed_loop(built.law, plant.A, plant.B)
    names = built.names
    print(f'plant: {plant.label}   model: ({format_poly(model[1])})/({format_poly(model[0])})')
    print(f'closed-loop poles: {_format_poles(loop.poles)}')
    print(f'max |pole|: {loop.max_abs_pole:.6g}   stable: {loop.stable}')
    for key, poly in ((names.T, built.law.T), (names.R, built.law.R), (names.S, built.law.S)):
        print(f'{key}: {format_poly(poly, digits=6)}')
    if built.lam is not None:
        print(f'lam: {built.lam:.6g}')
    if built.lam_start is not None:
        print(f'lam_start: {built.lam_start:.6g}')


def _print_sweep(result: analysis.Sweep, spec: _SweepSpec) -> None:
    print(f'{spec.name:>10}  {"max |pole|":>10}  stable  poles')
    previous: bool | None = None
    for point in result.points:
        value = f'{int(point.value)}' if spec.integer else f'{point.value:.6g}'
        if point.loop is None:
            radius, detail = 'n/a', point.error
        else:
            radius, detail = f'{point.loop.max_abs_pole:.6f}', _format_poles(point.loop.poles)
        marker = (
            ' <- stability changes' if previous is not None and point.stable != previous else ''
        )
        print(f'{value:>10}  {radius:>10}  {point.stable!s:>6}  {detail}{marker}')
        previous = point.stable


# ------------------------------------------------------------------------------------------
# Plots in the style of the thesis figures (root loci 5.1.3, Bode magnitudes 5.1.4).


def _new_figure(width: float, height: float) -> Any:
    # Imported here: matplotlib costs a second at start-up and only --plot needs it.
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415
    from matplotlib.figure import Figure  # noqa: PLC0415

    figure = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(figure)  # the Agg canvas: no display, no global pyplot state
    return figure


def _save(figure: Any, path: str) -> None:
    try:
        figure.savefig(path)
    except OSError as exc:
        msg = f'--plot: cannot write {path!r} ({exc.strerror or exc})'
        raise UsageError(msg) from None


def _root_locus_plot(result: analysis.Sweep, spec: _SweepSpec, plant: _Process, path: str) -> None:
    """Closed-loop poles (small squares or lines), open-loop poles (large squares), zeros (o)."""
    figure = _new_figure(6.0, 6.0)
    ax = figure.add_subplot(1, 1, 1)
    theta = np.linspace(0.0, 2.0 * math.pi, 361)
    ax.plot(np.cos(theta), np.sin(theta), color='0.4', linewidth=0.8, label='unit circle')
    ax.axhline(0.0, color='0.8', linewidth=0.5)
    ax.axvline(0.0, color='0.8', linewidth=0.5)
    pole_sets = [p.loop.poles for p in result.points if p.loop is not None]
    values = [p.value for p in result.points if p.loop is not None]
    if pole_sets:
        all_poles = np.concatenate(pole_sets)
        colours = np.concatenate(
            [np.full(ps.size, v) for ps, v in zip(pole_sets, values, strict=True)]
        )
        if not spec.integer:
            for track in _tracks(pole_sets):
                ax.plot(track.real, track.imag, color='tab:blue', linewidth=1.0)
        scatter = ax.scatter(
            all_poles.real,
            all_poles.imag,
            c=colours,
            cmap='viridis',
            marker='s',
            s=10,
            label='closed-loop poles',
        )
        figure.colorbar(scatter, ax=ax, label=spec.name, shrink=0.8)
    ol_poles = roots(plant.A)
    ol_zeros = roots(np.trim_zeros(plant.B, 'f'))
    ax.scatter(
        ol_poles.real,
        ol_poles.imag,
        marker='s',
        s=80,
        facecolors='none',
        edgecolors='black',
        label='open-loop poles',
    )
    if ol_zeros.size:
        ax.scatter(
            ol_zeros.real,
            ol_zeros.imag,
            marker='o',
            s=60,
            facecolors='none',
            edgecolors='tab:red',
            label='open-loop zeros',
        )
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('Re z')
    ax.set_ylabel('Im z')
    first, last = spec.values[0], spec.values[-1]
    ax.set_title(f'Root locus, {plant.label}: {spec.name} from {first:g} to {last:g}')
    ax.legend(loc='lower left', fontsize='small')
    ax.grid(True, linewidth=0.3)
    _save(figure, path)


def _tracks(pole_sets: list[analysis.ComplexArray]) -> list[analysis.ComplexArray]:
    """Continuous loci: join each pole to its nearest match at the next parameter value.

    A set with fewer poles lost exact trailing zeros of ``Φ``: roots at the origin, so the sets
    are padded with zeros to one size before matching.
    """
    size = max(ps.size for ps in pole_sets)
    padded = [
        np.concatenate([ps, np.zeros(size - ps.size, dtype=np.complex128)]) for ps in pole_sets
    ]
    tracks = [[complex(z)] for z in padded[0]]
    for nxt in padded[1:]:
        last = np.array([t[-1] for t in tracks])
        rows, cols = linear_sum_assignment(np.abs(last[:, None] - nxt[None, :]))
        for r, c in zip(rows, cols, strict=True):
            tracks[int(r)].append(complex(nxt[int(c)]))
    return [np.asarray(t, dtype=np.complex128) for t in tracks]


def _bode_plot(built: _Built, plant: _Process, path: str) -> None:
    """|G_ud| and |G_yd| against normalised frequency ωT_s (Figs 5.10a, b)."""
    response = analysis.frequency_response(built.law, plant.A, plant.B, points=400)
    figure = _new_figure(7.0, 4.5)
    ax = figure.add_subplot(1, 1, 1)
    ax.loglog(response.omega, response.input_disturbance, label='|G_ud| (input disturbance)')
    ax.loglog(response.omega, response.output_disturbance, label='|G_yd| (output disturbance)')
    ax.axhline(1.0, color='0.5', linewidth=0.8, linestyle='--')
    ax.set_xlim(response.omega[0], math.pi)
    ax.set_xlabel('normalised frequency ωT_s (rad)')
    ax.set_ylabel('magnitude')
    ax.set_title(f'Disturbance responses, {plant.label}')
    ax.grid(True, which='both', linewidth=0.3)
    ax.legend(loc='lower right', fontsize='small')
    _save(figure, path)

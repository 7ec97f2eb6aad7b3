"""An outside plant's bag in ``gpc-ros bag plot`` and ``bag export``: drawn on the wall-clock
sample instants, its gaps as gaps (docs/outside-plant.md, "The bag").

The bag is written by the ROS-free writer (:func:`gpc_ros.bag.write.write_record`) in the
layout the sampler records: ``plant/signals`` with the columns ``y``, ``y_age_s``, ``missed``,
``u_applied`` and ``wall_s``, one row per sample; ``y`` NaN at a missed sample, ``u`` held.
It has a run of missed samples (the plant paused) and a sample instant the stack skipped (its
timer fired three periods after the sample before: a stall).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gpc_ros.bag.io import BagData, outside_samples, read_bag
from gpc_ros.bag.plot import TimeAxis, bag_figures, topics_figure
from gpc_ros.bag.write import write_record
from gpc_ros.cli.main import main as gpc_ros_main
from gpc_ros.core.contracts import PlantSample
from gpc_ros.sim.simulator import Record

TS = 0.5
N = 40
MISSED = range(10, 15)
"""Samples with no fresh y: NaN, u held."""
STALL = 25
"""The sample after which the stack stalled: sample 26 was taken 3 Ts after it."""


def wall_instants() -> np.ndarray:
    wall = np.arange(N) * TS
    wall[STALL + 1 :] += 2 * TS  # two sample instants skipped
    return wall + 0.003 * np.sin(np.arange(N))  # the timer's jitter, a few ms


@pytest.fixture(scope='module')
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    k = np.arange(N)
    y = 1.0 - np.exp(-k / 8.0)
    missed = np.isin(k, MISSED)
    y[missed] = np.nan
    u = 0.5 + 0.01 * k
    for t in MISSED:
        u[t] = u[t - 1]  # held
    w = np.where(k >= 5, 1.0, 0.0)
    rows = {
        'y': y.tolist(),
        'y_age_s': np.where(missed, 1.0, 0.01).tolist(),
        'missed': missed.astype(float).tolist(),
        'u_applied': np.r_[0.5, u[:-1]].tolist(),
        'wall_s': wall_instants().tolist(),
    }
    # The writer stores plant/signals one sample late, as a simulated plant publishes them
    # (the step it held, with sample 0 from ``initial``); the sampler publishes each sample's
    # own row: hand the writer the rows shifted by one.
    first = {name: values[0] for name, values in rows.items()}
    record = Record(
        sample_time_s=TS,
        w=w,
        y=y,
        u=u,
        u_applied=np.asarray(rows['u_applied']),
        signals={name: [*values[1:], values[-1]] for name, values in rows.items()},
    )
    path = tmp_path_factory.mktemp('outside') / 'bag'
    initial = PlantSample(y=float(y[0]), u_applied=0.5, signals=first)
    topics = ['/clock', '/y', '/u_applied', '/plant/signals', '/setpoint', '/u']
    return write_record(record, path, initial=initial, topics=topics)


@pytest.fixture(scope='module')
def data(bag: Path) -> BagData:
    return read_bag(bag)


def line(figure: Any, axis: int, label: str) -> tuple[np.ndarray, np.ndarray]:
    (found,) = [ln for ln in figure.axes[axis].get_lines() if ln.get_label() == label]
    return np.asarray(found.get_xdata(), float), np.asarray(found.get_ydata(), float)


def shaded(ax: Any) -> list[tuple[float, float]]:
    """The x spans of an axis' shaded rectangles (axvspan)."""
    from matplotlib.patches import Rectangle

    assert all(isinstance(p, Rectangle) for p in ax.patches)
    return [(p.get_x(), p.get_x() + p.get_width()) for p in ax.patches]


def test_the_bag_is_read_as_an_outside_plants(data: BagData) -> None:
    outside = outside_samples(data)
    assert outside is not None
    wall, missed = outside
    np.testing.assert_array_equal(wall, wall_instants())
    np.testing.assert_array_equal(np.flatnonzero(missed), list(MISSED))


def test_the_output_line_breaks_at_the_missed_samples_and_the_skipped_instants(
    data: BagData,
) -> None:
    figure = bag_figures(data, figures=['output'])['output']
    x, y = line(figure, 0, 'output')
    wall = wall_instants()
    # every sample on its wall-clock instant, plus one NaN point inside the stall
    assert x.size == N + 1
    np.testing.assert_array_equal(np.delete(x, STALL + 1), wall)
    assert wall[STALL] < x[STALL + 1] < wall[STALL + 1] and np.isnan(y[STALL + 1])
    # NaN exactly at the missed samples and in the stall: the line is broken there and only
    # there (matplotlib draws no segment to or from a NaN point)
    gaps = [*MISSED, STALL + 1]
    assert np.flatnonzero(np.isnan(y)).tolist() == gaps
    no_point = np.delete(y, STALL + 1)
    np.testing.assert_array_equal(
        np.delete(no_point, list(MISSED)), np.delete(data.series('y').values, list(MISSED))
    )
    # u is drawn held over the gaps (what the actuator held), on the same instants
    xu, u = line(figure, 1, 'control')
    np.testing.assert_array_equal(xu, wall)
    np.testing.assert_array_equal(u, data.series('u').values)
    # both gaps shaded on both axes: the missed run to the first fresh sample, and the stall
    spans = [(wall[MISSED[0]], wall[MISSED[-1] + 1]), (wall[STALL], wall[STALL + 1])]
    for ax in figure.axes:
        np.testing.assert_allclose(shaded(ax), spans)
    legend = figure.axes[0].get_legend()
    assert legend is not None and 'missed' in [t.get_text() for t in legend.get_texts()]
    assert figure.axes[1].get_xlabel() == 'time [s] (wall clock)'


def test_in_samples_the_missed_samples_are_still_gaps(data: BagData) -> None:
    figure = bag_figures(data, figures=['output'], samples=True)['output']
    x, y = line(figure, 0, 'output')
    np.testing.assert_array_equal(x, np.arange(N))
    assert np.flatnonzero(np.isnan(y)).tolist() == list(MISSED)


def test_topics_on_the_wall_clock_with_the_gaps_shaded(data: BagData) -> None:
    figure = topics_figure(data, ['u'], TimeAxis.of(data))
    x, _ = line(figure, 0, '/u')
    np.testing.assert_array_equal(x, wall_instants())
    assert len(figure.axes[0].patches) == 2


def test_a_simulated_plants_bag_is_drawn_as_before(tmp_path: Path) -> None:
    record = Record(
        TS, np.ones(6), np.arange(6.0), np.ones(6), np.ones(6), signals={'d': [0.0] * 6}
    )
    data = read_bag(write_record(record, tmp_path / 'bag'))
    assert outside_samples(data) is None
    x, y = line(bag_figures(data, figures=['output'])['output'], 0, 'output')
    np.testing.assert_array_equal(x, np.arange(6) * TS)
    np.testing.assert_array_equal(y, np.arange(6.0))


def test_the_commands(bag: Path, tmp_path: Path) -> None:
    out = tmp_path / 'plots'
    assert gpc_ros_main(['bag', 'plot', str(bag), '--out', str(out), '--figures', 'output']) == 0
    assert (out / 'output.png').stat().st_size > 10_000
    csv_path = tmp_path / 'run.csv'
    assert gpc_ros_main(['bag', 'export', str(bag), '--out', str(csv_path)]) == 0
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == N
    # the wall-clock instant of each sample beside k Ts; a missed sample's y is empty
    np.testing.assert_allclose([float(r['t_wall_s']) for r in rows], wall_instants())
    np.testing.assert_allclose([float(r['t_s']) for r in rows], np.arange(N) * TS)
    assert [k for k, r in enumerate(rows) if r['/y'] == ''] == list(MISSED)
    assert [r['/plant/signals.missed'] for r in rows[9:16]] == ['0.0', *['1.0'] * 5, '0.0']


def test_export_of_some_topics_keeps_the_wall_clock_instants(bag: Path, tmp_path: Path) -> None:
    csv_path = tmp_path / 'y.csv'
    args = ['bag', 'export', str(bag), '--topics', 'y', '--out', str(csv_path)]
    assert gpc_ros_main(args) == 0
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ['sample', 't_s', 't_wall_s', '/y']
    np.testing.assert_allclose([float(r['t_wall_s']) for r in rows], wall_instants())

"""``gpc-ros bag plot``: the figures are written, are not blank, and show the signals asked for
(each figure's Line2D data equals the bag's series)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_bag_reestimate import cli_error, demo_bags, foreign_bag

from gpc_ros.bag.io import BagData, read_bag
from gpc_ros.bag.plot import (
    DECISION_MARKERS,
    DecisionMark,
    TimeAxis,
    bag_figures,
    decision_kind,
    output_figure,
    parameter_figure,
    performance_figure,
    topics_figure,
    tuning_figure,
)
from gpc_ros.bag.report import render, report_bag
from gpc_ros.cli.main import main as gpc_ros_main


@pytest.fixture(scope='session')
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The shortened demo in-process and on the multi-process node stack (supervisor on)."""
    return demo_bags(tmp_path_factory.getbasetemp())


@pytest.fixture(scope='session')
def stack(bags: tuple[Path, Path]) -> BagData:
    """The multi-process bag, read once."""
    return read_bag(bags[1])


@pytest.fixture(scope='session')
def local(bags: tuple[Path, Path]) -> BagData:
    """The in-process bag, read once."""
    return read_bag(bags[0])


def lines(figure: Any, axis: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """label -> (x, y) of the lines of one axis."""
    return {
        line.get_label(): (np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata()))
        for line in figure.axes[axis].get_lines()
    }


def assert_not_blank(png: Path) -> None:
    from matplotlib.image import imread

    pixels = imread(png)[..., :3]
    inked = int(np.count_nonzero((pixels < 0.5).any(axis=-1)))  # dark (line, text) pixels
    assert pixels.shape[0] >= 300 and pixels.shape[1] >= 600
    assert inked > 3000, f'{png}: {inked} dark pixels'
    assert float(np.std(pixels)) > 0.05


def test_output_figure_shows_y_setpoint_and_u(stack: BagData) -> None:
    data = stack
    figure = bag_figures(data, figures=['output'])['output']
    assert len(figure.axes) == 2
    top, bottom = lines(figure, 0), lines(figure, 1)
    ts = data.sample_time_s
    assert ts == 8.0
    for label, topic, got in (
        ('output', 'y', top),
        ('setpoint', 'setpoint', top),
        ('control', 'u', bottom),
    ):
        x, y = got[label]
        series = data.series(topic)
        np.testing.assert_array_equal(y, series.values, err_msg=label)
        np.testing.assert_array_equal(x, np.arange(len(series)) * ts, err_msg=label)
    assert figure.axes[1].get_xlabel() == 'time [s]'
    in_samples = bag_figures(data, figures=['output'], samples=True)['output']
    np.testing.assert_array_equal(lines(in_samples, 0)['output'][0], np.arange(data.n_samples))


def test_the_run_plot_function_draws_what_it_is_given() -> None:
    t = np.arange(5) * 2.0
    w, y, u = np.ones(5), np.array([0.0, 0.5, 0.8, 0.9, 1.0]), np.array([3.0, 2, 1.5, 1.2, 1])
    figure = output_figure(t, w, y, u, title='demo')
    assert [list(lines(figure, 0)), list(lines(figure, 1))] == [
        ['setpoint', 'output'],
        ['control'],
    ]
    np.testing.assert_array_equal(lines(figure, 0)['output'][1], y)
    np.testing.assert_array_equal(lines(figure, 1)['control'][1], u)
    np.testing.assert_array_equal(lines(figure, 1)['control'][0], t)
    assert figure.axes[0].get_title() == 'demo'


def test_decision_kinds() -> None:
    """What the output figure marks, and as what (the supervisor's and its node's texts)."""
    assert decision_kind("64 servo: τ63 41 s vs target 30 s {'n2': 7}") == 'servo decision'
    assert decision_kind("90 regulatory: S_u² 0.6 vs 0.25 {'C_c': '1 - 0.5q^-1'}") == (
        'regulatory decision'
    )
    assert decision_kind(
        '120 regulatory: target out of reach: mean S_u² = 0.0015 vs target 0.0003 with c1 at '
        "its upper bound 0.95 (c1_bounds); holding c1 {'C_c': '1 - 0.95q^-1'}"
    ) == 'target out of reach'  # fmt: skip
    assert decision_kind("300 detune: detuned one step of the knobs (n2, c1) {'n2': 9}") == (
        'safety net'
    )
    assert decision_kind('301 instability: |e| block means grew') == 'safety net'
    # not marked: no change made, a change the controller refused, a screened measurement
    assert decision_kind('70 servo: servo window interrupted by another setpoint change') is None
    assert decision_kind("71 rejected: n2 = 0: below N1 {'n2': 0}") is None
    assert decision_kind('72 measurement: measurement rejected: y jump') is None
    assert decision_kind('n2: 7') is None


def test_the_output_figure_marks_decisions_and_names_units() -> None:
    t = np.arange(6) * 8.0
    kinds = ('servo decision', 'servo decision', 'target out of reach', 'safety net')
    marks = [DecisionMark(x, kind) for x, kind in zip((8.0, 24.0, 32.0, 40.0), kinds, strict=True)]
    labels = ('T/C temperature y [°C]', 'steam valve u [%]')
    figure = output_figure(t, np.ones(6), np.ones(6), np.ones(6), labels=labels, decisions=marks)
    top = lines(figure, 0)
    assert top['servo decision'][0].tolist() == [8.0, 24.0]
    assert top['target out of reach'][0].tolist() == [32.0]
    assert top['safety net'][0].tolist() == [40.0]
    assert 'regulatory decision' not in top  # no such decision, no legend entry
    for kind in ('servo decision', 'target out of reach', 'safety net'):
        line = next(x for x in figure.axes[0].get_lines() if x.get_label() == kind)
        assert line.get_marker() == DECISION_MARKERS[kind]
    for axis in (0, 1):  # a dotted line through both axes at each decision
        verticals = [
            float(np.asarray(x.get_xdata())[0])
            for x in figure.axes[axis].get_lines()
            if x.get_linestyle() == ':'
        ]
        assert verticals == [8.0, 24.0, 32.0, 40.0]
    assert [ax.get_ylabel() for ax in figure.axes] == list(labels)


def test_the_output_figure_of_a_bag_marks_its_decisions(stack: BagData) -> None:
    from gpc_ros.scenario.layouts import parse_decision

    figure = bag_figures(stack, figures=['output'])['output']
    texts = [str(t) for t in stack.series('supervisor/decision').values]
    expected: dict[str, list[float]] = {}
    for text in texts:
        kind, parts = decision_kind(text), parse_decision(text)
        if kind is not None and parts is not None:
            expected.setdefault(kind, []).append(parts.sample * stack.sample_time_s)
    assert expected, texts  # the shortened demo's supervisor decides
    top = lines(figure, 0)
    assert {k: top[k][0].tolist() for k in expected} == expected
    assert [ax.get_ylabel() for ax in figure.axes] == [
        'T/C temperature y [°C]',
        'steam valve u [%]',
    ]


def test_parameter_figure_shows_the_estimates(local: BagData) -> None:
    data = local
    figure = parameter_figure(data, TimeAxis.of(data))
    model = data.series('model')
    a, b = lines(figure, 0), lines(figure, 1)
    assert list(a) == ['a1', 'a2'] and list(b) == ['b0', 'b1']
    np.testing.assert_array_equal(a['a1'][1], model.column('a[0]'))
    np.testing.assert_array_equal(a['a2'][1], model.column('a[1]'))
    np.testing.assert_array_equal(b['b1'][1], model.column('b[1]'))
    np.testing.assert_array_equal(b['b0'][0], np.arange(len(model)) * 8.0)


def test_performance_figure_measured_against_targets(stack: BagData) -> None:
    data = stack
    figure = performance_figure(data, TimeAxis.of(data))
    perf = data.series('supervisor/performance')
    targets = {'rise_time_target_s': 80.0, 'overshoot_limit': 0.2, 'variance_target': 4.0}
    for axis, (column, target) in enumerate(
        zip(('rise_time_s', 'overshoot', 'variance'), targets, strict=True)
    ):
        got = lines(figure, axis)
        np.testing.assert_array_equal(got[f'measured {column}'][1], perf.column(column))
        assert set(got[target][1]) == {targets[target]}
        assert data.params['/supervisor'][target] == targets[target]
    # The servo measurement exists after the first step (sample 50): the figure shows it.
    assert np.isfinite(perf.column('rise_time_s')).any()


def test_tuning_figure_from_parameter_events_on_both(stack: BagData, local: BagData) -> None:
    # the in-process bag holds the supervisor's changes of /controller as parameter events too
    assert '/parameter_events' in stack and '/parameter_events' in local
    drawn = []
    for data in (stack, local):
        figure = tuning_figure(data, TimeAxis.of(data, samples=True))
        n2, c_c = lines(figure, 0)['n2'], lines(figure, 1)['C_c root 1']
        drawn.append((n2, c_c))
        # Held from the snapshot (sample 0) through each change to the end of the run.
        assert n2[0][0] == 0 and n2[0][-1] == data.n_samples - 1
        assert list(n2[1]) == [10.0, 15.0, 15.0]
        assert c_c[1][:2].tolist() == pytest.approx([0.8, 0.64], abs=1e-12)
    # The same changes at the same samples (the first sample under the new tuning): the stack's
    # parameter events are placed by the supervisor's decisions, not by their receive stamps;
    # both runs end at the same sample (the last point).
    for (ros_x, ros_y), (ip_x, ip_y) in zip(drawn[0], drawn[1], strict=True):
        np.testing.assert_array_equal(ros_x, ip_x)
        np.testing.assert_allclose(ros_y, ip_y, rtol=0, atol=1e-12)
    assert list(drawn[0][0][0][:-1]) == [0, 71] and list(drawn[0][1][0][:-1]) == [0, 80]


def test_in_process_bag_records_what_the_node_stack_does(stack: BagData, local: BagData) -> None:
    """Issue 15 item 8: the same topics, and on them the same messages, sample by sample: the
    decisions with their reasons, the supervisor's performance, the estimator's health and the
    controller's diagnostics (the nodes and the in-process run build them with the same
    functions, :mod:`gpc_ros.scenario.layouts`; the lock-step run is the same run)."""
    node_only = {'/diagnostics'}  # the nodes' own reports (the plant's 'finished N samples')
    assert set(stack.available) - node_only == set(local.available)
    decisions = stack.series('supervisor/decision').values
    assert len(decisions) >= 2  # the demo's retunes at samples 70 and 79
    assert local.series('supervisor/decision').values == decisions
    assert all('vs target' in text for text in decisions)  # the reason, not only the changes
    for topic in ('supervisor/performance', 'estimator/health', 'controller/diagnostics'):
        got, want = local.series(topic), stack.series(topic)
        assert got.labels == want.labels, topic
        np.testing.assert_array_equal(got.samples, want.samples, err_msg=topic)
        np.testing.assert_array_equal(got.values, want.values, err_msg=topic)  # nan == nan


def test_bag_report_is_the_same_on_both(bags: tuple[Path, Path]) -> None:
    """``bag report`` of the in-process bag prints what it prints for the node stack's: the
    segments, the estimator's health, the decisions with their reasons, the tuning history
    (``/parameter_events``) and the changes between the start and end snapshots."""
    local, stack = (render(report_bag(path)).split('\n', 1) for path in bags)
    assert local[0] == f'bag: {bags[0]}' and stack[0] == f'bag: {bags[1]}'
    assert local[1] == stack[1]
    assert 'vs target' in local[1] and '/controller n2 = 15' in local[1]


def test_any_topics(stack: BagData) -> None:
    data = stack
    specs = ['y', 'model:b[0]', 'controller/diagnostics']
    figure = topics_figure(data, specs, TimeAxis.of(data))
    np.testing.assert_array_equal(lines(figure, 0)['/y'][1], data.series('y').values)
    np.testing.assert_array_equal(lines(figure, 1)['b[0]'][1], data.series('model').column('b[0]'))
    diagnostics = data.series('controller/diagnostics')
    assert list(lines(figure, 2)) == list(diagnostics.labels)
    np.testing.assert_array_equal(lines(figure, 2)['lambda'][1], diagnostics.column('lambda'))


def test_the_command_writes_every_figure_the_bag_has_data_for(
    bags: tuple[Path, Path], local: BagData, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'stack'
    assert gpc_ros_main(['bag', 'plot', str(bags[1]), '--out', str(out)]) == 0
    assert {p.stem for p in out.glob('*.png')} == {'output', 'parameters', 'performance', 'tuning'}
    for png in out.glob('*.png'):
        assert_not_blank(png)
    # the in-process bag has every figure too (its supervisor/performance, issue 15 item 8)
    assert set(bag_figures(local)) == {'output', 'parameters', 'performance', 'tuning'}
    single = tmp_path / 'run.png'
    args = ['bag', 'plot', str(bags[0]), '--out', str(single), '--topics', 'y', 'u']
    assert gpc_ros_main(args) == 0
    assert_not_blank(single)
    assert f'topics: {single}' in capsys.readouterr().out
    default = gpc_ros_main(['bag', 'plot', str(bags[0]), '--figures', 'output'])
    assert default == 0
    assert_not_blank(bags[0].with_name(bags[0].name + '-plots') / 'output.png')


@pytest.mark.parametrize(
    ('args', 'match'),
    [
        (['{tmp}/missing'], 'does not exist'),
        (['{tmp}/corrupt.mcap'], 'cannot read'),
        (['{other}'], 'nothing to plot'),
        (['{plain}', '--figures', 'performance'], '/supervisor/performance'),
        (['{local}', '--figures', 'bogus'], 'unknown'),
        (['{local}', '--topics', 'nope'], "no topic 'nope'"),
        (['{local}', '--topics', 'supervisor/decision'], 'not a numeric signal'),
        (['{local}', '--topics', 'model:zzz'], "no column 'zzz'"),
        (['{local}', '--topics', 'model:'], 'TOPIC:COLUMN'),
        (['{local}', '--out', '{tmp}/corrupt.mcap/x.png'], 'cannot write'),
    ],
)
def test_bad_input_is_a_clear_error(
    bags: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    match: str,
) -> None:
    (tmp_path / 'corrupt.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 64)
    other = tmp_path / 'other'
    if '{other}' in args:
        foreign_bag(other, '/chatter', 'std_msgs/msg/String', ['hello'])
    plain = tmp_path / 'plain'  # a run without a supervisor: y only
    if '{plain}' in args:
        foreign_bag(plain, '/y', 'std_msgs/msg/Float64', [1.0, 2.0, 3.0])
    values = {'{tmp}': str(tmp_path), '{local}': str(bags[0]), '{other}': str(other)}
    values['{plain}'] = str(plain)
    assert match in cli_error(capsys, ['bag', 'plot', *args], values)

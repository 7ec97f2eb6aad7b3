"""``gpc-ros bag info/report/export/compare/recover`` on in-process bags (no ROS needed)."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from gpc_ros.bag.export import message_dict
from gpc_ros.bag.io import read_bag
from gpc_ros.bag.write import write_record
from gpc_ros.cli.main import main
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import Stack, build_stack, run_in_process
from gpc_ros.sim.metrics import segment_metrics
from gpc_ros.sim.simulator import Record

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'test' / 'data' / 'stirred_tank_2400s.yaml'
GPC_ROS = [sys.executable, '-c', 'import sys; from gpc_ros.cli.main import main; sys.exit(main())']


class Demo(NamedTuple):
    bag: Path
    record: Record
    stack: Stack


def _in_process_bag(path: Path, duration_s: float = 1200.0) -> Demo:
    """The demo (supervisor on, inlet-flow steps) through the in-process loop, as a bag."""
    params = load_params_file(SCENARIO)
    params['scenario']['duration_s'] = duration_s
    stack = build_stack(params)
    initial = stack.plant.reset()
    record = run_in_process(stack)
    write_record(record, path, params=params, initial=initial, topics=stack.topics)
    return Demo(path, record, build_stack(params))


@pytest.fixture(scope='module')
def demo(tmp_path_factory: pytest.TempPathFactory) -> Demo:
    return _in_process_bag(tmp_path_factory.mktemp('bags') / 'demo')


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(['bag', *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_info_text_and_json(demo: Demo, capsys: pytest.CaptureFixture[str]) -> None:
    bag = demo.bag
    code, out, _ = _run(capsys, 'info', str(bag))
    assert code == 0
    assert 'mcap (version 9)' in out and 'Samples:        150 on /clock, Ts = 8 s' in out
    assert '/supervisor/decision' in out and 'gpc_ros 0.1.0' in out
    code, out, _ = _run(capsys, 'info', str(bag), '--json')
    info = json.loads(out)
    counts = {t['name']: t['count'] for t in info['topics']}
    assert counts['/y'] == counts['/clock'] == 150
    assert info['version'] == 9 and info['storage'] == 'mcap'
    assert info['run_info']['package_version'] == '0.1.0'
    assert info['params']['/controller']['n2'] == 10
    assert info['sample_time_s'] == 8.0


def test_report_equals_metrics_of_the_record(
    demo: Demo, capsys: pytest.CaptureFixture[str]
) -> None:
    bag, record, stack = demo
    code, out, _ = _run(capsys, 'report', str(bag), '--json')
    assert code == 0
    report = json.loads(out)
    n = stack.schedule.n_samples
    breaks = [ev.sample for ev in stack.schedule.events if ev.target == 'plant' and ev.sample < n]
    expected = segment_metrics(record.y[:n], record.w[:n], record.u[:n], 8.0, breaks=breaks)
    assert len(report['segments']) == len(expected) == 4  # steps at 400 and 1000 s, load at 750
    for got, want in zip(report['segments'], expected, strict=True):
        for key, value in want.as_dict().items():
            if isinstance(value, float) and math.isnan(value):
                assert got[key] is None, key
            else:
                assert got[key] == value, key  # the same floats through the same code
    assert [s['kind'] for s in report['segments']] == ['regulatory', 'step', 'regulatory', 'step']
    # estimator health and the supervisor's decisions (its first retunes: samples 70 and 79)
    pe = np.asarray(record.prediction_error)
    assert report['estimator']['prediction_error_variance'] == pytest.approx(np.var(pe[:n]))
    drift = report['estimator']['parameter_drift']
    a1 = [A[1] for A, _ in record.theta[:n]]
    assert drift['a1']['first'] == a1[0] and drift['a1']['last'] == a1[-1]
    assert drift['a1']['range'] == pytest.approx(max(a1) - min(a1))
    # each decision at the sample it was taken in, as the node stack's; its change applies
    # from the next sample (the record's tuning)
    samples = [d['sample'] for d in report['decisions']]
    tuned = [int(str(e['sample'])) for e in record.tuning]
    assert samples == [k - 1 for k in tuned if k - 1 < n]
    assert all(': ' in d['decision'] and '{' in d['decision'] for d in report['decisions'])
    # the text and Markdown forms carry the same rows
    code, text, _ = _run(capsys, 'report', str(bag))
    assert code == 0 and 'IAE' in text and 'supervisor decisions: ' in text
    code, md, _ = _run(capsys, 'report', str(bag), '--markdown')
    assert '| 1 | step | 400 |' in md and '| 3 | step | 1000 |' in md
    assert '### Supervisor decisions' in md


def test_report_and_run_table_name_the_step_measure(
    demo: Demo, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 15 item 3: the overshoot and τ63 headers say which measure; by default the run's
    supervisor's (``overshoot_method``, 'fit' here), ``--step-measure peak`` the thesis'."""
    from gpc_ros.cli.run import results

    bag, record, stack = demo
    assert stack.supervisor is not None and stack.supervisor.config.overshoot_method == 'fit'
    code, text, _ = _run(capsys, 'report', str(bag))
    assert code == 0 and 'overshoot (fit)' in text and 'τ63 (fit) [s]' in text
    table, _ = results(bag, n_samples=stack.schedule.n_samples)
    assert 'overshoot (fit)' in table.splitlines()[0] and 'τ63 (fit) [s]' in table
    code, md, _ = _run(capsys, 'report', str(bag), '--markdown', '--step-measure', 'peak')
    assert code == 0 and '| overshoot (peak) | τ63 (peak) [s] |' in md
    code, out, _ = _run(capsys, 'report', str(bag), '--json', '--step-measure', 'peak')
    report = json.loads(out)
    assert report['step_measure'] == 'peak'
    assert {s['step_measure'] for s in report['segments']} == {'peak'}
    n = stack.schedule.n_samples
    breaks = [ev.sample for ev in stack.schedule.events if ev.target == 'plant' and ev.sample < n]
    peak = segment_metrics(
        record.y[:n], record.w[:n], record.u[:n], 8.0, breaks=breaks, step_measure='peak'
    )
    assert [s['overshoot'] for s in report['segments'][1::2]] == [m.overshoot for m in peak[1::2]]


def test_report_follows_the_runs_supervisor_measure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run whose supervisor measures by the first peak is reported by the first peak."""
    params = load_params_file(SCENARIO)
    params['scenario']['duration_s'] = 600.0
    params['supervisor']['overshoot_method'] = 'peak'
    stack = build_stack(params)
    initial = stack.plant.reset()
    record = run_in_process(stack)
    write_record(record, tmp_path / 'peak', params=params, initial=initial, topics=stack.topics)
    code, text, _ = _run(capsys, 'report', str(tmp_path / 'peak'))
    assert code == 0 and 'overshoot (peak)' in text and 'τ63 (peak) [s]' in text
    code, text, _ = _run(capsys, 'report', str(tmp_path / 'peak'), '--step-measure', 'fit')
    assert code == 0 and 'overshoot (fit)' in text


def test_report_time_range(demo: Demo, capsys: pytest.CaptureFixture[str]) -> None:
    bag, record, _ = demo
    code, out, _ = _run(capsys, 'report', str(bag), '--json', '--start', '400', '--end', '744')
    assert code == 0
    report = json.loads(out)
    assert report['samples'] == [50, 94]
    (seg,) = report['segments']
    assert seg['kind'] == 'step' and seg['start'] == 50 and seg['start_s'] == 400.0
    y, w, u = (np.asarray(a) for a in (record.y, record.w, record.u))
    whole = segment_metrics(y[:94], w[:94], u[:94], 8.0)[1]
    assert seg['iae'] == pytest.approx(whole.iae) and seg['overshoot'] == pytest.approx(
        whole.overshoot
    )


def test_export_round_trip(demo: Demo, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bag, record, _ = demo
    out_csv = tmp_path / 'run.csv'
    code, _, err = _run(capsys, 'export', str(bag), '--out', str(out_csv))
    assert code == 0 and 'wrote 150 samples' in err
    rows = list(csv.DictReader(out_csv.open()))
    assert len(rows) == 150
    data = read_bag(bag)
    np.testing.assert_array_equal([float(r['/y']) for r in rows], record.y)
    np.testing.assert_array_equal([float(r['t_s']) for r in rows], data.clock_s)
    np.testing.assert_array_equal([int(r['/controller/done']) for r in rows], np.arange(150))
    np.testing.assert_array_equal(
        [float(r['/model.a[0]']) for r in rows],
        [A[1] for A, _ in record.theta],
    )
    flows = [float(r['/plant/signals.inlet_flow_cm3_s']) for r in rows]
    np.testing.assert_array_equal(flows, data.series('plant/signals').column('inlet_flow_cm3_s'))
    decisions = {
        i: json.loads(r['/supervisor/decision'])
        for i, r in enumerate(rows)
        if r['/supervisor/decision']
    }
    # in the row of the sample it was taken in, which its text starts with (as the node's)
    assert decisions and all(int(d[0].split()[0]) == i for i, d in decisions.items())
    # --topics and the range
    code, out, _ = _run(
        capsys, 'export', str(bag), '--topics', 'y', 'model', '--start', '8', '--end', '16'
    )
    table = list(csv.reader(io.StringIO(out)))
    assert table[0] == [
        'sample',
        't_s',
        '/y',
        '/model.a[0]',
        '/model.a[1]',
        '/model.b[0]',
        '/model.b[1]',
        '/model.accepted',
    ]
    assert [r[0] for r in table[1:]] == ['1', '2']


def test_compare_side_by_side_and_overlay(
    demo: Demo, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bag, _, _ = demo
    other, _, _ = _in_process_bag(tmp_path / 'short', duration_s=800.0)
    png = tmp_path / 'cmp.png'
    code, out, _ = _run(capsys, 'compare', str(bag), str(other), '--json', '--plot', str(png))
    assert code == 0
    rows = json.loads(out)['rows']
    one, two = (json.loads(_run(capsys, 'report', str(b), '--json')[1]) for b in (bag, other))
    iae = next(r['values'] for r in rows if r['segment'] == '1' and r['metric'] == 'IAE')
    assert iae == [one['segments'][1]['iae'], two['segments'][1]['iae']]
    last = next(r['values'] for r in rows if r['segment'] == '3' and r['metric'] == 'IAE')
    assert last[1] is None  # the short run has no fourth segment
    from matplotlib.image import imread

    image = imread(png)
    assert image.shape[0] > 300 and np.std(image[..., :3]) > 0.05  # not blank
    code, md, _ = _run(capsys, 'compare', str(bag), str(other), '--markdown')
    assert code == 0 and '| segment | kind | metric | [1] | [2] |' in md
    # one measure for both bags, named in the metric
    assert {r['metric'] for r in rows} >= {'overshoot (fit)', 'τ63 (fit) [s]'}
    code, out, _ = _run(
        capsys, 'compare', str(bag), str(other), '--json', '--step-measure', 'peak'
    )
    peak = json.loads(_run(capsys, 'report', str(bag), '--json', '--step-measure', 'peak')[1])
    ov = next(
        r['values']
        for r in json.loads(out)['rows']
        if r['segment'] == '1' and r['metric'] == 'overshoot (peak)'
    )
    assert ov[0] == peak['segments'][1]['overshoot']


def _foreign_bag(path: Path) -> Path:
    store = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
    for i in range(5):
        msg = store.types['std_msgs/msg/String'](data=f'hello {i}')
        writer.write(conn, i, store.serialize_cdr(msg, 'std_msgs/msg/String'))
    writer.close()
    return path


def _killed_bag(source: Path, path: Path, keep_bytes: int) -> Path:
    path.mkdir()
    (mcap,) = source.glob('*.mcap')
    (path / 'killed.mcap').write_bytes(mcap.read_bytes()[:keep_bytes])
    return path


BAD = [
    (['info', '{tmp}/missing'], 'does not exist'),
    (['report', '{tmp}/missing'], 'does not exist'),
    (['export', '{tmp}/missing'], 'does not exist'),
    (['compare', '{tmp}/missing', '{bag}'], 'does not exist'),
    (['recover', '{tmp}/missing'], 'does not exist'),
    (['info', '{tmp}/garbage.mcap'], 'cannot read'),
    (['report', '{tmp}/garbage.mcap'], 'cannot read'),
    (['recover', '{tmp}/garbage.mcap'], 'not an MCAP file'),
    (['report', '{tmp}/brokenmeta'], 'cannot read'),
    (['info', '{tmp}/foreign'], 'not a gpc_ros run'),
    (['report', '{tmp}/foreign'], 'not a gpc_ros run'),
    (['export', '{tmp}/foreign'], 'not a gpc_ros run'),
    (['compare', '{bag}', '{tmp}/foreign'], 'not a gpc_ros run'),
    (['report', '{tmp}/killed'], 'gpc-ros bag recover'),
    (['export', '{bag}', '--topics', 'y', 'no_such_topic'], 'no topic /no_such_topic'),
    (['report', '{bag}', '--start', '5000'], 'empty time range'),
    (['export', '{bag}', '--start', '100', '--end', '90'], 'empty time range'),
    (['compare', '{bag}', '{bag}', '--end', '-1'], 'empty time range'),
    (['compare', '{bag}'], 'at least two bags'),
    (['compare', '{bag}', '{bag}', '--plot', '{tmp}/x.jpg'], '.png'),
    (['export', '{bag}', '--out', '{tmp}/exists.csv'], 'exists already'),
    (['recover', '{bag}', '--out', '{tmp}/foreign'], 'exists already'),
]


@pytest.mark.parametrize(('args', 'match'), BAD, ids=[f'{a[0]}-{m}' for a, m in BAD])
def test_bad_input_is_a_clear_error(
    args: list[str],
    match: str,
    demo: Demo,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    bag, _, _ = demo
    (tmp_path / 'garbage.mcap').write_bytes(b'\x00' * 100)
    (tmp_path / 'brokenmeta').mkdir()
    (tmp_path / 'brokenmeta' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [')
    (tmp_path / 'exists.csv').write_text('')
    _foreign_bag(tmp_path / 'foreign')
    _killed_bag(bag, tmp_path / 'killed', 5000)
    argv = [a.replace('{tmp}', str(tmp_path)).replace('{bag}', str(bag)) for a in args]
    code, out, err = _run(capsys, *argv)
    assert code == 2, (out, err)
    assert match in err
    assert err.startswith('gpc-ros: error: ')


def test_bad_input_prints_no_traceback(tmp_path: Path) -> None:
    (tmp_path / 'garbage.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\x01' * 50)
    for command in (
        'report',
        'recover',
    ):  # (every command's errors: test_bad_input_is_a_clear_error)
        done = subprocess.run(
            [*GPC_ROS, 'bag', command, str(tmp_path / 'garbage.mcap')],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert done.returncode == 2, done.stderr
        assert 'Traceback' not in done.stderr and 'gpc-ros: error:' in done.stderr


def test_recover_a_truncated_bag(
    demo: Demo, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Chunks that reached the disk come back; the cut chunk and the missing summary do not."""
    source = tmp_path / 'chunked'
    store = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(source, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection('/y', 'std_msgs/msg/Float64', typestore=store)
    ends = []
    for i in range(300):
        msg = store.types['std_msgs/msg/Float64'](data=float(i))
        writer.write(conn, 1000 + i, store.serialize_cdr(msg, 'std_msgs/msg/Float64'))
        if i % 100 == 99:  # what the recorder's flush does every flush_period_s
            writer.storage.close_chunk()  # type: ignore[union-attr]
            writer.storage.bio.flush()  # type: ignore[union-attr]
            ends.append(writer.storage.bio.tell())  # type: ignore[union-attr]
    writer.close()
    (mcap,) = source.glob('*.mcap')
    killed = tmp_path / 'killed'
    killed.mkdir()
    (killed / 'killed.mcap').write_bytes(mcap.read_bytes()[: ends[1] + 10])  # 2 chunks + a bit
    code, out, err = _run(capsys, 'recover', str(killed))
    assert code == 0, err
    assert 'stopped at byte' in err and 'recovered 200 messages' in out
    restored = tmp_path / 'killed-recovered'
    meta = yaml.safe_load((restored / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    data = read_bag(restored)
    np.testing.assert_array_equal(data.series('y').values, np.arange(200.0))
    np.testing.assert_array_equal(data.series('y').stamps_ns, 1000 + np.arange(200))
    # a complete bag is copied message for message, its run info into custom_data
    code, out, _ = _run(capsys, 'recover', str(demo[0]), '--out', str(tmp_path / 'copy'))
    assert code == 0
    original, copy = read_bag(demo[0]), read_bag(tmp_path / 'copy')
    assert copy.available == original.available
    for topic in original.topics:
        a, b = original.topics[topic], copy.topics[topic]
        np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
        if isinstance(a.values, np.ndarray):
            np.testing.assert_array_equal(a.values, b.values)
        else:  # messages holding arrays (ParameterEvent) compare as their fields
            assert message_dict(a.values) == message_dict(b.values), topic
    assert copy.run_info['package_version'] == '0.1.0'
    custom = yaml.safe_load((tmp_path / 'copy' / 'metadata.yaml').read_text())
    assert (
        custom['rosbag2_bagfile_information']['custom_data']['gpc_ros.package_version'] == '0.1.0'
    )


def test_node_decision_text_is_not_read_as_yaml() -> None:
    """A node stack decision ('720 instability: reason {...}') stays text: as YAML it would be
    a one-key mapping rendered as '{720 instability: ...}'."""
    from gpc_ros.bag.io import BagData, TopicSeries
    from gpc_ros.bag.report import decision_rows

    text = "720 instability: filtered |e| grows 3.1x {'n2': 20}"
    series = TopicSeries(
        topic='/supervisor/decision',
        msgtype='std_msgs/msg/String',
        samples=np.array([721]),
        stamps_ns=np.array([0]),
        values=[text],
    )
    data = BagData(
        path=Path('x'),
        topics={'/supervisor/decision': series},
        clock_s=np.arange(800.0),
        sample_time_s=1.0,
    )
    assert decision_rows(data, 0, 800) == [{'sample': 720, 't_s': 720.0, 'decision': text}]


def test_a_nan_parameter_is_not_a_change() -> None:
    from gpc_ros.bag.io import BagData
    from gpc_ros.bag.report import _snapshot_changes

    start = {'controller': {'limits.du_max': math.nan, 'n2': 10, 'p': [1.0, math.nan]}}
    end = {'controller': {'limits.du_max': math.nan, 'n2': 20, 'p': [1.0, math.nan]}}
    data = BagData(Path('x'), {}, np.arange(3.0), 1.0, params=start, params_end=end)
    assert _snapshot_changes(data) == [
        {'node': 'controller', 'parameter': 'n2', 'start': 10, 'end': 20}
    ]


def test_info_does_not_list_a_nan_parameter_as_changed() -> None:
    """``bag info``: a parameter NaN at both ends (an unset limit) is not 'nan -> nan'."""
    from gpc_ros.bag.info import BagInfo, render

    start = {'/controller': {'limits.du_max': math.nan, 'n2': 10, 'p': [1.0, math.nan]}}
    end = {'/controller': {'limits.du_max': math.nan, 'n2': 20, 'p': [1.0, math.nan]}}
    info = BagInfo('x', 'mcap', 9, [], 0, 0, 0, 0, 3, 1.0, [], params=start, params_end=end)
    text = render(info)
    changed = text.split('Parameters changed by the end (/gpc/param_snapshot_end): ')[1]
    assert changed.splitlines() == ['1', '  /controller n2: 10 -> 20']

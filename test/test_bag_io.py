"""Bag round trip: an in-process record written as a bag reads back into the same arrays."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from gpc_ros.bag.io import BagError, params_document, read_bag
from gpc_ros.bag.write import write_record
from gpc_ros.core.contracts import PlantSample
from gpc_ros.sim.simulator import Record


def _record(n: int = 50) -> Record:
    rng = np.random.default_rng(3)
    w = np.where(np.arange(n) >= 10, 1.0, 0.0)
    y = rng.normal(size=n)
    u = rng.normal(size=n)
    rec = Record(sample_time_s=0.25, w=w, y=y, u=u, u_applied=np.clip(u, -1.0, 1.0))
    rec.theta = [((1.0, -0.9 + 1e-3 * t), (0.1, 0.05)) for t in range(n)]
    rec.accepted = [True] * n
    rec.prediction_error = list(rng.normal(size=n))
    rec.signals = {'disturbance': list(rng.normal(size=n)), 'flow': list(np.arange(n) * 1.0)}
    rec.tuning = [{'sample': 20, 'lam': 0.5, 'P': [1.0, -0.8]}]
    return rec


PARAMS = {
    'plant': {'lockstep.sample_time_s': 0.25, 'process': 'A', 'noise.sd': 0.01},
    'controller': {'n2': 10, 'P': [1.0, -0.8]},
}


def test_round_trip_of_every_topic(tmp_path: Path) -> None:
    rec = _record()
    initial = PlantSample(y=0.0, u_applied=0.5, signals={'disturbance': 9.0, 'flow': -1.0})
    bag = write_record(
        rec, tmp_path / 'run', params=PARAMS, initial=initial, start_ns=1_000_000_000
    )
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    data = read_bag(bag)
    assert data.n_samples == rec.y.size
    assert data.sample_time_s == pytest.approx(0.25)
    np.testing.assert_allclose(data.clock_s, rec.time_s, rtol=0, atol=1e-9)
    for topic, expected in (('y', rec.y), ('u', rec.u), ('setpoint', rec.w)):
        np.testing.assert_array_equal(data.signal(topic), expected)
    # The plant publishes at t what it applied over the last sample (and its signals).
    np.testing.assert_array_equal(data.signal('/u_applied'), [0.5, *rec.u_applied[:-1]])
    np.testing.assert_array_equal(data.signal('prediction_error'), rec.prediction_error)
    model = data.series('model')
    assert model.parts == (('a', 1), ('b', 2), ('c', 0), ('accepted', 1))
    assert model.labels == ('a', 'b[0]', 'b[1]', 'accepted')
    np.testing.assert_array_equal(model.column('a'), [a[1] for a, _ in rec.theta])
    np.testing.assert_array_equal(model.part('b'), [b for _, b in rec.theta])
    signals = data.series('plant/signals')
    assert signals.labels == ('disturbance', 'flow')
    np.testing.assert_array_equal(signals.column('flow'), [-1.0, *rec.signals['flow'][:-1]])
    acks = data.series('controller/done')
    np.testing.assert_array_equal(acks.values, np.arange(rec.y.size))
    decision = data.series('supervisor/decision')
    assert decision.samples.tolist() == [20]
    assert yaml.safe_load(decision.values[0]) == rec.tuning[0]
    assert data.params == {
        '/plant': PARAMS['plant'],
        '/controller': PARAMS['controller'],
    }
    assert data.series('/gpc/param_snapshot').msgtype == 'std_msgs/msg/String'


def test_single_mcap_file_and_the_mcap_reader(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rec = _record(20)
    bag = write_record(rec, tmp_path / 'run')
    (mcap_file,) = bag.glob('*.mcap')
    np.testing.assert_array_equal(read_bag(mcap_file).signal('y'), rec.y)
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        ys = [m.data for _, ch, _, m in reader.iter_decoded_messages() if ch.topic == '/y']
    assert header.profile == 'ros2'
    assert ys == rec.y.tolist()


def test_params_document_nests_dotted_names() -> None:
    doc = params_document('plant', {'lockstep.mode': 'lockstep', 'a': np.float64(1.5)})
    assert doc == {'/plant': {'ros__parameters': {'a': 1.5, 'lockstep': {'mode': 'lockstep'}}}}


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='does not exist'):
        read_bag(tmp_path / 'missing')
    (tmp_path / 'notabag.txt').write_text('x')
    with pytest.raises(BagError, match='expected a bag directory'):
        read_bag(tmp_path / 'notabag.txt')
    (tmp_path / 'broken').mkdir()
    (tmp_path / 'broken' / 'metadata.yaml').write_text('not: [a bag')
    with pytest.raises(BagError, match='cannot read'):
        read_bag(tmp_path / 'broken')
    with pytest.raises(BagError, match='exists already'):
        write_record(_record(5), tmp_path / 'broken')


def _same_reading(bag: Path, topics: tuple[str, ...] | None = None) -> None:
    """The bulk MCAP reader and rosbags' AnyReader give the same BagData."""
    from gpc_ros.bag import io as bag_io
    from gpc_ros.bag.export import message_dict

    fast = read_bag(bag, topics=topics)

    def no_mcap_files(path: Path) -> list[Path] | None:
        return None  # force rosbags

    original = bag_io._mcap_files
    bag_io._mcap_files = no_mcap_files
    try:
        slow = read_bag(bag, topics=topics)
    finally:
        bag_io._mcap_files = original
    assert fast.available == slow.available
    assert fast.params == slow.params and fast.run_info == slow.run_info
    assert fast.topics.keys() == slow.topics.keys()
    for topic, a in fast.topics.items():
        b = slow.topics[topic]
        assert (a.msgtype, a.labels, a.parts) == (b.msgtype, b.labels, b.parts), topic
        np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns, err_msg=topic)
        np.testing.assert_array_equal(a.samples, b.samples, err_msg=topic)
        if isinstance(a.values, np.ndarray):
            np.testing.assert_array_equal(a.values, b.values, err_msg=topic)
        else:  # str, or messages (of two typestores' classes: compared field by field)
            assert [message_dict(v) for v in a.values] == [message_dict(v) for v in b.values]


@pytest.mark.parametrize('indexes', [True, False], ids=['message-indexes', 'walked'])
def test_bulk_reader_equals_rosbags(
    tmp_path: Path, indexes: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    from gpc_ros.bag import mcap_reader as bag_mcap

    if not indexes:  # chunks read record by record, as for a writer without message indexes
        monkeypatch.setattr(bag_mcap, '_OP_MESSAGE_INDEX', 0xFF)
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    bag = write_record(_record(), tmp_path / 'run', params=PARAMS, start_ns=10**9)
    _same_reading(bag)
    _same_reading(bag, ('y', 'model'))
    # ragged Float64MultiArray layouts, other message types, several chunks, NaN and negative
    # clock seconds
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    other = tmp_path / 'mixed'
    writer = Writer(other, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns = {
        t: writer.add_connection(t, k, typestore=store)
        for t, k in (
            ('/clock', 'rosgraph_msgs/msg/Clock'),
            ('/model', 'std_msgs/msg/Float64MultiArray'),
            ('/y', 'std_msgs/msg/Float64'),
            ('/note', 'std_msgs/msg/String'),
            ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
        )
    }

    def put(topic: str, stamp: int, msg: object) -> None:
        writer.write(conns[topic], stamp, store.serialize_cdr(msg, conns[topic].msgtype))

    dim = types['std_msgs/msg/MultiArrayDimension']
    for t in range(30):
        stamp = 1000 + 10 * t
        put(
            '/clock',
            stamp,
            types['rosgraph_msgs/msg/Clock'](types['builtin_interfaces/msg/Time'](t - 5, 7)),
        )
        width = 2 + t % 3
        layout = types['std_msgs/msg/MultiArrayLayout'](
            dim=[dim(f'p{t % 2}', width, 1)], data_offset=0
        )
        put(
            '/model',
            stamp,
            types['std_msgs/msg/Float64MultiArray'](
                layout=layout, data=np.arange(width) + t * 0.5
            ),
        )
        put('/y', stamp, types['std_msgs/msg/Float64'](data=math.nan if t == 3 else t / 7))
        if t % 4 == 0:
            put('/note', stamp, types['std_msgs/msg/String'](data=f'note {t} ü'))
            status = types['diagnostic_msgs/msg/DiagnosticStatus'](
                level=1, name='x', message=f'm{t}', hardware_id='', values=[]
            )
            header = types['std_msgs/msg/Header'](types['builtin_interfaces/msg/Time'](t, 0), 'f')
            put(
                '/diagnostics',
                stamp,
                types['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[status]),
            )
        if t % 10 == 9:
            writer.storage.close_chunk()  # type: ignore[union-attr]
    writer.close()
    _same_reading(other)
    data = read_bag(other)
    assert data.series('model').values.shape == (30, 4)
    assert data.series('clock').values[0] == pytest.approx(-5 + 7e-9)
    assert data.series('note').values[1] == 'note 4 ü'


def test_a_fixed_size_channel_without_messages_has_all_its_columns() -> None:
    """A recovered bag can hold a /clock channel with no message: zero rows, two columns."""
    from gpc_ros.bag.mcap_reader import _fixed

    empty = np.zeros(0, dtype=np.int64)
    buffer = np.zeros(0, dtype=np.uint8)
    clock = _fixed(buffer, empty, empty, 12, '<u4')
    assert clock is not None and clock.shape == (0, 2)
    wide = _fixed(buffer, empty, empty, 12, '<f8')
    assert wide is not None and wide.shape == (0, 1)


def test_round_trip_of_the_recorded_messages(tmp_path: Path) -> None:
    """``Record.messages`` (what the in-process run records of the nodes' topics): labelled
    parts, decision texts and parameter events of every parameter type read back as written,
    and the end snapshot is the start one with the changes applied."""
    from gpc_ros.bag.plot import tuning_changes
    from gpc_ros.bag.report import _parameter_value
    from gpc_ros.scenario.layouts import ParameterChange

    rec = _record(10)
    values: list[object] = [3, 0.5, 'adaptive', True, [1.0, -0.8], [2, 3], ['a', 'b'], []]
    changed = tuple((f'p{i}', v) for i, v in enumerate(values))
    rec.messages = {
        'estimator/health': [(t, [('trace', [0.1 * t]), ('accepted', [1.0])]) for t in range(10)],
        'supervisor/decision': [(4, "4 servo: τ63 = 9 s vs target 8 s {'n2': 11}")],
        '/parameter_events': [(4, ParameterChange('/controller', changed))],
    }
    rec.start_parameters = {'plant': {'flow': 53.0}}
    data = read_bag(write_record(rec, tmp_path / 'run', params=PARAMS, start_ns=0))
    health = data.series('estimator/health')
    assert health.labels == ('trace', 'accepted')
    np.testing.assert_array_equal(health.column('trace'), 0.1 * np.arange(10))
    decision = data.series('supervisor/decision')
    assert decision.samples.tolist() == [4] and decision.values[0].startswith('4 servo: ')
    (event,) = data.series('/parameter_events').values
    assert event.node == '/controller'
    got = [(p.name, _parameter_value(p.value)) for p in event.changed_parameters]
    assert got == list(changed)
    assert [int(p.value.type) for p in event.changed_parameters] == [2, 3, 4, 1, 8, 7, 9, 5]
    assert data.params_end['/controller'] == {**PARAMS['controller'], **dict(changed)}
    assert data.params['/plant']['flow'] == 53.0  # the start value of what an event changes
    # bag plot: a change no decision names (here: p0..p7, the decision changed n2) at the
    # sample it was recorded in
    assert (4, 'p0', 3) in tuning_changes(data) and (4, 'p4', [1.0, -0.8]) in tuning_changes(data)

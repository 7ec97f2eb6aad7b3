"""Bag round trip: an in-process record written as a bag reads back into the same arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from gpc_ros.bag_io import BagError, params_document, read_bag, write_record
from gpc_ros.contracts import PlantSample
from gpc_ros.simulator import Record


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

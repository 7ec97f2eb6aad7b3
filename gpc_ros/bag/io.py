"""Bags of a run as numpy arrays, and the bag layout they share (ROS-free: rosbags only).

Reading (:func:`read_bag`): a rosbag2 bag directory (any storage rosbags reads) or a single
``.mcap`` file becomes one :class:`TopicSeries` per topic: ``std_msgs/Float64`` -> a 1-D array,
``std_msgs/Float64MultiArray`` -> a 2-D array (one row per message, NaN-padded to the widest)
with the column labels of the layout, ``std_msgs/String`` -> a list of str, anything else -> a
list of the deserialised messages.

Alignment on the sample clock: message ``i`` on ``/clock`` is sample ``i`` (its value is
``i Ts``). The lock-step protocol sends one message per sample on every per-sample topic and the
position in the stream is the sample (see :mod:`gpc_ros.nodes.lockstep`); the receive stamps of
different publishers race each other, so they cannot be used for these. A numeric topic is taken
as per-sample when its message count is within :data:`PER_SAMPLE_SLACK` of the ``/clock``
count (a run stopped by SIGINT may miss the answers to the last samples); its message ``i`` is
sample ``i``. Every other topic is aligned by receive stamp: a message belongs to the last
``/clock`` sample recorded at or before it.

Writing an in-process record as a bag (:func:`gpc_ros.bag.write.write_record`) is in
:mod:`gpc_ros.bag.write`; the layout it writes (:data:`RECORD_TOPICS`, the parameter snapshot
and run-info documents) is defined here, beside the reading.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import time
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from gpc_ros.bag.mcap_reader import UnfinishedError, Unsupported, read_mcap

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

CLOCK = '/clock'
SNAPSHOT_TOPIC = '/gpc/param_snapshot'
SNAPSHOT_END_TOPIC = '/gpc/param_snapshot_end'
RUN_INFO_TOPIC = '/gpc/run_info'
PARAMETER_EVENTS = '/parameter_events'
META_TOPICS = (SNAPSHOT_TOPIC, SNAPSHOT_END_TOPIC, RUN_INFO_TOPIC)
"""Topics every read includes: the parameter snapshots (start, end) and the run info."""
FLOAT64 = 'std_msgs/msg/Float64'
MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
STRING = 'std_msgs/msg/String'
UINT64 = 'std_msgs/msg/UInt64'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'
PER_SAMPLE_SLACK = 3
"""A numeric topic with at least ``n_clock - PER_SAMPLE_SLACK`` and at most ``n_clock + 1``
messages is aligned by position."""

ACK_TOPICS = ('/controller/done', '/estimator/done', '/supervisor/done', '/scenario/done')
"""Lock-step acknowledgements (std_msgs/UInt64, data = the sample index)."""

RECORD_TOPICS: dict[str, str] = {
    CLOCK: CLOCK_TYPE,
    '/y': FLOAT64,
    '/u_applied': FLOAT64,
    '/plant/signals': MULTI_ARRAY,
    '/plant/d_u': FLOAT64,
    '/plant/d_y': FLOAT64,
    '/setpoint': FLOAT64,
    '/model': MULTI_ARRAY,
    '/prediction_error': FLOAT64,
    '/u': FLOAT64,
    '/plant/true_model': MULTI_ARRAY,
    '/estimator/health': MULTI_ARRAY,
    '/controller/diagnostics': MULTI_ARRAY,
    '/supervisor/performance': MULTI_ARRAY,
    '/supervisor/decision': STRING,
    PARAMETER_EVENTS: PARAMETER_EVENT,
    **dict.fromkeys(ACK_TOPICS, UINT64),
    SNAPSHOT_TOPIC: STRING,
    SNAPSHOT_END_TOPIC: STRING,
    RUN_INFO_TOPIC: STRING,
}
"""Topic -> type of what :func:`gpc_ros.bag.write.write_record` can write: the node stack's
topics, with the content the nodes publish (the ``messages`` of an in-process record,
:class:`gpc_ros.scenario.layouts.MessageLog`); ``/parameter_events`` only the supervisor's
changes of ``/controller`` (not the nodes' declarations at start), and the end snapshot the
start one with those changes applied. Not written: the node stack's ``/diagnostics`` (the
nodes' own reports, such as the plant's ``finished N samples``) and ``/rosout``."""

_CDR_LE = b'\x00\x01\x00\x00'  # CDR encapsulation header, little endian


class BagError(ValueError):
    """A bag that cannot be read or written (missing, not a bag, existing output)."""


@dataclass(frozen=True)
class TopicSeries:
    """The messages of one topic, in bag order.

    ``values`` is a 1-D float array (Float64), a 2-D float array (Float64MultiArray; columns
    named by ``labels``), a list of str (String) or a list of messages (other types).
    ``samples[i]`` is the sample of message ``i``.
    """

    topic: str
    msgtype: str
    stamps_ns: IntArray
    samples: IntArray
    values: Any
    labels: tuple[str, ...] = ()
    parts: tuple[tuple[str, int], ...] = ()
    """Float64MultiArray: the ``(label, size)`` dimensions of the first message."""

    def __len__(self) -> int:
        return int(self.stamps_ns.size)

    def column(self, label: str) -> FloatArray:
        """One column of a Float64MultiArray topic, by its layout label."""
        if label not in self.labels:
            msg = f'{self.topic}: no column {label!r} (labels: {list(self.labels)})'
            raise KeyError(msg)
        values: FloatArray = self.values[:, self.labels.index(label)]
        return values

    def part(self, label: str) -> FloatArray:
        """The columns of one labelled part (``model``: ``part('a')`` is a1..a_na), 2-D."""
        start = 0
        for name, size in self.parts:
            if name == label:
                block: FloatArray = self.values[:, start : start + size]
                return block
            start += size
        msg = f'{self.topic}: no part {label!r} (parts: {[p for p, _ in self.parts]})'
        raise KeyError(msg)


@dataclass(frozen=True)
class BagData:
    """A bag read into arrays (see the module docstring for the alignment rule)."""

    path: Path
    topics: dict[str, TopicSeries]
    clock_s: FloatArray
    sample_time_s: float
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    """``{node: {dotted name: value}}`` at the start (``/gpc/param_snapshot``)."""
    params_end: dict[str, dict[str, Any]] = field(default_factory=dict)
    """The same at the end of the run (``/gpc/param_snapshot_end``; empty if not recorded)."""
    run_info: dict[str, Any] = field(default_factory=dict)
    """``/gpc/run_info`` (package version, scenario file name and text, ...) merged over the
    ``custom_data`` of metadata.yaml."""
    available: dict[str, str] = field(default_factory=dict)
    """Topic -> type of every topic in the bag, read or not (``topics=`` reads a subset)."""

    @property
    def n_samples(self) -> int:
        """Samples on the clock (``/clock`` messages)."""
        return int(self.clock_s.size)

    def __contains__(self, topic: object) -> bool:
        return isinstance(topic, str) and _absolute(topic) in self.topics

    def series(self, topic: str) -> TopicSeries:
        """The series of ``topic`` (relative names are taken as absolute: ``y`` is ``/y``)."""
        name = _absolute(topic)
        if name not in self.topics:
            msg = f'{self.path}: no topic {name} (topics: {sorted(self.topics)})'
            raise KeyError(msg)
        return self.topics[name]

    def signal(self, topic: str, n_samples: int | None = None) -> FloatArray:
        """A Float64 topic per sample (``n_samples`` long, default all; NaN where missing)."""
        series = self.series(topic)
        values = np.asarray(series.values, dtype=float)
        if values.ndim != 1:
            msg = f'{series.topic}: {series.msgtype} is not a scalar signal'
            raise ValueError(msg)
        n = self.n_samples if n_samples is None else n_samples
        out = np.full(n, np.nan)
        keep = series.samples < n
        out[series.samples[keep]] = values[keep]
        return out


def _absolute(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


# -- reading --------------------------------------------------------------------------------
def _reader_paths(path: Path) -> list[Path]:
    if not path.exists():
        msg = f'bag {path} does not exist'
        raise BagError(msg)
    if path.is_file() and path.suffix != '.mcap':
        msg = f'bag {path}: expected a bag directory or a .mcap file'
        raise BagError(msg)
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) != 1:
            msg = f'bag {path}: no metadata.yaml and not exactly one .mcap file'
            raise BagError(msg)
        return mcaps
    return [path]


def reader_paths(path: Path) -> list[Path]:
    """What to open with AnyReader: the bag directory, or its one .mcap without metadata.yaml.

    Raises
    ------
    BagError
        The path is missing, not a directory or ``.mcap`` file, or a directory without
        metadata.yaml and not exactly one ``.mcap`` file.
    """
    return _reader_paths(path)


def _float64(raw: bytes | memoryview) -> float | None:
    data = bytes(raw)
    if len(data) == 12 and data[:4] == _CDR_LE:
        value: float = struct.unpack_from('<d', data, 4)[0]
        return value
    return None


def _layout_parts(layout: Any) -> tuple[tuple[str, int], ...]:
    """The labelled parts of a layout: one dimension per part, ``(label, size)``."""
    return tuple((str(d.label), int(d.size)) for d in layout.dim)


def part_columns(parts: Sequence[tuple[str, int]]) -> tuple[str, ...]:
    """Column labels of labelled parts: ``label`` for a part of size 1, else ``label[i]``."""
    columns: list[str] = []
    for label, size in parts:
        columns += [label] if size == 1 else [f'{label}[{i}]' for i in range(size)]
    return tuple(columns)


def _stack_rows(rows: Sequence[FloatArray]) -> FloatArray:
    width = max((row.size for row in rows), default=0)
    out = np.full((len(rows), width), np.nan)
    for i, row in enumerate(rows):
        out[i, : row.size] = row
    return out


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _yaml_or_none(text: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return None


def parse_snapshots(texts: Iterable[str]) -> dict[str, dict[str, Any]]:
    """``/gpc/param_snapshot`` texts -> ``{node: {dotted name: value}}`` (later ones win)."""
    params: dict[str, dict[str, Any]] = {}
    for text in texts:
        document = _yaml_or_none(text)
        if not isinstance(document, Mapping):
            continue
        for node, body in document.items():
            values = body.get('ros__parameters', {}) if isinstance(body, Mapping) else {}
            params[str(node)] = _flatten(values)
    return params


def _mcap_files(path: Path) -> list[Path] | None:
    """The MCAP files of a bag for the fast reader, or None (other storage, compression)."""
    if path.is_file():
        return [path]
    meta_path = path / 'metadata.yaml'
    if not meta_path.is_file():
        return None
    try:
        meta = yaml.safe_load(meta_path.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        files = [path / str(name) for name in meta['relative_file_paths']]
        plain = meta.get('storage_identifier') == 'mcap' and not meta.get('compression_mode')
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None  # rosbags gives the error
    if not plain or not files or not all(f.suffix == '.mcap' and f.is_file() for f in files):
        return None
    return files


def _read_messages(  # noqa: PLR0917  (a private helper of read_bag, filling its tables)
    bag_path: Path,
    wanted: set[str] | None,
    stamps: dict[str, Any],
    raw_values: dict[str, Any],
    types: dict[str, str],
    parts: dict[str, tuple[tuple[str, int], ...]],
) -> dict[str, str]:
    """Fill the per-topic tables of :func:`read_bag`; returns every topic -> type.

    Finished MCAP files go through :mod:`gpc_ros.bag.mcap_reader` (bulk decoding); anything else
    through rosbags' AnyReader, one message at a time.
    """
    typestore = get_typestore(Stores.ROS2_JAZZY)
    paths = _reader_paths(bag_path)
    files = _mcap_files(paths[0])
    if files is not None:
        try:
            available, decoded = read_mcap(files, wanted, typestore)
        except Unsupported:
            pass
        else:
            for topic, data in decoded.items():
                types[topic] = data.msgtype
                stamps[topic] = data.stamps_ns
                raw_values[topic] = data.values
                if data.parts:
                    parts[topic] = data.parts
            return available
    with AnyReader(paths, default_typestore=typestore) as reader:
        available = {c.topic: c.msgtype for c in reader.connections}
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for c in connections:
            types[c.topic] = c.msgtype
            stamps.setdefault(c.topic, [])
            raw_values.setdefault(c.topic, [])
        # (an empty list would mean every connection to rosbags)
        messages = reader.messages(connections=connections) if connections else iter(())
        for connection, stamp, raw in messages:
            topic, msgtype = connection.topic, connection.msgtype
            value: Any = _float64(raw) if msgtype == FLOAT64 else None
            if value is None:
                msg: Any = reader.deserialize(raw, msgtype)
                if msgtype == FLOAT64:
                    value = float(msg.data)
                elif msgtype == MULTI_ARRAY:
                    value = np.asarray(msg.data, dtype=float)
                    parts.setdefault(topic, _layout_parts(msg.layout))
                elif msgtype == UINT64:
                    value = float(msg.data)
                elif msgtype == STRING:
                    value = str(msg.data)
                elif msgtype == CLOCK_TYPE:
                    value = msg.clock.sec + msg.clock.nanosec * 1e-9
                else:
                    value = msg
            stamps[topic].append(int(stamp))
            raw_values[topic].append(value)
    return available


SAMPLED_TOPICS = {
    '/y': ('/sample/y', '/y_plant'),
    '/u_applied': ('/sample/u_applied', '/u_applied_plant'),
    '/setpoint': ('/sample/setpoint', '/setpoint_operator'),
}
"""An outside plant's bag: the stack's per-sample topics, read as the loop's ``y``,
``u_applied`` and ``setpoint``; the plant's own ``/y`` and ``/u_applied`` (at its own rate) and
the operator's ``/setpoint`` are renamed as given."""


SAMPLER_SIGNALS = '/plant/signals'
"""An outside plant's bag: the sampler's per-sample columns, among them ``missed`` and
``wall_s`` (:func:`outside_samples`)."""


def outside_samples(data: BagData) -> tuple[FloatArray, npt.NDArray[np.bool_]] | None:
    """An outside plant's bag: ``(wall_s, missed)`` per sample, the wall-clock instant of each
    sample (plant seconds since sample 0) and whether it was missed; None for any other bag.

    From the sampler's ``plant/signals`` (columns ``wall_s`` and ``missed``, one row per
    sample); a sample without a row (the end of a run stopped by Ctrl-C) is taken one Ts after
    the one before and not missed.
    """
    if SAMPLER_SIGNALS not in data:
        return None
    signals = data.series(SAMPLER_SIGNALS)
    if 'wall_s' not in signals.labels or 'missed' not in signals.labels:
        return None
    n = max(data.n_samples, int(signals.samples.max(initial=-1)) + 1)
    wall = np.full(n, np.nan)
    missed = np.zeros(n, dtype=bool)
    keep = signals.samples < n
    wall[signals.samples[keep]] = signals.column('wall_s')[keep]
    missed[signals.samples[keep]] = signals.column('missed')[keep] > 0.5
    ts = data.sample_time_s if math.isfinite(data.sample_time_s) else 1.0
    for k in range(n):  # rows not recorded: one Ts after the sample before
        if not math.isfinite(wall[k]):
            wall[k] = wall[k - 1] + ts if k > 0 else 0.0
    return wall, missed


def read_bag(
    path: str | Path,
    *,
    topics: Collection[str] | None = None,
    per_sample: Collection[str] | None = None,
) -> BagData:
    """Read a bag directory or ``.mcap`` file into per-topic arrays aligned on ``/clock``.

    Parameters
    ----------
    path
        A rosbag2 bag directory or a single ``.mcap`` file.
    topics
        Read only these topics (``/clock`` and the parameter snapshot are always read).
    per_sample
        Topics to align by position; None applies the message-count rule of the module
        docstring.

    Raises
    ------
    BagError
        The path is missing or not a bag, or rosbags cannot open it.
    """
    bag_path = Path(path)
    wanted = None if topics is None else {_absolute(t) for t in topics} | {CLOCK, *META_TOPICS}
    if wanted is not None:
        wanted |= {sampled for raw, (sampled, _) in SAMPLED_TOPICS.items() if raw in wanted}
    stamps: dict[str, list[int]] = {}
    raw_values: dict[str, list[Any]] = {}
    types: dict[str, str] = {}
    parts: dict[str, tuple[tuple[str, int], ...]] = {}
    try:
        available = _read_messages(bag_path, wanted, stamps, raw_values, types, parts)
    except BagError:
        raise
    except Exception as exc:  # rosbags raises its own error types for damaged or foreign files
        msg = f'bag {bag_path}: cannot read ({type(exc).__name__}: {exc})'
        if isinstance(exc, UnfinishedError) or (
            bag_path.is_dir() and not (bag_path / 'metadata.yaml').exists()
        ):
            msg += f'; was its recorder killed? try gpc-ros bag recover {path}'
        raise BagError(msg) from exc

    clock_s = np.asarray(raw_values.get(CLOCK, []), dtype=float)
    clock_stamps = np.asarray(stamps.get(CLOCK, []), dtype=np.int64)
    n_clock = clock_s.size
    params = parse_snapshots(raw_values.get(SNAPSHOT_TOPIC, []))
    params_end = parse_snapshots(raw_values.get(SNAPSHOT_END_TOPIC, []))
    run_info = _custom_data(bag_path)
    for text in raw_values.get(RUN_INFO_TOPIC, []):
        document = _yaml_or_none(text)
        if isinstance(document, Mapping):
            run_info.update({str(k): v for k, v in document.items()})
    series: dict[str, TopicSeries] = {}
    for topic, msgtype in types.items():
        topic_stamps = np.asarray(stamps[topic], dtype=np.int64)
        values: Any = raw_values[topic]
        if msgtype in {FLOAT64, CLOCK_TYPE, UINT64}:
            values = np.asarray(values, dtype=float)
        elif msgtype == MULTI_ARRAY and not isinstance(values, np.ndarray):
            values = _stack_rows(values)
        count = topic_stamps.size
        numeric = msgtype in {FLOAT64, MULTI_ARRAY, UINT64}
        if topic == CLOCK:
            aligned = True
        elif per_sample is not None:
            aligned = topic in {_absolute(t) for t in per_sample}
        else:
            aligned = numeric and n_clock - PER_SAMPLE_SLACK <= count <= n_clock + 1
        if aligned:
            samples = np.arange(count, dtype=np.int64)
        else:
            samples = np.searchsorted(clock_stamps, topic_stamps, side='right') - 1
            samples = np.maximum(samples, 0).astype(np.int64)
        topic_parts = parts.get(topic, ())
        series[topic] = TopicSeries(
            topic, msgtype, topic_stamps, samples, values, part_columns(topic_parts), topic_parts
        )
    for raw, (sampled, renamed) in SAMPLED_TOPICS.items():
        # an outside plant's bag: the loop's y is the sampled one, the plant's own is kept
        if sampled in series:
            if raw in series:
                series[renamed] = dataclasses.replace(series[raw], topic=renamed)
            series[raw] = dataclasses.replace(series.pop(sampled), topic=raw)
    return BagData(
        bag_path,
        series,
        clock_s,
        _sample_time(clock_s, params),
        params,
        params_end,
        run_info,
        dict(sorted(available.items())),
    )


def _custom_data(path: Path) -> dict[str, Any]:
    """The ``custom_data`` of a bag directory's metadata.yaml (empty without one)."""
    meta = path / 'metadata.yaml'
    if not meta.is_file():
        return {}
    try:
        document = yaml.safe_load(meta.read_text(encoding='utf-8'))
        custom = document['rosbag2_bagfile_information'].get('custom_data') or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}
    if not isinstance(custom, Mapping):
        return {}
    return {str(k).removeprefix('gpc_ros.'): v for k, v in custom.items()}


def _sample_time(clock_s: FloatArray, params: Mapping[str, Mapping[str, Any]]) -> float:
    if clock_s.size >= 2:
        return float(np.median(np.diff(clock_s)))
    for values in params.values():
        for name in ('lockstep.sample_time_s', 'sample_time_s'):
            value = values.get(name)
            if isinstance(value, int | float) and value > 0:
                return float(value)
    return math.nan


# -- writing --------------------------------------------------------------------------------
CUSTOM_DATA_KEYS = ('package', 'package_version', 'source', 'scenario_file')
"""The run-info entries also stored in metadata.yaml's ``custom_data`` (short strings)."""


def run_info_document(
    *, source: str, scenario_file: str | Path | None = None, scenario_text: str | None = None
) -> dict[str, Any]:
    """What a bag records about its run (``/gpc/run_info``, YAML).

    Parameters
    ----------
    source
        Who wrote the bag: ``recorder`` (the node stack) or ``in-process``.
    scenario_file
        The scenario's params file (its name and, unless ``scenario_text`` is given, its text
        are stored).
    scenario_text
        The params file's text, if already read.
    """
    from gpc_ros import __version__  # noqa: PLC0415

    info: dict[str, Any] = {
        'package': 'gpc_ros',
        'package_version': __version__,
        'source': source,
        'created': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
    }
    if scenario_file is not None:
        path = Path(scenario_file)
        info['scenario_file'] = str(path)
        if scenario_text is None:
            try:
                scenario_text = path.read_text(encoding='utf-8')
            except OSError as exc:
                scenario_text = f'(not readable: {exc})'
    if scenario_text is not None:
        info['scenario'] = scenario_text
    return info


def custom_data(info: Mapping[str, Any]) -> dict[str, str]:
    """The :data:`CUSTOM_DATA_KEYS` entries of a run-info document, as strings."""
    return {f'gpc_ros.{k}': str(info[k]) for k in CUSTOM_DATA_KEYS if k in info}


def same_parameter_value(a: Any, b: Any) -> bool:
    """Parameter values equal, NaN equal to NaN (a NaN parameter at both ends is not a change)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(
            same_parameter_value(x, y) for x, y in zip(a, b, strict=True)
        )
    return bool(a == b)


def params_document(node_name: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """``{'/node': {'ros__parameters': {...}}}`` with dotted names nested (a params file).

    The same document the recorder node stores for a live node.
    """
    tree: dict[str, Any] = {}
    for name in sorted(values):
        branch = tree
        *parents, leaf = name.split('.')
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = _plain(values[name])
    full = '/' + node_name.lstrip('/')
    return {full: {'ros__parameters': tree}}


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value

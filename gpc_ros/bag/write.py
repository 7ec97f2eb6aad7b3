"""The in-process record as a bag, in the node stack's layout (ROS-free: rosbags only).

Writing (:func:`write_record`): a :class:`gpc_ros.sim.simulator.Record` becomes the bag the node
stack records: rosbag2 metadata version 9, MCAP storage, the same topic names and types
(:data:`RECORD_TOPICS`), ``/clock`` at ``t Ts``, log stamps ``start_ns + t Ts`` (the messages
of sample ``t`` share its stamp, ``/clock`` first), and one ``/gpc/param_snapshot`` String per
node, the YAML of ``{'/node': {'ros__parameters': {...}}}`` (loadable as a params file).

It holds :func:`write_record` and its Float64MultiArray builder; the layout (topic names and
types, the snapshot and run-info documents) comes from :mod:`gpc_ros.bag.io`. It may import
:mod:`gpc_ros.bag.io`, the layers below ``bag`` (the record of :mod:`gpc_ros.sim.simulator`)
and rosbags.
"""

from __future__ import annotations

import copy
import math
import struct
import time
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from gpc_ros.bag.io import (
    _CDR_LE,
    ACK_TOPICS,
    CLOCK,
    CLOCK_TYPE,
    MULTI_ARRAY,
    PARAMETER_EVENT,
    PARAMETER_EVENTS,
    RECORD_TOPICS,
    RUN_INFO_TOPIC,
    SNAPSHOT_END_TOPIC,
    SNAPSHOT_TOPIC,
    STRING,
    UINT64,
    BagError,
    _absolute,
    _plain,
    custom_data,
    params_document,
    run_info_document,
)
from gpc_ros.core.contracts import PlantSample
from gpc_ros.scenario.layouts import ParameterChange
from gpc_ros.sim.simulator import Record


def _multi_array(typestore: Any, parts: Sequence[tuple[str, Sequence[float]]]) -> Any:
    """A Float64MultiArray of labelled parts, one dimension ``(label, size)`` per part: the
    layout the nodes publish (:func:`gpc_ros.nodes.messages.float_array`)."""
    types = typestore.types
    dims: list[Any] = []
    data: list[float] = []
    for label, values in parts:
        dims.append(types['std_msgs/msg/MultiArrayDimension'](label, len(values), 1))
        data.extend(float(v) for v in values)
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=0)
    return types[MULTI_ARRAY](layout=layout, data=np.asarray(data, dtype=float))


_PARAMETER_TYPES = {bool: 1, int: 2, float: 3, str: 4}
_ARRAY_FIELDS = {6: 'bool_array_value', 7: 'integer_array_value', 8: 'double_array_value'}
_ARRAY_FIELDS[9] = 'string_array_value'
_VALUE_FIELDS = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value'}


def _parameter_value(typestore: Any, value: object) -> Any:
    """An ``rcl_interfaces/msg/ParameterValue`` of a parameter value, its type inferred as
    rclpy's ``Parameter`` infers it (bool before int; a list by its elements)."""
    types = typestore.types
    fields: dict[str, Any] = {
        'bool_value': False,
        'integer_value': 0,
        'double_value': 0.0,
        'string_value': '',
        'byte_array_value': np.array([], dtype=np.uint8),
        'bool_array_value': np.array([], dtype=bool),
        'integer_array_value': np.array([], dtype=np.int64),
        'double_array_value': np.array([], dtype=float),
        'string_array_value': [],
    }
    kind = _PARAMETER_TYPES.get(type(value))
    if kind is not None:
        fields[_VALUE_FIELDS[kind]] = value
    elif isinstance(value, list | tuple) and not value:
        kind = 5  # rclpy's type of an empty list: a byte array
    elif isinstance(value, list | tuple):
        element = {type(v) for v in value}
        kind = next(
            (k for k, cls in ((6, bool), (7, int), (8, float), (9, str)) if element <= {cls}), None
        )
        if kind is None:
            msg = f'parameter value {value!r}: not a list of one type of bool, int, float, str'
            raise BagError(msg)
        dtype = {6: bool, 7: np.int64, 8: float}.get(kind)
        fields[_ARRAY_FIELDS[kind]] = list(value) if dtype is None else np.array(value, dtype)
    else:
        msg = f'parameter value {value!r}: not a bool, int, float, str or list of one of them'
        raise BagError(msg)
    return types['rcl_interfaces/msg/ParameterValue'](type=kind, **fields)


def _message(typestore: Any, content: object, sec: int, nanosec: int) -> Any:
    """The message of a :class:`gpc_ros.sim.simulator.Record` ``messages`` entry: text is a
    String, labelled parts a Float64MultiArray, a :class:`ParameterChange` a ParameterEvent
    stamped with the sample's time."""
    types = typestore.types
    if isinstance(content, str):
        return types[STRING](data=content)
    if isinstance(content, ParameterChange):
        changed = [
            types['rcl_interfaces/msg/Parameter'](name, _parameter_value(typestore, value))
            for name, value in content.changed
        ]
        return types[PARAMETER_EVENT](
            stamp=types['builtin_interfaces/msg/Time'](sec, nanosec),
            node=content.node,
            new_parameters=[],
            changed_parameters=changed,
            deleted_parameters=[],
        )
    return _multi_array(typestore, content)  # type: ignore[arg-type]


def _set(values: dict[str, Any], name: str, value: object, *, keep: bool = False) -> None:
    """Set a dotted parameter name in a params section (nested like a params file);
    ``keep``: not when it is set already."""
    *parents, leaf = name.split('.')
    branch = values
    for part in parents:
        branch = branch.setdefault(part, {})
    if not (keep and leaf in branch):
        branch[leaf] = value


def _start_params(
    params: Mapping[str, Mapping[str, Any]], record: Record
) -> dict[str, dict[str, Any]]:
    """Each node's parameters at the start: ``params`` and, where it does not set them, the
    starting values of what the events change (``Record.start_parameters``)."""
    start = {
        node: copy.deepcopy(dict(values))
        for node, values in params.items()
        if not node.startswith('/**')
    }
    for node, values in record.start_parameters.items():
        for name, value in values.items():
            _set(start.setdefault(node, {}), name, value, keep=True)
    return start


def _end_params(
    start: Mapping[str, Mapping[str, Any]], record: Record
) -> dict[str, dict[str, Any]]:
    """Each node's parameters at the end of the run: the start ones with the record's
    ``/parameter_events`` changes applied in order."""
    end = {node: copy.deepcopy(dict(values)) for node, values in start.items()}
    for _, change in record.messages.get('/parameter_events', ()):
        if isinstance(change, ParameterChange):
            for name, value in change.changed:
                _set(end.setdefault(change.node.lstrip('/'), {}), name, value)
    return end


def write_record(
    record: Record,
    path: str | Path,
    *,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    initial: PlantSample | None = None,
    topics: Collection[str] | None = None,
    start_ns: int | None = None,
    run_info: Mapping[str, Any] | None = None,
) -> Path:
    """Write an in-process record as a rosbag2 v9 MCAP bag in the node stack's layout.

    Parameters
    ----------
    record
        The run (:func:`gpc_ros.scenario.stack.run_in_process`).
    path
        The bag directory to create; an existing path is an error.
    params
        ``{node: {dotted param: value}}``: one ``/gpc/param_snapshot`` message per node.
    initial
        The plant's sample 0 (``plant.reset()``): the plant publishes what it applied over the
        *last* sample, so ``u_applied`` and ``plant/signals`` of sample 0 come from here (NaN
        and the first recorded signals without it).
    topics
        Write only these (for example ``Stack.topics``); default every topic of
        :data:`RECORD_TOPICS` the record has data for.
    start_ns
        Log stamp of sample 0 (default: now).
    run_info
        The ``/gpc/run_info`` document (default :func:`run_info_document` with source
        ``in-process``); its short entries also go to metadata.yaml's ``custom_data``.

    Returns
    -------
    Path
        The bag directory.
    """
    bag_path = Path(path)
    if bag_path.exists():
        msg = f'bag path {bag_path} exists already; not overwriting'
        raise BagError(msg)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = typestore.types
    base = time.time_ns() if start_ns is None else int(start_ns)
    n = int(record.y.size)
    wanted = set(RECORD_TOPICS) if topics is None else {_absolute(t) for t in topics}
    wanted |= {
        CLOCK,
        SNAPSHOT_TOPIC,
        SNAPSHOT_END_TOPIC,
        RUN_INFO_TOPIC,
        PARAMETER_EVENTS,
    }  # the recorder: always
    names = list(record.signals)
    # What the plant publishes at t is the sample it holds: signals of step t - 1.
    first_signals = dict(initial.signals) if initial is not None else {}
    signal_rows = [
        {k: float(first_signals.get(k, record.signals[k][0])) for k in names},
        *({k: float(record.signals[k][t]) for k in names} for t in range(n - 1)),
    ]
    u_applied = [initial.u_applied if initial is not None else math.nan]
    u_applied += [float(v) for v in record.u_applied[: n - 1]]
    tuning = {int(str(entry['sample'])): entry for entry in record.tuning}
    published: dict[int, list[tuple[str, object]]] = {}
    for topic, messages in record.messages.items():
        for t, content in messages:
            published.setdefault(t, []).append((_absolute(topic), content))
    info = dict(run_info) if run_info is not None else run_info_document(source='in-process')
    writer = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP)
    for key, value in custom_data(info).items():
        writer.set_custom_data(key, value)
    writer.open()
    try:
        conns: dict[str, Any] = {}

        def conn(topic: str) -> Any:
            if topic not in conns:
                conns[topic] = writer.add_connection(
                    topic, RECORD_TOPICS[topic], typestore=typestore
                )
            return conns[topic]

        def put(topic: str, stamp: int, msg: Any) -> None:
            if topic in wanted:
                data = typestore.serialize_cdr(msg, RECORD_TOPICS[topic])
                writer.write(conn(topic), stamp, data)

        def put_float(topic: str, stamp: int, value: float) -> None:
            if topic in wanted:
                writer.write(conn(topic), stamp, _CDR_LE + struct.pack('<d', value))

        put(RUN_INFO_TOPIC, base, types[STRING](data=yaml.safe_dump(info, sort_keys=False)))
        start_params = _start_params(params or {}, record)
        for node, values in start_params.items():
            text = yaml.safe_dump(params_document(node, values), sort_keys=False)
            put(SNAPSHOT_TOPIC, base, types[STRING](data=text))
        for t in range(n):
            ns = round(t * record.sample_time_s * 1e9)
            stamp = base + ns
            sec, nanosec = divmod(ns, 1_000_000_000)
            put(
                CLOCK, stamp, types[CLOCK_TYPE](types['builtin_interfaces/msg/Time'](sec, nanosec))
            )
            put_float('/y', stamp, float(record.y[t]))
            put_float('/u_applied', stamp, u_applied[t])
            if names:
                row = signal_rows[t]
                put(
                    '/plant/signals',
                    stamp,
                    _multi_array(typestore, [(k, [row[k]]) for k in names]),
                )
                for key in ('d_u', 'd_y'):
                    if key in row:
                        put_float(f'/plant/{key}', stamp, row[key])
            put_float('/setpoint', stamp, float(record.w[t]))
            if t < len(record.theta) and not published:
                A, B = record.theta[t]
                accepted = 1.0 if t >= len(record.accepted) or record.accepted[t] else 0.0
                parts = [('a', A[1:]), ('b', B), ('c', ()), ('accepted', (accepted,))]
                put('/model', stamp, _multi_array(typestore, parts))
            if t < len(record.prediction_error):
                put_float('/prediction_error', stamp, float(record.prediction_error[t]))
            put_float('/u', stamp, float(record.u[t]))
            for topic, content in published.get(t, ()):
                put(topic, stamp, _message(typestore, content, sec, nanosec))
            if not published:  # a record of a bare ClosedLoop: what it holds
                if record.diagnostics:
                    diag = [(k, [values[t]]) for k, values in record.diagnostics.items()]
                    put('/controller/diagnostics', stamp, _multi_array(typestore, diag))
                if t in tuning:
                    changes = {k: _plain(v) for k, v in tuning[t].items()}
                    text = yaml.safe_dump(changes, sort_keys=True)
                    put('/supervisor/decision', stamp, types[STRING](data=text))
            for ack in ACK_TOPICS:
                if ack in wanted:
                    put(ack, stamp, types[UINT64](data=t))
        if published:  # the recorder's end snapshot: the start one with every change applied
            end_stamp = base + round((n - 1) * record.sample_time_s * 1e9)
            for node, values in _end_params(start_params, record).items():
                text = yaml.safe_dump(params_document(node, values), sort_keys=False)
                put(SNAPSHOT_END_TOPIC, end_stamp, types[STRING](data=text))
    finally:
        writer.close()
    return bag_path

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
    RECORD_TOPICS,
    RUN_INFO_TOPIC,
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
    wanted |= {CLOCK, SNAPSHOT_TOPIC, RUN_INFO_TOPIC}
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
        for node, values in (params or {}).items():
            if node.startswith('/**'):
                continue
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
            if t < len(record.theta):
                A, B = record.theta[t]
                accepted = 1.0 if t >= len(record.accepted) or record.accepted[t] else 0.0
                parts = [('a', A[1:]), ('b', B), ('c', ()), ('accepted', (accepted,))]
                put('/model', stamp, _multi_array(typestore, parts))
            if t < len(record.prediction_error):
                put_float('/prediction_error', stamp, float(record.prediction_error[t]))
            put_float('/u', stamp, float(record.u[t]))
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
    finally:
        writer.close()
    return bag_path

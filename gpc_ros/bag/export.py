"""``gpc-ros bag export BAG``: a bag as CSV, one row per sample, one column per signal.

Columns: ``sample`` (k), ``t_s`` (the ``/clock`` value, k Ts), for an outside plant's bag
``t_wall_s`` (the sample's wall-clock instant, s since sample 0: ``plant/signals`` column
``wall_s``; a stall of the stack shows as a step of more than Ts), then per topic, by name:

- ``std_msgs/Float64`` and ``std_msgs/UInt64``: one column named by the topic (``/y``);
- ``std_msgs/Float64MultiArray``: one column per layout label, ``/model.a[0]``,
  ``/plant/signals.inlet_flow_cm3_s`` (a part of size 1 is just its label);
- any other type (``std_msgs/String``, ``diagnostic_msgs/DiagnosticArray``,
  ``rcl_interfaces/ParameterEvent``, ...): one column holding the JSON array of the messages
  recorded in that sample (strings as strings, messages as objects of their fields), empty
  when there is none.

Per-sample topics are aligned by position, the others by receive stamp
(:mod:`gpc_ros.bag.io`); a numeric topic aligned by stamp shows the last message of each sample.
Numbers are written with Python's shortest round-trip ``repr``; a missing value is empty.
The parameter snapshots and the run info are left out unless named in ``--topics``.

Examples
--------
::

    gpc-ros bag export bags/demo --out demo.csv
    gpc-ros bag export bags/demo --topics y u setpoint model --start 400 --end 1000
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from gpc_ros.bag.command import (
    add_bag_argument,
    add_command,
    add_range_arguments,
    check_topics,
    load,
    sample_range,
)
from gpc_ros.bag.io import (
    CLOCK,
    FLOAT64,
    META_TOPICS,
    MULTI_ARRAY,
    SAMPLER_SIGNALS,
    UINT64,
    BagData,
    BagError,
    TopicSeries,
    outside_samples,
)

HELP = 'CSV: one row per sample, one column per signal'


def message_dict(msg: Any) -> Any:
    """A deserialised message as plain JSON-able values (field order kept)."""
    if dataclasses.is_dataclass(msg) and not isinstance(msg, type):
        return {
            f.name: message_dict(getattr(msg, f.name))
            for f in dataclasses.fields(msg)
            if not f.name.startswith('_')
        }
    if isinstance(msg, np.ndarray):
        return [message_dict(v) for v in msg.tolist()]
    if isinstance(msg, list | tuple):
        return [message_dict(v) for v in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    if isinstance(msg, bytes):
        return list(msg)
    return msg


def _number(value: float, integer: bool) -> str:
    if math.isnan(value):
        return ''
    return str(int(value)) if integer else repr(float(value))


def _numeric_rows(series: TopicSeries, k0: int, k1: int) -> np.ndarray:
    """Values per sample ``k0 <= k < k1`` (the last message of a sample; NaN if none)."""
    values = np.asarray(series.values, dtype=float)
    width = 1 if values.ndim == 1 else values.shape[1]
    out = np.full((k1 - k0, width), np.nan)
    keep = (series.samples >= k0) & (series.samples < k1)
    rows = values[keep].reshape(-1, width)
    out[series.samples[keep] - k0] = rows  # later messages of a sample overwrite earlier ones
    return out


def _event_cells(series: TopicSeries, k0: int, k1: int) -> list[str]:
    cells: list[list[Any]] = [[] for _ in range(k1 - k0)]
    for k, value in zip(series.samples, series.values, strict=True):
        if k0 <= k < k1:
            cells[int(k) - k0].append(value if isinstance(value, str) else message_dict(value))
    return [json.dumps(c, ensure_ascii=False) if c else '' for c in cells]


def columns(
    data: BagData, topics: Sequence[str], k0: int, k1: int
) -> Iterator[tuple[str, list[str]]]:
    """``(column name, cells)`` of each topic, samples ``k0 <= k < k1``."""
    for topic in topics:
        if topic == CLOCK:
            continue
        series = data.topics[topic]
        if series.msgtype in {FLOAT64, UINT64}:
            rows = _numeric_rows(series, k0, k1)
            integer = series.msgtype == UINT64
            yield topic, [_number(v, integer) for v in rows[:, 0]]
        elif series.msgtype == MULTI_ARRAY:
            rows = _numeric_rows(series, k0, k1)
            labels = series.labels or tuple(f'[{i}]' for i in range(rows.shape[1]))
            for i, label in enumerate(labels):
                yield f'{topic}.{label}', [_number(v, False) for v in rows[:, i]]
        else:
            yield topic, _event_cells(series, k0, k1)


def default_topics(data: BagData) -> list[str]:
    """Every topic but ``/clock`` (the ``t_s`` column) and the snapshots and run info."""
    return sorted(t for t in data.topics if t != CLOCK and t not in META_TOPICS)


def write_csv(
    data: BagData,
    out: IO[str],
    *,
    topics: Sequence[str] | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> int:
    """Write the CSV of a bag; returns the number of rows (samples)."""
    names = default_topics(data) if topics is None else check_topics(data, topics)
    k0, k1 = sample_range(data.n_samples, data.sample_time_s, start_s, end_s)
    header = ['sample', 't_s']
    cells: list[list[str]] = [
        [str(k) for k in range(k0, k1)],
        [repr(float(t)) for t in data.clock_s[k0:k1]],
    ]
    outside = outside_samples(data)
    if outside is not None:
        header.append('t_wall_s')
        cells.append([repr(float(t)) for t in outside[0][k0:k1]])
    for name, column in columns(data, names, k0, k1):
        header.append(name)
        cells.append(column)
    writer = csv.writer(out, lineterminator='\n')
    writer.writerow(header)
    writer.writerows(zip(*cells, strict=True))
    return k1 - k0


def register(subparsers: Any) -> None:
    parser = add_command(subparsers, 'export', HELP, __doc__)
    add_bag_argument(parser)
    parser.add_argument(
        '--out', type=Path, metavar='FILE.csv', help='output file (default stdout)'
    )
    parser.add_argument(
        '--topics', nargs='+', metavar='TOPIC', help='only these topics (default: all signals)'
    )
    add_range_arguments(parser)
    parser.add_argument('--force', action='store_true', help='overwrite an existing --out file')
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.out is not None and args.out.exists() and not args.force:
        msg = f'--out: {args.out} exists already; not overwriting (use --force)'
        raise BagError(msg)
    topics = None if args.topics is None else list(args.topics)
    # an outside plant's wall-clock instants (t_wall_s) come from plant/signals
    data = load(args.bag, None if topics is None else [*topics, SAMPLER_SIGNALS])
    if topics is not None:
        check_topics(data, topics)
    sample_range(data.n_samples, data.sample_time_s, args.start, args.end)  # before any file
    if args.out is None:
        write_csv(data, sys.stdout, topics=topics, start_s=args.start, end_s=args.end)
        return 0
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open('w', encoding='utf-8', newline='') as stream:
            rows = write_csv(data, stream, topics=topics, start_s=args.start, end_s=args.end)
    except OSError as exc:
        msg = f'--out: cannot write {args.out} ({exc.strerror or exc})'
        raise BagError(msg) from None
    print(f'wrote {rows} samples to {args.out}', file=sys.stderr)
    return 0

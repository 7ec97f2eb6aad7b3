"""``gpc-ros bag info BAG``: what a bag holds (like ``ros2 bag info``, plus the run).

Storage, metadata version, files and size; the recording's duration (log stamps) and the
run's samples and sample time (``/clock``); every topic with its type and message count and
whether it is aligned per sample; the run info (package version, scenario file and the
source of the bag); the parameter snapshot of every node (at the start, and the parameters
that differ at the end). ``--json`` prints all of it, the scenario text included.

Examples
--------
::

    gpc-ros bag info bags/demo
    gpc-ros bag info bags/demo --json | jq .params
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from gpc_ros.bag.command import add_bag_argument, add_command, require_stack_bag
from gpc_ros.bag.io import (
    BagError,
    params_document,
    read_bag,
    reader_paths,
    same_parameter_value,
)
from gpc_ros.bag.report_text import json_text

HELP = 'duration, topics, counts, scenario, version and parameters of a bag'


@dataclass
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    per_sample: bool


@dataclass
class BagInfo:
    """What ``bag info`` shows (JSON: :meth:`as_dict`)."""

    path: str
    storage: str
    version: int | None
    files: list[str]
    size_bytes: int
    start_ns: int
    end_ns: int
    message_count: int
    samples: int
    sample_time_s: float
    topics: list[TopicInfo]
    run_info: dict[str, Any] = field(default_factory=dict)
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    params_end: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9

    def as_dict(self) -> dict[str, Any]:
        return {
            'path': self.path,
            'storage': self.storage,
            'version': self.version,
            'files': self.files,
            'size_bytes': self.size_bytes,
            'start_ns': self.start_ns,
            'end_ns': self.end_ns,
            'duration_s': self.duration_s,
            'message_count': self.message_count,
            'samples': self.samples,
            'sample_time_s': self.sample_time_s,
            'topics': [vars(t) for t in self.topics],
            'run_info': self.run_info,
            'params': self.params,
            'params_end': self.params_end,
        }


def _metadata(path: Path) -> tuple[str, int | None]:
    meta = path / 'metadata.yaml'
    if not meta.is_file():
        return 'mcap', None
    try:
        info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        return str(info.get('storage_identifier', '?')), int(info['version'])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        msg = f'bag {path}: metadata.yaml is not readable ({exc})'
        raise BagError(msg) from None


def bag_info(path: Path) -> BagInfo:
    """Read what :class:`BagInfo` holds (only ``/clock`` and the snapshots are decoded)."""
    data = read_bag(path, topics=())
    require_stack_bag(data)
    storage, version = _metadata(path) if path.is_dir() else ('mcap', None)
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    try:
        with AnyReader(
            reader_paths(path),
            default_typestore=get_typestore(Stores.ROS2_JAZZY),
        ) as reader:
            counts: dict[str, tuple[str, int]] = {}
            for c in reader.connections:
                _, previous = counts.get(c.topic, ('', 0))
                counts[c.topic] = (c.msgtype, previous + int(c.msgcount))
            start_ns, end_ns = int(reader.start_time), int(reader.end_time)
    except Exception as exc:  # rosbags' own error types for damaged files
        msg = f'bag {path}: cannot read ({type(exc).__name__}: {exc})'
        raise BagError(msg) from exc
    n_clock = data.n_samples
    topics = [
        TopicInfo(
            name,
            msgtype,
            count,
            name == '/clock'
            or (
                msgtype.startswith(('std_msgs/msg/Float64', 'std_msgs/msg/UInt64'))
                and n_clock - 3 <= count <= n_clock + 1
            ),
        )
        for name, (msgtype, count) in sorted(counts.items())
    ]
    return BagInfo(
        path=str(path),
        storage=storage,
        version=version,
        files=[f.name for f in files],
        size_bytes=sum(f.stat().st_size for f in files),
        start_ns=start_ns,
        end_ns=end_ns,
        message_count=sum(t.count for t in topics),
        samples=n_clock,
        sample_time_s=data.sample_time_s,
        topics=topics,
        run_info=data.run_info,
        params=data.params,
        params_end=data.params_end,
    )


def _stamp(ns: int) -> str:
    import time  # noqa: PLC0415

    seconds = ns * 1e-9
    return time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(seconds)) + f'.{ns % 10**9:09d}'


def _size(n: int) -> str:
    value = float(n)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{value:.1f} {unit}' if unit != 'B' else f'{n} B'
        value /= 1024
    return f'{n} B'


def render(info: BagInfo) -> str:
    ts = info.sample_time_s
    run = info.run_info
    version = f'version {info.version}' if info.version is not None else 'no metadata.yaml'
    lines = [
        f'Bag:            {info.path}',
        f'Storage:        {info.storage} ({version}); {", ".join(info.files)}, '
        f'{_size(info.size_bytes)}',
        f'Duration:       {info.duration_s:.3f} s (log time)',
        f'Start:          {_stamp(info.start_ns)}',
        f'End:            {_stamp(info.end_ns)}',
        f'Messages:       {info.message_count}',
        f'Samples:        {info.samples} on /clock, Ts = {ts:g} s '
        f'({(info.samples - 1) * ts if math.isfinite(ts) else math.nan:g} s simulated)',
        f'Package:        {run.get("package", "?")} '
        f'{run.get("package_version", "(not recorded)")}',
        f'Source:         {run.get("source", "(not recorded)")}',
        f'Scenario:       {run.get("scenario_file", "(not recorded)")}',
        '',
        f'{"topic":<28} {"type":<36} {"count":>8}  aligned',
    ]
    for t in info.topics:
        aligned = 'per sample' if t.per_sample else 'stamp'
        lines.append(f'{t.name:<28} {t.msgtype:<36} {t.count:>8}  {aligned}')
    lines.append('')
    if info.params:
        lines.append('Parameters at the start (/gpc/param_snapshot):')
        for node in sorted(info.params):
            text = yaml.safe_dump(params_document(node, info.params[node]), sort_keys=False)
            lines += ['  ' + line for line in text.rstrip().splitlines()]
    else:
        lines.append('Parameters: (no snapshot in the bag)')
    changed = [
        (node, name, info.params.get(node, {}).get(name), value)
        for node, values in sorted(info.params_end.items())
        for name, value in sorted(values.items())
        if not same_parameter_value(info.params.get(node, {}).get(name), value)
    ]
    if info.params_end:
        lines.append(f'Parameters changed by the end (/gpc/param_snapshot_end): {len(changed)}')
        lines += [f'  {n} {p}: {a} -> {b}' for n, p, a, b in changed]
    return '\n'.join(lines)


def register(subparsers: Any) -> None:
    parser = add_command(subparsers, 'info', HELP, __doc__)
    add_bag_argument(parser)
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    info = bag_info(args.bag)
    text = json_text(info.as_dict()) if args.json else render(info)
    sys.stdout.write(text + '\n')
    return 0

"""``gpc-ros bag recover BAG``: make a bag readable whose recorder was killed.

A recorder stopped by SIGKILL (or a power cut) leaves its bag directory without
metadata.yaml and its MCAP file without summary and footer: rosbags and ``ros2 bag`` refuse
it. ``recover`` reads the file front to back with the ``mcap`` library's non-seeking
:class:`mcap.stream_reader.StreamReader` (chunks are decoded whole, so a chunk is either
complete or dropped), keeps every schema, channel and message of the complete records and
stops at the truncated tail, then writes them into a new, valid bag: rosbag2 metadata
version 9, MCAP storage, the same topics, types, message definitions, log stamps and bytes.
The recorder closes an MCAP chunk every ``flush_period_s`` (1 s by default), so what is lost
is at most the messages of the last period. A bag that is complete is copied the same way.

Works on any MCAP bag (not only gpc_ros runs). The run info (``/gpc/run_info``), when
present, goes into the new metadata.yaml's ``custom_data`` too.

Examples
--------
::

    gpc-ros bag recover bags/killed                 # writes bags/killed-recovered
    gpc-ros bag recover bags/killed --out bags/ok
"""

from __future__ import annotations

import argparse
import shutil
import struct
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from gpc_ros.bag.command import add_command
from gpc_ros.bag.io import RUN_INFO_TOPIC, BagError, custom_data

HELP = 'rewrite a bag left unfinished (recorder killed) into a readable bag'
MCAP_MAGIC = b'\x89MCAP0\r\n'


@dataclass
class Recovery:
    """What was recovered."""

    source: list[Path]
    out: Path
    counts: dict[str, int] = field(default_factory=dict)
    truncated: list[str] = field(default_factory=list)
    """One note per input file whose tail was unreadable (where and why)."""
    skipped_channels: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def mcap_files(path: Path) -> list[Path]:
    """The MCAP files of a bag directory (sorted) or the one file given."""
    if not path.exists():
        msg = f'bag {path} does not exist'
        raise BagError(msg)
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    if not files:
        msg = f'bag {path}: no .mcap file in the directory'
        raise BagError(msg)
    for f in files:
        with f.open('rb') as stream:
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                msg = f'bag {f}: not an MCAP file (no MCAP magic at the start)'
                raise BagError(msg)
    return files


def _records(path: Path, notes: list[str]) -> Iterator[Any]:
    """Schema, Channel and Message records up to the first unreadable one."""
    with path.open('rb') as stream:
        reader = StreamReader(stream, skip_magic=False, emit_chunks=False, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Schema | Channel | Message):
                    yield record
        except (McapError, EOFError, struct.error, ValueError, OSError) as exc:
            where = stream.tell()
            notes.append(
                f'{path.name}: stopped at byte {where} of {path.stat().st_size} '
                f'({type(exc).__name__}: {exc or "truncated"})'
            )


def _rihs01(schema: Schema) -> str:
    """The type hash of a schema's own definition (not the Jazzy one: the bag's may differ)."""
    store = get_typestore(Stores.EMPTY)
    text = schema.data.decode('utf-8')
    if schema.encoding == 'ros2idl':
        sep = '=' * 80 + '\n'
        types: dict[str, Any] = {}
        blocks = text.split(sep)[1:] if text.startswith(f'{sep}IDL: ') else [f'x\n{text}']
        for block in blocks:
            types.update(get_types_from_idl(block.split('\n', 1)[1]))
        store.register(types)
    else:
        store.register(get_types_from_msg(text, schema.name))
    return str(store.hash_rihs01(schema.name))


def default_out(path: Path) -> Path:
    base = path if path.is_dir() else path.with_suffix('')
    return base.with_name(base.name + '-recovered')


def recover(path: Path, out: Path | None = None) -> Recovery:
    """Rewrite every complete record of the bag at ``path`` into a new bag ``out``.

    Raises
    ------
    BagError
        ``path`` is missing or not MCAP, or ``out`` exists.
    """
    files = mcap_files(path)
    target = out if out is not None else default_out(path)
    if target.exists():
        msg = f'--out: {target} exists already; not overwriting (choose a new directory)'
        raise BagError(msg)
    result = Recovery(files, target)
    # Written inside a private folder beside the target, moved into place when complete.
    target.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f'.{target.name}.', dir=target.parent))
    partial = work / target.name
    writer = Writer(partial, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connections: dict[tuple[str, str], Any] = {}
    run_info: dict[str, Any] = {}
    try:
        for f in files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, Any] = {}
            for record in _records(f, result.truncated):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = _connection(writer, record, schemas, connections, result)
                elif isinstance(record, Message):
                    connection = channels.get(record.channel_id)
                    if connection is None:
                        continue
                    writer.write(connection, record.log_time, record.data)
                    result.counts[connection.topic] = result.counts.get(connection.topic, 0) + 1
                    if connection.topic == RUN_INFO_TOPIC and not run_info:
                        run_info = _run_info(record.data)
        if not connections:
            why = '; '.join(result.truncated) or 'no channel in the file'
            msg = f'bag {path}: nothing to recover: no complete channel record ({why})'
            raise BagError(msg)
        for key, value in custom_data(run_info).items():
            writer.set_custom_data(key, value)
        writer.set_custom_data('gpc_ros.recovered_from', str(path))
        writer.close()
        partial.rename(target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return result


def _connection(
    writer: Writer,
    channel: Channel,
    schemas: dict[int, Schema],
    connections: dict[tuple[str, str], Any],
    result: Recovery,
) -> Any:
    schema = schemas.get(channel.schema_id)
    if schema is None:
        result.skipped_channels.append(f'{channel.topic}: schema {channel.schema_id} missing')
        return None
    key = (channel.topic, schema.name)
    if key in connections:  # the same topic in a later file of a split bag
        return connections[key]
    try:
        rihs01 = _rihs01(schema)
    except Exception as exc:  # rosbags' parser errors for definitions it cannot read
        result.skipped_channels.append(f'{channel.topic} ({schema.name}): {exc}')
        return None
    connection = writer.add_connection(
        channel.topic,
        schema.name,
        msgdef=schema.data.decode('utf-8'),
        rihs01=rihs01,
        serialization_format=channel.message_encoding or 'cdr',
    )
    connections[key] = connection
    return connection


def _run_info(data: bytes) -> dict[str, Any]:
    """The YAML of a CDR std_msgs/String ``/gpc/run_info`` message ({} if unreadable)."""
    try:
        msg: Any = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, 'std_msgs/msg/String')
        document = yaml.safe_load(msg.data)
    except Exception:  # a foreign message on that topic: no run info
        return {}
    return dict(document) if isinstance(document, dict) else {}


def register(subparsers: Any) -> None:
    parser = add_command(subparsers, 'recover', HELP, __doc__)
    parser.add_argument('bag', type=Path, help='bag directory or .mcap file left unfinished')
    parser.add_argument(
        '--out', type=Path, metavar='DIR', help='the new bag (default: BAG-recovered)'
    )
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    result = recover(args.bag, args.out)
    for note in result.truncated:
        print(f'recover: {note}', file=sys.stderr)
    for note in result.skipped_channels:
        print(f'recover: skipped {note}', file=sys.stderr)
    print(f'recovered {result.total} messages on {len(result.counts)} topics into {result.out}')
    for topic, count in sorted(result.counts.items()):
        print(f'  {topic:<32} {count:>8}')
    return 0

"""A fast reader of finished rosbag2 MCAP files into per-topic arrays (used by :func:`read_bag`).

rosbags' ``AnyReader`` yields and deserialises one message at a time (a few microseconds
each: seconds for a million messages). This reader holds the file in memory, walks its
top-level records (schemas, channels, chunks), takes every message's place from the Message
Index records the writer puts after each chunk (numpy arrays: offset, length, log time; a
chunk without them is walked record by record), and decodes each wanted topic in bulk:

- ``std_msgs/Float64``, ``std_msgs/UInt64``, ``rosgraph_msgs/Clock``: a numpy gather of the
  fixed-size CDR payloads (``[4-byte encapsulation][value]``);
- ``std_msgs/Float64MultiArray``: when every message has the first one's bytes before the
  data array (the same layout: the nodes' case), gathered the same way; else parsed one by
  one and NaN-padded to the widest;
- ``std_msgs/String``: the CDR string, one by one;
- anything else: ``typestore.deserialize_cdr`` (rosbags), one by one.

Messages are kept in file order (the recorder writes them as received), which for a
per-sample topic is the order of the samples. Only finished files are read (the MCAP footer
magic at the end): an unfinished one is left to ``gpc-ros bag recover``. A file this reader
does not handle (compressed chunks, a schema it cannot parse, split files) raises
:class:`Unsupported` and the caller falls back to rosbags.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

MAGIC = b'\x89MCAP0\r\n'
_CDR_LE = b'\x00\x01\x00\x00'
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = 2, 3, 4, 5, 6, 7
FLOAT64 = 'std_msgs/msg/Float64'
UINT64 = 'std_msgs/msg/UInt64'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
STRING = 'std_msgs/msg/String'


class Unsupported(Exception):  # noqa: N818  (a fall-back signal, not an error)
    """This file needs the general reader (rosbags)."""


class UnfinishedError(ValueError):
    """The MCAP file has no footer (its writer was killed): see ``gpc-ros bag recover``."""


@dataclass
class TopicData:
    """One topic's messages in file order, decoded."""

    msgtype: str
    stamps_ns: npt.NDArray[np.int64]
    values: Any
    """float array (Float64, UInt64, Clock), 2-D float array (Float64MultiArray), list of str
    (String) or list of messages."""
    parts: tuple[tuple[str, int], ...] = ()


@dataclass
class _Channel:
    topic: str
    msgtype: str
    schema: tuple[str, str, bytes]
    # per chunk (or top-level run): message data offsets into the file, lengths, log times
    offsets: list[npt.NDArray[np.int64]] = field(default_factory=list)
    lengths: list[npt.NDArray[np.int64]] = field(default_factory=list)
    stamps: list[npt.NDArray[np.int64]] = field(default_factory=list)

    def finish(self) -> tuple[npt.NDArray[np.int64], ...]:
        """``(offsets, lengths, stamps)`` in file order."""
        if not self.offsets:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, empty
        offsets, lengths, stamps = (
            np.concatenate(x) for x in (self.offsets, self.lengths, self.stamps)
        )
        order = np.argsort(offsets, kind='stable')
        return offsets[order], lengths[order], stamps[order]


def _string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (size,) = struct.unpack_from('<I', buf, pos)
    return bytes(buf[pos + 4 : pos + 4 + size]).decode('utf-8'), pos + 4 + size


@dataclass
class _Chunk:
    start: int
    end: int
    indexes: list[tuple[int, int, int]] = field(default_factory=list)
    """Message Index records after the chunk: ``(channel id, entries start, entries bytes)``."""


def _records(  # noqa: PLR0917  (a private helper of read_mcap)
    buf: bytes,
    start: int,
    end: int,
    schemas: dict[int, tuple[str, str, bytes]],
    channels: dict[int, _Channel],
    chunks: list[_Chunk] | None,
) -> dict[int, tuple[list[int], list[int], list[int]]]:
    """Walk the records of ``buf[start:end]``: schemas and channels are registered, chunks
    (top level, ``chunks`` given) collected with their message indexes, and the messages
    found returned per channel as ``(data offsets, lengths, log times)``."""
    unpack = struct.unpack_from
    found: dict[int, tuple[list[int], list[int], list[int]]] = {}
    pos = start
    while pos < end:
        op = buf[pos]
        (length,) = unpack('<Q', buf, pos + 1)
        body = pos + 9
        pos = body + length
        if op == _OP_MESSAGE:
            channel_id, _, log_time = unpack('<HIQ', buf, body)
            lists = found.get(channel_id)
            if lists is None:
                lists = found[channel_id] = ([], [], [])
            lists[0].append(body + 22)
            lists[1].append(length - 22)
            lists[2].append(log_time)
        elif op == _OP_CHUNK and chunks is not None:
            compression, p = _string(buf, body + 28)
            if compression:  # (the recorder writes uncompressed chunks)
                raise Unsupported
            (size,) = unpack('<Q', buf, p)
            chunks.append(_Chunk(p + 8, p + 8 + size))
        elif op == _OP_MESSAGE_INDEX and chunks:
            channel_id, size = unpack('<HI', buf, body)
            chunks[-1].indexes.append((channel_id, body + 6, size))
        elif op == _OP_SCHEMA:
            (schema_id,) = unpack('<H', buf, body)
            name, p = _string(buf, body + 2)
            encoding, p = _string(buf, p)
            (size,) = unpack('<I', buf, p)
            schemas.setdefault(schema_id, (name, encoding, bytes(buf[p + 4 : p + 4 + size])))
        elif op == _OP_CHANNEL:
            channel_id, schema_id = unpack('<HH', buf, body)
            topic, p = _string(buf, body + 4)
            if schema_id not in schemas:
                raise Unsupported
            if channel_id not in channels:
                channels[channel_id] = _Channel(topic, schemas[schema_id][0], schemas[schema_id])
        elif op == _OP_FOOTER:
            break
    return found


def _add(channel: _Channel, offsets: Any, lengths: Any, stamps: Any) -> None:
    channel.offsets.append(np.asarray(offsets, dtype=np.int64))
    channel.lengths.append(np.asarray(lengths, dtype=np.int64))
    channel.stamps.append(np.asarray(stamps, dtype=np.int64))


def _index(
    buffer: npt.NDArray[np.uint8],
    blob: bytes,
    schemas: dict[int, tuple[str, str, bytes]],
    channels: dict[int, _Channel],
    wanted: Collection[str] | None,
) -> None:
    """Every message's place: from the chunks' Message Index records (bulk), or by walking a
    chunk without them."""
    chunks: list[_Chunk] = []
    top = _records(blob, len(MAGIC), len(blob) - len(MAGIC), schemas, channels, chunks)
    for channel_id, (offsets, lengths, stamps) in top.items():
        if channel_id not in channels:
            raise Unsupported
        _add(channels[channel_id], offsets, lengths, stamps)
    for chunk in chunks:
        if not chunk.indexes or any(cid not in channels for cid, _, _ in chunk.indexes):
            inner = _records(blob, chunk.start, chunk.end, schemas, channels, None)
            for channel_id, (offsets, lengths, stamps) in inner.items():
                if channel_id not in channels:
                    raise Unsupported
                _add(channels[channel_id], offsets, lengths, stamps)
            continue
        for channel_id, at, size in chunk.indexes:
            if wanted is not None and channels[channel_id].topic not in wanted:
                continue
            entries = np.frombuffer(blob, dtype='<u8', count=size // 8, offset=at).reshape(-1, 2)
            starts = chunk.start + entries[:, 1].astype(np.int64)  # Message records
            if starts.size and (starts.max() + 31 > chunk.end or np.any(buffer[starts] != 5)):
                raise Unsupported
            sizes = _gather(buffer, starts + 1, 8).view('<u8')[:, 0].astype(np.int64)
            head = _gather(buffer, starts + 9, 2).view('<u2')[:, 0]
            if np.any(head != channel_id):
                raise Unsupported
            times = _gather(buffer, starts + 15, 8).view('<u8')[:, 0].astype(np.int64)
            _add(channels[channel_id], starts + 31, sizes - 22, times)


def _gather(buffer: npt.NDArray[np.uint8], offsets: npt.NDArray[np.int64], width: int) -> Any:
    """``(n, width)`` bytes starting at each offset."""
    return buffer[offsets[:, None] + np.arange(width)]


def _fixed(
    buffer: npt.NDArray[np.uint8],
    offsets: npt.NDArray[np.int64],
    lengths: npt.NDArray[np.int64],
    size: int,
    dtype: str,
) -> npt.NDArray[Any] | None:
    """The values after the CDR header of fixed-size messages; None if any message differs."""
    if lengths.size == 0:  # a channel without messages (a recovered bag): no rows, all columns
        return np.zeros((0, (size - 4) // np.dtype(dtype).itemsize), dtype=dtype)
    if np.any(lengths != size):
        return None
    head = _gather(buffer, offsets, 4)
    if np.any(head != np.frombuffer(_CDR_LE, dtype=np.uint8)):
        return None
    body = np.ascontiguousarray(_gather(buffer, offsets + 4, size - 4))
    return body.view(dtype).reshape(lengths.size, -1)


def _cdr_multi_array(raw: bytes) -> tuple[tuple[tuple[str, int], ...], int, int]:
    """``(parts, data offset, n data)`` of a Float64MultiArray CDR message (little endian)."""
    if raw[:4] != _CDR_LE:
        raise Unsupported
    unpack = struct.unpack_from
    pos = 4

    def align(p: int, n: int) -> int:
        return 4 + (-(-(p - 4) // n) * n)

    (n_dims,) = unpack('<I', raw, pos)
    pos += 4
    parts = []
    for _ in range(n_dims):
        (size,) = unpack('<I', raw, pos)
        label = raw[pos + 4 : pos + 4 + size].rstrip(b'\x00').decode('utf-8')
        pos = align(pos + 4 + size, 4)
        dim_size, _ = unpack('<II', raw, pos)
        pos += 8
        parts.append((label, int(dim_size)))
    pos += 4  # data_offset (uint32)
    (n_data,) = unpack('<I', raw, pos)
    pos = align(pos + 4, 8)
    return tuple(parts), pos, int(n_data)


def _multi_array(
    buffer: npt.NDArray[np.uint8],
    blob: bytes,
    offsets: npt.NDArray[np.int64],
    lengths: npt.NDArray[np.int64],
) -> tuple[Any, tuple[tuple[str, int], ...]]:
    n = int(offsets.size)
    if n == 0:
        return np.zeros((0, 0)), ()
    first = blob[offsets[0] : offsets[0] + lengths[0]]
    parts, data_at, n_data = _cdr_multi_array(first)
    same = lengths == data_at + 8 * n_data
    if np.all(same):
        prefix = np.frombuffer(first[:data_at], dtype=np.uint8)
        same &= np.all(_gather(buffer, offsets, data_at) == prefix, axis=1)
    if np.all(same):
        data = np.ascontiguousarray(_gather(buffer, offsets + data_at, 8 * n_data))
        return data.view('<f8').reshape(n, n_data).astype(float), parts
    # different layouts or lengths: one message at a time, NaN-padded to the widest
    rows: list[npt.NDArray[np.float64]] = []
    for o, size in zip(offsets.tolist(), lengths.tolist(), strict=True):
        raw = blob[o : o + size]
        _, at, count = _cdr_multi_array(raw)
        rows.append(np.frombuffer(raw, dtype='<f8', count=count, offset=at).astype(float))
    width = max(row.size for row in rows)
    out = np.full((n, width), np.nan)
    for i, row in enumerate(rows):
        out[i, : row.size] = row
    return out, parts


def _cdr_string(raw: bytes) -> str:
    if raw[:4] != _CDR_LE:
        raise Unsupported
    (size,) = struct.unpack_from('<I', raw, 4)
    return raw[8 : 8 + size].rstrip(b'\x00').decode('utf-8')


def _typestore_for(channel: _Channel, typestore: Any) -> Any:
    if channel.msgtype in typestore.fielddefs:
        return typestore
    from rosbags.typesys import get_types_from_msg  # noqa: PLC0415

    name, encoding, data = channel.schema
    if encoding != 'ros2msg':
        raise Unsupported
    typestore.register(get_types_from_msg(data.decode('utf-8'), name))
    return typestore


def read_mcap(
    paths: Sequence[Path], wanted: Collection[str] | None, typestore: Any
) -> tuple[dict[str, str], dict[str, TopicData]]:
    """``(every topic -> type, wanted topic -> data)`` of finished MCAP files (in order).

    Raises
    ------
    UnfinishedError
        A file has no footer magic at its end.
    Unsupported
        The file needs the general reader.
    """
    available: dict[str, str] = {}
    per_file: list[dict[str, TopicData]] = []
    for path in paths:
        blob = path.read_bytes()
        if not blob.startswith(MAGIC):
            raise Unsupported
        if not blob.endswith(MAGIC):
            msg = f'{path}: unfinished MCAP file (no footer)'
            raise UnfinishedError(msg)
        schemas: dict[int, tuple[str, str, bytes]] = {}
        channels: dict[int, _Channel] = {}
        buffer = np.frombuffer(blob, dtype=np.uint8)
        try:
            _index(buffer, blob, schemas, channels, wanted)
        except (struct.error, IndexError, ValueError, UnicodeDecodeError) as exc:
            raise Unsupported from exc
        decoded: dict[str, TopicData] = {}
        for channel in channels.values():
            available.setdefault(channel.topic, channel.msgtype)
            if wanted is not None and channel.topic not in wanted:
                continue
            decoded[channel.topic] = _decode(buffer, blob, channel, typestore)
        per_file.append(decoded)
    return available, _merge(per_file)


def _decode(
    buffer: npt.NDArray[np.uint8], blob: bytes, channel: _Channel, typestore: Any
) -> TopicData:
    offsets, lengths, stamps = channel.finish()
    kind = channel.msgtype
    values: Any = None
    parts: tuple[tuple[str, int], ...] = ()
    if kind == FLOAT64:
        fixed = _fixed(buffer, offsets, lengths, 12, '<f8')
        values = None if fixed is None else fixed[:, 0].astype(float)
    elif kind == UINT64:
        fixed = _fixed(buffer, offsets, lengths, 12, '<u8')
        values = None if fixed is None else fixed[:, 0].astype(float)
    elif kind == CLOCK_TYPE:
        fixed = _fixed(buffer, offsets, lengths, 12, '<u4')
        if fixed is not None:
            sec = fixed[:, 0].view('<i4').astype(float)
            values = sec + fixed[:, 1].astype(float) * 1e-9
    elif kind == MULTI_ARRAY:
        values, parts = _multi_array(buffer, blob, offsets, lengths)
    raws = (blob[o : o + n] for o, n in zip(offsets.tolist(), lengths.tolist(), strict=True))
    if kind == STRING:
        values = [_cdr_string(raw) for raw in raws]
    if values is None:
        store = _typestore_for(channel, typestore)
        values = _plain_values(kind, [store.deserialize_cdr(raw, kind) for raw in raws])
    return TopicData(kind, stamps, values, parts)


def _plain_values(kind: str, msgs: list[Any]) -> Any:
    """The general path's values in the form the fast paths give."""
    if kind in (FLOAT64, UINT64):
        return np.asarray([float(m.data) for m in msgs], dtype=float)
    if kind == CLOCK_TYPE:
        return np.asarray([m.clock.sec + m.clock.nanosec * 1e-9 for m in msgs], dtype=float)
    return msgs


def _merge(per_file: list[dict[str, TopicData]]) -> dict[str, TopicData]:
    if len(per_file) == 1:
        return per_file[0]
    out: dict[str, TopicData] = {}
    for decoded in per_file:
        for topic, data in decoded.items():
            if topic not in out:
                out[topic] = data
                continue
            old = out[topic]
            if isinstance(old.values, np.ndarray):
                raise Unsupported  # (split bags: let rosbags merge them)
            out[topic] = TopicData(
                old.msgtype,
                np.concatenate([old.stamps_ns, data.stamps_ns]),
                [*old.values, *data.values],
                old.parts,
            )
    return out

"""MCAP writing with a bulk path: the bytes of ``mcap.writer.Writer``, many messages per call.

:class:`McapWriter` writes what mcap's own ``Writer`` writes with the options
:class:`~tplat_sensing.bag.writer.BagWriter` uses (chunked, zstd, CRCs, chunk, message and
metadata indexes, schemas, channels and statistics repeated in the summary, summary offsets),
byte for byte: ``tests/test_mcap_write.py`` checks it on mixed sequences of schemas, channels,
messages, metadata and flushes. Its :meth:`McapWriter.add_messages` takes a whole batch: the
message records of a chunk are assembled by one compiled loop, and a chunk closes after the same
message as it would one message at a time (the first whose record takes the chunk past
``chunk_size``). One message through mcap's writer costs about 10 us of Python; a batch costs
a copy of its bytes.
"""

from __future__ import annotations

import struct
import zlib
from typing import IO

import numpy as np
import zstandard
from numpy.typing import NDArray

from tplat_sensing.jit import njit

__all__ = ["McapWriter", "MCAP_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_STATISTICS, _OP_METADATA = 0x07, 0x08, 0x0B, 0x0C
_OP_METADATA_INDEX, _OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0D, 0x0E, 0x0F
_MESSAGE_RECORD = 9 + 22  # opcode, length, channel_id u16, sequence u32, log_time u64, publish_time u64

I64 = NDArray[np.int64]
U8 = NDArray[np.uint8]


def _str(s: str) -> bytes:
    raw = s.encode()
    return struct.pack("<I", len(raw)) + raw


def _map(items: dict[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in items.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


@njit(cache=True, nogil=True)
def _message_records(channel: NDArray[np.uint16], sequence: NDArray[np.uint32], log_time: I64, publish_time: I64,
                     data: U8, offset: I64, length: I64, out: U8, record_offset: I64) -> None:  # fmt: skip  # pragma: no cover - compiled
    """Message records (opcode 0x05) of each message, back to back into ``out``; their starts into ``record_offset``."""
    pos = 0
    for i in range(channel.shape[0]):
        record_offset[i] = pos
        out[pos] = 0x05
        body = np.int64(22) + length[i]
        for b in range(8):
            out[pos + 1 + b] = (body >> (8 * b)) & 0xFF
        c = np.int64(channel[i])
        out[pos + 9] = c & 0xFF
        out[pos + 10] = (c >> 8) & 0xFF
        s = np.int64(sequence[i])
        for b in range(4):
            out[pos + 11 + b] = (s >> (8 * b)) & 0xFF
        lt = log_time[i]
        pt = publish_time[i]
        for b in range(8):
            out[pos + 15 + b] = (lt >> (8 * b)) & 0xFF
            out[pos + 23 + b] = (pt >> (8 * b)) & 0xFF
        src = offset[i]
        dst = pos + 31
        for b in range(length[i]):
            out[dst + b] = data[src + b]
        pos += 9 + body


class McapWriter:
    """A chunked, zstd-compressed, indexed MCAP writer (see the module docstring) on an open binary stream."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._pos = 0  # bytes written to the stream
        self._schemas: list[bytes] = []  # their records, for the summary
        self._channels: list[bytes] = []
        self._chunk = bytearray()  # the records of the chunk in progress
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._indexes: dict[int, list[np.ndarray]] = {}  # channel -> (k, 2) [log_time, offset] blocks
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}  # messages per channel, in the order of their first message
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._metadata_count = 0
        self._chunk_count = 0

    def _write(self, data: bytes | bytearray | memoryview) -> None:
        self._stream.write(data)
        self._pos += len(data)

    # -- the API of mcap.writer.Writer ----------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self._write(MCAP_MAGIC)
        self._write(_record(_OP_HEADER, _str(profile) + _str(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        rec = _record(
            _OP_SCHEMA, struct.pack("<H", sid) + _str(name) + _str(encoding) + struct.pack("<I", len(data)) + data
        )
        self._schemas.append(rec)
        self._chunk += rec
        self._maybe_finalize()
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:  # fmt: skip
        cid = len(self._channels) + 1
        body = struct.pack("<HH", cid, schema_id) + _str(topic) + _str(message_encoding) + _map(metadata or {})
        rec = _record(_OP_CHANNEL, body)
        self._channels.append(rec)
        self._chunk += rec
        self._maybe_finalize()
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        self._note_times(log_time, log_time)
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._message_count += 1
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = log_time
        else:
            self._chunk_start = min(self._chunk_start, log_time)
            self._chunk_end = max(self._chunk_end, log_time)
        self._indexes.setdefault(channel_id, []).append(np.array([[log_time, len(self._chunk)]], np.int64))
        self._chunk_messages += 1
        self._chunk += _record(_OP_MESSAGE, struct.pack("<HIQQ", channel_id, sequence, log_time, publish_time) + data)
        self._maybe_finalize()

    def add_messages(self, channel_id: NDArray[np.integer], log_time: I64, publish_time: I64,
                     sequence: NDArray[np.integer], data: U8, offset: I64, length: I64) -> None:  # fmt: skip
        """Messages i = 0..n-1 in this order, as n calls of :meth:`add_message` would write them (same bytes).

        Message i is ``data[offset[i] : offset[i] + length[i]]`` on channel ``channel_id[i]``.
        """
        n = len(channel_id)
        if n == 0:
            return
        channel = np.ascontiguousarray(channel_id, np.uint16)
        seq = np.ascontiguousarray(sequence, np.uint32)
        log = np.ascontiguousarray(log_time, np.int64)
        pub = np.ascontiguousarray(publish_time, np.int64)
        off = np.ascontiguousarray(offset, np.int64)
        ln = np.ascontiguousarray(length, np.int64)
        size = _MESSAGE_RECORD + ln
        ends = np.cumsum(size)
        i = 0
        while i < n:
            # a chunk closes after the first message that takes it past chunk_size
            base = len(self._chunk) - (int(ends[i - 1]) if i else 0)
            over = np.flatnonzero(ends[i:] + base > self._chunk_size)
            j = n if not len(over) else i + int(over[0]) + 1
            self._append(
                channel[i:j],
                seq[i:j],
                log[i:j],
                pub[i:j],
                data,
                off[i:j],
                ln[i:j],
                int(ends[j - 1] - (ends[i - 1] if i else 0)),
            )
            if len(over):
                self._finalize()
            i = j

    def _append(self, channel, seq, log, pub, data, off, ln, nbytes: int) -> None:
        out = np.empty(nbytes, np.uint8)
        starts = np.empty(len(channel), np.int64)
        _message_records(channel, seq, log, pub, data, off, ln, out, starts)
        starts += len(self._chunk)
        lo, hi = int(log.min()), int(log.max())
        self._note_times(lo, hi)
        if self._chunk_messages == 0:
            self._chunk_start, self._chunk_end = lo, hi
        else:
            self._chunk_start, self._chunk_end = min(self._chunk_start, lo), max(self._chunk_end, hi)
        self._chunk_messages += len(channel)
        self._message_count += len(channel)
        # per channel, in the order of each channel's first message
        ids, first, counts = np.unique(channel, return_index=True, return_counts=True)
        for k in np.argsort(first, kind="stable"):
            cid = int(ids[k])
            sel = channel == cid
            self._counts[cid] = self._counts.get(cid, 0) + int(counts[k])
            self._indexes.setdefault(cid, []).append(np.column_stack([log[sel], starts[sel]]))
        self._chunk += out.tobytes()

    def _note_times(self, lo: int, hi: int) -> None:
        if self._message_count == 0:
            self._start_time, self._end_time = lo, hi
        else:
            self._start_time, self._end_time = min(self._start_time, lo), max(self._end_time, hi)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        rec = _record(_OP_METADATA, _str(name) + _map(data))
        self._metadata_count += 1
        self._metadata_indexes.append(_record(_OP_METADATA_INDEX, struct.pack("<QQ", self._pos, len(rec)) + _str(name)))
        self._write(rec)

    def flush(self) -> None:
        self._finalize()
        self._stream.flush()

    def finish(self) -> None:
        self._finalize()
        self._write(_record(_OP_DATA_END, struct.pack("<I", 0)))
        summary_start = self._pos
        summary = bytearray()
        offsets = bytearray()
        stats = struct.pack("<QHIIIIQQ", self._message_count, len(self._schemas), len(self._channels), 0,
                            self._metadata_count, self._chunk_count, self._start_time, self._end_time)  # fmt: skip
        stats += struct.pack("<I", 10 * len(self._counts)) + b"".join(
            struct.pack("<HQ", c, k) for c, k in self._counts.items()
        )
        groups = [(_OP_SCHEMA, self._schemas), (_OP_CHANNEL, self._channels), (_OP_STATISTICS, [_record(_OP_STATISTICS, stats)]),
                  (_OP_CHUNK_INDEX, self._chunk_indexes), (_OP_METADATA_INDEX, self._metadata_indexes)]  # fmt: skip
        for op, records in groups:
            start = len(summary)
            for rec in records:
                summary += rec
            offsets += _record(_OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, summary_start + start, len(summary) - start))
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", _OP_FOOTER, 20, summary_start, summary_offset_start), crc)
        self._write(summary)
        self._write(_record(_OP_FOOTER, struct.pack("<QQI", summary_start, summary_offset_start, crc)))
        self._write(MCAP_MAGIC)

    # -- chunks -----------------------------------------------------------------------------
    def _maybe_finalize(self) -> None:
        if len(self._chunk) > self._chunk_size:
            self._finalize()

    def _finalize(self) -> None:
        if self._chunk_messages == 0:
            return
        self._chunk_count += 1
        raw = bytes(self._chunk)
        packed = zstandard.compress(raw)
        body = struct.pack("<QQQI", self._chunk_start, self._chunk_end, len(raw), zlib.crc32(raw)) + _str("zstd")
        chunk = _record(_OP_CHUNK, body + struct.pack("<Q", len(packed)) + packed)
        chunk_offset = self._pos
        self._write(chunk)
        index_start = self._pos
        index_offsets = bytearray()
        indexes = bytearray()
        for cid, parts in self._indexes.items():
            entries = np.concatenate(parts).astype("<u8")
            index_offsets += struct.pack("<HQ", cid, index_start + len(indexes))
            indexes += _record(_OP_MESSAGE_INDEX, struct.pack("<HI", cid, 16 * len(entries)) + entries.tobytes())
        self._write(indexes)
        self._chunk_indexes.append(_record(_OP_CHUNK_INDEX, struct.pack("<QQQQ", self._chunk_start, self._chunk_end, chunk_offset, len(chunk))
                                           + struct.pack("<I", len(index_offsets)) + index_offsets
                                           + struct.pack("<Q", len(indexes)) + _str("zstd")
                                           + struct.pack("<QQ", len(packed), len(raw))))  # fmt: skip
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._indexes = {}

"""Bulk reading of rosbag2 MCAP bags: whole chunks at a time, fixed-layout CDR decoded with numpy.

:func:`chunk_batches` walks a bag's chunks (:class:`~tplat_sensing.bag.reader.BagReader` finds
the files and reports damage). Each chunk is decompressed once, a compiled walker finds its
records, and the messages of each wanted topic come out as one :class:`MessageBatch`: log
times and the payloads' offsets into the chunk buffer, with no Python object per message.

:func:`decode_many` decodes a batch of one type at once. The payloads of a batch share
a layout wherever their variable-length parts (frame_id, strings, sequences) have the
same lengths; the decoder splits the batch by those lengths and reads every field of
each group as a strided numpy view. It returns what :func:`tplat_sensing.bag.cdr.decode`
returns for each message (a test checks it field by field), and a mask of the payloads
that the per-message decoder would refuse, so that their error can be reported.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from io import BytesIO
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.bag.cdr import TYPES, CdrError
from tplat_sensing.jit import njit

__all__ = ["MessageBatch", "decode_many", "chunk_records", "split_messages"]

I64 = NDArray[np.int64]
U8 = NDArray[np.uint8]

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05
_MSG_HEADER = 22  # channel_id u16, sequence u32, log_time u64, publish_time u64


@njit(cache=True, nogil=True)
def _walk(buf: U8) -> tuple[NDArray[np.uint8], I64, I64, np.int64]:  # pragma: no cover - compiled
    """Opcode, body start and body length of each record of a chunk's records section; the end reached."""
    n = buf.shape[0]
    cap = n // 9 + 1
    ops = np.empty(cap, np.uint8)
    starts = np.empty(cap, np.int64)
    lens = np.empty(cap, np.int64)
    pos = 0
    k = 0
    while pos + 9 <= n:
        length = np.int64(0)
        for b in range(8):
            length |= np.int64(buf[pos + 1 + b]) << (8 * b)
        if length < 0 or pos + 9 + length > n:
            break
        ops[k] = buf[pos]
        starts[k] = pos + 9
        lens[k] = length
        k += 1
        pos += 9 + length
    return ops[:k], starts[:k], lens[:k], pos


@njit(cache=True, nogil=True)
def _messages(
    buf: U8, ops: NDArray[np.uint8], starts: I64, lens: I64
) -> tuple[I64, I64, I64, I64, I64]:  # pragma: no cover - compiled
    """Channel id, record start, record length, log time and publish time of each message record of a chunk.

    One pass over the records (opcode 0x05 with the 22-byte message header), little-endian fields read
    byte by byte with unsigned offsets (see :func:`_gather`); the times as int64 (a uint64 above 2^63 wraps,
    as numpy's cast of it does).
    """
    n = 0
    for k in range(ops.shape[0]):
        if ops[k] == _OP_MESSAGE and lens[k] >= _MSG_HEADER:
            n += 1
    chan, start, length = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    log_time, publish_time = np.empty(n, np.int64), np.empty(n, np.int64)
    j = 0
    for k in range(ops.shape[0]):
        if ops[k] == _OP_MESSAGE and lens[k] >= _MSG_HEADER:
            at = np.uint64(starts[k])
            chan[j] = np.int64(buf[at]) | (np.int64(buf[at + np.uint64(1)]) << 8)
            lt = np.int64(0)
            pt = np.int64(0)
            for b in range(8):
                lt |= np.int64(buf[at + np.uint64(6 + b)]) << (8 * b)
                pt |= np.int64(buf[at + np.uint64(14 + b)]) << (8 * b)
            start[j], length[j], log_time[j], publish_time[j] = starts[k], lens[k], lt, pt
            j += 1
    return chan, start, length, log_time, publish_time


def chunk_records(buf: U8) -> tuple[NDArray[np.uint8], I64, I64]:
    """The records of a decompressed chunk: opcode, body start, body length. Raises on a cut-off record."""
    ops, starts, lens, end = _walk(buf)
    if end != len(buf):
        raise CdrError(f"chunk records end at byte {int(end)} of {len(buf)}: a record is cut off")
    return ops, starts, lens


@dataclass
class MessageBatch:
    """Messages of one topic in one chunk: payload ``i`` is ``buf[start[i]:start[i] + length[i]]``."""

    topic: str
    msgtype: str
    buf: U8
    start: I64
    length: I64
    log_time_ns: I64
    publish_time_ns: I64

    def __len__(self) -> int:
        return len(self.start)

    def payload(self, i: int) -> bytes:
        return self.buf[self.start[i] : self.start[i] + self.length[i]].tobytes()


def split_messages(buf: U8, ops: NDArray[np.uint8], starts: I64, lens: I64, channels: dict[int, tuple[str, str]],
                   wanted: Callable[[str], bool] | None, counts: dict[str, int]) -> dict[str, MessageBatch]:  # fmt: skip
    """Group a chunk's message records by topic (the topics ``wanted`` accepts; all if None), in file order.

    ``counts`` gains the number of messages of every topic in the chunk, wanted or not.
    """
    chan, m_start, m_len, log_time, publish_time = _messages(buf, ops, starts, lens)
    if not len(chan):
        return {}
    out: dict[str, MessageBatch] = {}
    ids, n_of = np.unique(chan, return_counts=True)
    for cid, n in zip(ids, n_of, strict=True):
        if int(cid) not in channels:
            continue
        topic, msgtype = channels[int(cid)]
        counts[topic] = counts.get(topic, 0) + int(n)
        if wanted is not None and not wanted(topic):
            continue
        rows = slice(None) if len(ids) == 1 else np.flatnonzero(chan == cid)
        out[topic] = MessageBatch(topic, msgtype, buf, m_start[rows] + _MSG_HEADER, m_len[rows] - _MSG_HEADER,
                                  log_time[rows], publish_time[rows])  # fmt: skip
    return out


def decompress(compression: str, data: bytes, uncompressed_size: int, crc: int) -> U8:
    """A chunk's records as a uint8 array; raises ValueError on a CRC mismatch (as mcap's reader does)."""
    if compression == "zstd":
        import zstandard

        raw = zstandard.decompress(data, uncompressed_size)
    elif compression == "lz4":
        import lz4.frame

        raw = lz4.frame.decompress(data)
    elif compression == "":
        raw = data
    else:
        raise ValueError(f"unsupported chunk compression {compression!r}")
    if crc != 0 and zlib.crc32(raw) != crc:
        raise ValueError(f"chunk CRC mismatch (expected {crc}, calculated {zlib.crc32(raw)})")
    return np.frombuffer(raw, dtype=np.uint8)


_OP_CHUNK, _OP_METADATA, _OP_FOOTER = 0x06, 0x0C, 0x02
_KEEP = frozenset({_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_METADATA})


def file_records(fh: Any, keep: frozenset[int] = _KEEP) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of the top-level records of an MCAP file that a reader needs, in file order.

    Schemas, channels, metadata, chunks and unchunked messages; the indexes and the summary's
    statistics are skipped without being parsed (mcap's StreamReader parses each message index
    entry in Python, which costs more than the whole bulk decode). Raises ValueError at a record
    that the file cuts off or a bad magic.
    """
    magic = fh.read(8)
    if magic != b"\x89MCAP0\r\n":
        raise ValueError(f"bad magic {magic!r}")
    while True:
        head = fh.read(9)
        if not head:
            raise EOFError("the file ends without a footer (writer killed?)")
        if len(head) < 9:
            raise EOFError(f"a record header is cut off after {len(head)} of 9 bytes")
        op, length = head[0], int.from_bytes(head[1:], "little")
        if op == _OP_FOOTER:
            return
        if op in keep:
            body = fh.read(length)
            if len(body) < length:
                raise EOFError(f"record 0x{op:02x} is cut off ({len(body)} of {length} bytes)")
            yield op, body
        else:
            fh.seek(length, 1)


def parse_chunk(body: bytes) -> U8:
    """A Chunk record's body: its records section, decompressed and CRC-checked."""
    size, crc, clen = int.from_bytes(body[16:24], "little"), int.from_bytes(body[24:28], "little"), int.from_bytes(body[28:32], "little")  # fmt: skip
    compression = body[32 : 32 + clen].decode()
    at = 32 + clen
    dlen = int.from_bytes(body[at : at + 8], "little")
    data = body[at + 8 : at + 8 + dlen]
    if len(data) != dlen:
        raise ValueError(f"chunk data cut off ({len(data)} of {dlen} bytes)")
    return decompress(compression, data, size, crc)


def read_record(op: int, body: bytes) -> Any:
    """A Schema, Channel, Metadata or Message record (mcap's own parser: they are few)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Message, Metadata, Schema

    stream = ReadDataStream(BytesIO(body))
    if op == _OP_MESSAGE:
        return Message.read(stream, len(body))
    return {_OP_SCHEMA: Schema, _OP_CHANNEL: Channel, _OP_METADATA: Metadata}[op].read(stream)


# ---------------------------------------------------------------- decoding


_FIXED = {"u64": ("<u8", 8, 8), "u32": ("<u4", 4, 4), "i32": ("<i4", 4, 4), "f64": ("<f8", 8, 8), "bool": ("u1", 1, 1)}


def _parse_kind(kind: str) -> tuple[str, str, int, int]:
    """(form, dtype, count, align): form is header, string, seq, or fixed (count values, 1 for a scalar)."""
    if kind in ("header", "string"):
        return kind, "", 0, 4
    if kind in ("f32[]", "u32[]"):
        return "seq", "<f4" if kind == "f32[]" else "<u4", 0, 4
    if kind in _FIXED:
        dt, _, al = _FIXED[kind]
        return "scalar", dt, 1, al
    base, n = kind[:-1].split("[")
    dt, _, al = _FIXED[base]
    return "fixed", dt, int(n), al


@njit(cache=True, nogil=True)
def _gather(buf: U8, start: I64, width: int) -> U8:  # pragma: no cover - compiled
    """The payloads at ``start`` (all ``width`` bytes long) as the rows of one matrix.

    Unsigned indices: with signed ones numba checks each for a negative (wrap-around) index,
    which keeps LLVM from vectorising the copy (3x slower). The offsets come from the walker,
    inside ``buf``.
    """
    n = start.shape[0]
    out = np.empty(n * width, np.uint8)
    w = np.uint64(width)
    for i in range(n):
        at, to = np.uint64(start[i]), np.uint64(i) * w
        for j in range(w):
            out[to + j] = buf[at + j]
    return out.reshape((n, width))


class _Decoder:
    """Decodes payloads of one length: their bytes are the rows of ``rows_bytes`` (global indices ``index``)."""

    def __init__(self, fields: list, rows_bytes: U8, index: I64, bad: NDArray[np.bool_],
                 pieces: dict[str, list[tuple[I64, np.ndarray]]], frame_ids: bool) -> None:  # fmt: skip
        self.fields, self.P, self.index, self.bad, self.pieces = fields, rows_bytes, index, bad, pieces
        self.frame_ids = frame_ids
        self.size = rows_bytes.shape[1]

    def _view(self, loc: I64, pos: int, width: int, dt: str) -> np.ndarray:
        if len(loc) == self.P.shape[0]:  # every row (loc is sorted and unique): a strided view, no copy
            return self.P[:, pos : pos + width].view(dt)  # (unaligned where the layout is: numpy reads it so)
        return np.ascontiguousarray(self.P[loc, pos : pos + width]).view(dt)

    def _fits(self, loc: I64, need: int) -> bool:
        if self.size >= need:
            return True
        self.bad[self.index[loc]] = True
        return False

    def _put(self, key: str, loc: I64, values: np.ndarray) -> None:
        self.pieces.setdefault(key, []).append((self.index[loc], values))

    def run(self, loc: I64, pos: int, k: int) -> None:
        """Decode fields ``k``.. of the rows ``loc``, all of which have their field ``k`` at payload offset ``pos``."""
        while k < len(self.fields) and len(loc):
            name, form, dt, count, al = self.fields[k]
            pos += (-(pos - 4)) % al
            if form in ("header", "string", "seq"):
                head = 12 if form == "header" else 4
                if not self._fits(loc, pos + head):
                    return
                lens = self._view(loc, pos + head - 4, 4, "<u4")[:, 0].astype(np.int64)
                limit = {"header": 4096, "string": 64_000_000, "seq": 50_000_000}[form]
                plaus = (lens <= limit) & ((lens > 0) | (form == "seq"))
                if not plaus.all():
                    self.bad[self.index[loc[~plaus]]] = True
                    loc, lens = loc[plaus], lens[plaus]
                if form == "header" and len(loc):
                    sec = self._view(loc, pos, 4, "<i4")[:, 0].astype(np.int64)
                    nsec = self._view(loc, pos + 4, 4, "<u4")[:, 0].astype(np.int64)
                    self._put(f"{name}.stamp_ns", loc, sec * 1_000_000_000 + nsec)
                for n_item, at in _groups(lens):
                    grp = loc if at is None else loc[at]
                    width = int(n_item) * (4 if form == "seq" else 1)
                    if not self._fits(grp, pos + head + width):
                        continue
                    if form == "seq":
                        self._put(name, grp, self._view(grp, pos + head, width, dt).reshape(len(grp), int(n_item)))
                    elif form == "string" or self.frame_ids:
                        self._put(f"{name}.frame_id" if form == "header" else name, grp,
                                  self._strings(grp, pos + head, width))  # fmt: skip
                    self.run(grp, pos + head + width, k + 1)
                return
            width = np.dtype(dt).itemsize * count
            if not self._fits(loc, pos + width):
                return
            vals = self._view(loc, pos, width, dt)
            if form == "scalar":
                vals = vals[:, 0].astype(bool) if dt == "u1" else vals[:, 0]
            self._put(name, loc, vals)
            pos += width
            k += 1

    def _strings(self, loc: I64, pos: int, width: int) -> np.ndarray:
        """Strings of ``width`` bytes (with their NUL), decoded as cdr.decode does: each distinct one once."""
        if width == 1:
            return np.full(len(loc), "", object)
        raw = self.P[loc, pos : pos + width - 1]
        if (raw == raw[0]).all():  # the usual case: one frame id for the whole batch
            return np.full(len(loc), raw[0].tobytes().decode(errors="replace"), object)
        uniq, inv = np.unique(raw, axis=0, return_inverse=True)
        text = np.array([u.tobytes().decode(errors="replace") for u in uniq], object)
        return text[inv.reshape(-1)]


def _groups(values: I64) -> list[tuple[int, I64 | None]]:
    """(value, positions) per distinct value, ascending; positions None when all are equal (the usual case)."""
    if not len(values):
        return []
    if values.min() == values.max():
        return [(int(values[0]), None)]
    return [(int(v), np.flatnonzero(values == v)) for v in np.unique(values)]


def _assemble(n: int, pieces: dict[str, list[tuple[I64, np.ndarray]]]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for key, parts in pieces.items():
        if len(parts) == 1 and len(parts[0][0]) == n and parts[0][1].dtype.kind != "O":
            out[key] = parts[0][1]  # every row in one piece (rows are sorted and unique: 0..n-1)
            continue
        shapes = {v.shape[1:] for _, v in parts}
        dtypes = {v.dtype for _, v in parts}
        if len(shapes) == 1 and len(dtypes) == 1 and next(iter(dtypes)).kind != "O":
            arr = np.zeros((n, *next(iter(shapes))), next(iter(dtypes)))
        else:  # strings, or sequences of different lengths: one object per message
            arr = np.empty(n, object)
        for rows, v in parts:
            if arr.dtype.kind == "O" and v.ndim > 1:
                for r, row in zip(rows, v, strict=True):
                    arr[r] = row
            else:
                arr[rows] = v
        out[key] = arr
    return out


def decode_many(msgtype: str, buf: U8, start: I64, length: I64, *,
                frame_ids: bool = True) -> tuple[dict[str, np.ndarray], NDArray[np.bool_]]:  # fmt: skip
    """Decode the payloads ``buf[start[i]:start[i] + length[i]]`` of one type at once.

    Returns ``(fields, bad)``: per field an array with one row per payload (``header`` as
    ``header.stamp_ns`` and ``header.frame_id``), and the mask of the payloads that
    :func:`tplat_sensing.bag.cdr.decode` refuses (their rows hold zeros). Raises
    :class:`CdrError` for a type without a layout. ``frame_ids=False`` leaves out
    ``header.frame_id`` (its length is still checked).
    """
    if msgtype not in TYPES:
        raise CdrError(f"no CDR layout for {msgtype}")
    fields = [(name, *_parse_kind(kind)) for name, kind in TYPES[msgtype]]
    start, length = np.asarray(start, np.int64), np.asarray(length, np.int64)
    n = len(start)
    bad = np.zeros(n, bool)
    pieces: dict[str, list[tuple[I64, np.ndarray]]] = {}
    for size, at in _groups(length):
        index = np.arange(n) if at is None else at
        if size < 4:
            bad[index] = True
            continue
        rows_bytes = _gather(buf, start[index], int(size))
        good = (rows_bytes[:, 0] == 0) & (rows_bytes[:, 1] == 1)  # bytes 00 01: little-endian CDR
        bad[index[~good]] = True
        _Decoder(fields, rows_bytes, index, bad, pieces, frame_ids).run(np.flatnonzero(good), 4, 0)
    return _assemble(n, pieces), bad

"""What the estimators read from a rig bag, in SI arrays: amplifier blocks, ground truth, camera frames.

:func:`load_bag` reads a rosbag2 MCAP bag (:class:`~tplat_sensing.bag.reader.BagReader`) once
into a :class:`BagData`; replay, calibration and the benchmarks work on that.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.bag import bulk, cdr
from tplat_sensing.bag.cdr import CdrError
from tplat_sensing.bag.reader import BagError, BagReader

F64 = NDArray[np.float64]


@dataclass
class BagData:
    """The parts of a rig bag the estimators and their evaluation use (all SI, stamps in ns)."""

    sequence: NDArray[np.int64]
    block_stamp: NDArray[np.int64]
    samples_per_block: int
    voltage: F64  # (2, N) all samples, in block order
    current: F64  # (2, N)
    status: NDArray[np.uint32]  # (n_blocks, 2)
    truth_stamp: NDArray[np.int64]
    truth: dict[str, F64]
    camera_stamp: NDArray[np.int64]
    camera_pivot: F64  # (m, 2)
    camera_q: F64  # (m, 3)
    custom: dict[str, Any]
    read_seconds: float
    truncated: bool = False  # the bag is cut off or damaged; only what precedes the damage is here
    problem: str = ""  # what is wrong with it, if truncated

    def first_seconds(self, seconds: float) -> BagData:
        """The first ``seconds`` of blocks; camera frames up to the last kept block's stamp, ground truth to its end."""
        n_blocks = int(seconds * 10_000 / self.samples_per_block)
        n = n_blocks * self.samples_per_block
        t_end = self.block_stamp[0] + int(seconds * 1e9)
        keep_c, keep_t = self.camera_stamp <= self.block_stamp[n_blocks - 1], self.truth_stamp <= t_end
        return replace(self, sequence=self.sequence[:n_blocks], block_stamp=self.block_stamp[:n_blocks],
                       voltage=self.voltage[:, :n], current=self.current[:, :n], status=self.status[:n_blocks],
                       camera_stamp=self.camera_stamp[keep_c], camera_q=self.camera_q[keep_c[: len(self.camera_q)]],
                       camera_pivot=self.camera_pivot[keep_c[: len(self.camera_pivot)]],
                       truth_stamp=self.truth_stamp[keep_t], truth={k: v[keep_t] for k, v in self.truth.items()})  # fmt: skip

    @property
    def duration(self) -> float:
        n = self.voltage.shape[1]
        return n / 10_000.0 if n else 0.0


_BLOCKS, _TRUTH, _CAM_LENGTHS, _CAM_POSE = (
    "amplifier/samples",
    "ground_truth/state",
    "camera/dea_lengths",
    "camera/pose",
)
_TRUTH_FIELDS = ("q", "q_dot", "dea_length", "capacitance", "actuation_voltage")
FLUSH_BYTES = 64 << 20  # decompressed chunk bytes held for one decode at most


def _prefix(topic: str, ns: str | None) -> str | None:
    """The namespace prefix of a tplat topic ('/tplat/'), if ``topic`` is one the estimators read."""
    for suffix in (_BLOCKS, _TRUTH, _CAM_LENGTHS, _CAM_POSE):
        if topic.endswith("/" + suffix) or topic == suffix:
            pre = topic[: -len(suffix)]
            return pre if ns is None or pre == (f"/{ns.strip('/')}/" if ns.strip("/") else "/") else None
    return None


def _per_message(batch: bulk.MessageBatch, rows: NDArray[np.int64], first: int, why: str | None,
                 undecodable: list[str]) -> None:  # fmt: skip
    """Record why each of ``rows`` cannot be used (the per-message decoder's error where it has one)."""
    for r in rows[:20]:  # the count is exact; the first messages' reasons are enough
        try:
            cdr.decode(batch.msgtype, batch.payload(int(r)))
            reason = why or "undecodable"
        except CdrError as exc:
            reason = str(exc)
        undecodable.append(f"{batch.topic} message {first + int(r) + 1}: {reason}")
    undecodable.extend([f"{batch.topic} message {first + int(r) + 1}: {why or 'undecodable'}" for r in rows[20:]])


class _Parts:
    """Decoded messages of the estimators' topics, gathered until they are built into a :class:`BagData`."""

    def __init__(self) -> None:
        self.blocks: list[dict[str, np.ndarray]] = []
        self.truth: list[dict[str, np.ndarray]] = []
        self.cam_len: list[dict[str, np.ndarray]] = []
        self.cam_pose: list[dict[str, np.ndarray]] = []
        self.n_blocks = 0

    def take_unpaired_camera(self) -> _Parts:
        """Move the camera messages beyond the pairs (pivot distances i with pose i) into a new _Parts.

        The two camera topics of a frame may fall into different windows; their pairing by index
        (as in the whole bag) holds if a window keeps only whole pairs.
        """
        rest = _Parts()
        n_len, n_pose = (sum(len(p["header.stamp_ns"]) for p in lst) for lst in (self.cam_len, self.cam_pose))
        n = min(n_len, n_pose)
        for name, count in (("cam_len", n_len), ("cam_pose", n_pose)):
            lst = getattr(self, name)
            if count == n:
                continue
            merged = {k: np.concatenate([p[k] for p in lst]) for k in lst[0]}
            setattr(self, name, [{k: v[:n] for k, v in merged.items()}])
            setattr(rest, name, [{k: v[n:] for k, v in merged.items()}])
        return rest

    def build(self, n_per: int, custom: dict[str, Any], read_seconds: float, problems: list[str]) -> BagData:
        """One BagData; blocks in sequence order (stable: equal sequences keep their file order)."""
        cat = lambda parts, key, shape: np.concatenate([p[key] for p in parts]) if parts else np.zeros(shape)  # noqa: E731
        seq = cat(self.blocks, "sequence", (0,)).astype(np.int64)
        in_order = bool(np.all(seq[1:] >= seq[:-1]))  # the usual case: no block to move
        order = slice(None) if in_order else np.argsort(seq, kind="stable")

        def samples(key: str) -> F64:  # (n_blocks, 2, n_per) float32 -> (2, n_blocks * n_per) float64
            out = np.empty((2, len(seq), n_per))
            at = 0
            for p in self.blocks:  # one pass per piece: the strided float32 rows straight into float64
                blk = p[key].reshape(-1, 2, n_per)
                out[:, at : at + len(blk)] = blk.transpose(1, 0, 2)
                at += len(blk)
            return (out if in_order else out[:, order]).reshape(2, -1)

        orient = cat(self.cam_pose, "orientation", (0, 4))
        return BagData(
            sequence=seq[order], block_stamp=cat(self.blocks, "header.stamp_ns", (0,)).astype(np.int64)[order],
            samples_per_block=n_per, voltage=samples("voltage"), current=samples("current"),
            status=cat(self.blocks, "status", (0, 2)).astype(np.uint32)[order],
            truth_stamp=cat(self.truth, "header.stamp_ns", (0,)).astype(np.int64),
            truth={k: cat(self.truth, k, (0, 3 if k in ("q", "q_dot") else 2)).astype(float) for k in _TRUTH_FIELDS},
            camera_stamp=cat(self.cam_len, "header.stamp_ns", (0,)).astype(np.int64),
            camera_pivot=cat(self.cam_len, "pivot_distance", (0, 2)).astype(float).reshape(-1, 2),
            camera_q=np.column_stack([cat(self.cam_pose, "position", (0, 3))[:, :2],
                                      2 * np.arctan2(orient[:, 2], orient[:, 3])]).astype(float).reshape(-1, 3),
            custom=custom, read_seconds=read_seconds, truncated=bool(problems), problem="; ".join(problems),
        )  # fmt: skip


class _Decoding:
    """The estimators' topics of one bag, decoded batch by batch (the state shared by load_bag and iter_bag)."""

    def __init__(self, path: str | Path, ns: str | None, truth: bool) -> None:
        self.path, self.ns = path, ns
        self.reader = BagReader(path)
        self.pre = None if ns is None else (f"/{ns.strip('/')}/" if ns.strip("/") else "/")
        self.truth = truth
        self.seen: dict[str, int] = {}  # messages per topic decoded so far (for the index in an error)
        self.undecodable: list[str] = []
        self.n_per = 0
        self.parts = _Parts()
        self.flush_blocks = 5000  # amplifier blocks per decode (10 s at 20 samples per block)

    def _wanted(self, topic: str) -> bool:
        return _prefix(topic, self.ns) is not None and (self.truth or not topic.endswith(_TRUTH))

    def feed(self) -> Iterator[None]:
        """Decode the messages into :attr:`parts`; yields after each batch read (the caller may swap ``parts`` then).

        Batches wait until ``flush_blocks`` amplifier blocks have come (about a window; a chunk
        holds about 2 s), and the waiting batches of each topic are decoded as one: the decoder's
        cost per call is paid once per window, not once per chunk and topic.
        """
        pending: list[tuple[bulk.MessageBatch, int]] = []
        pending_blocks, pending_bytes, last_buf = 0, 0, None
        for batch in self.reader.batches(select=self._wanted):
            topic = batch.topic
            this_pre = _prefix(topic, self.ns)
            if self.pre is None and topic.endswith(_BLOCKS):
                self.pre = this_pre  # the first platform's namespace (a bag may hold several)
            first = self.seen.get(topic, 0)
            self.seen[topic] = first + len(batch)
            if self.pre is None or this_pre != self.pre:
                continue
            pending.append((batch, first))
            pending_blocks += len(batch) if topic.endswith(_BLOCKS) else 0
            if batch.buf is not last_buf:  # (a chunk's topics share its buffer)
                pending_bytes, last_buf = pending_bytes + len(batch.buf), batch.buf
            # a window's blocks, or at most FLUSH_BYTES of chunks (a bag with few blocks stays in bounded memory)
            if pending_blocks >= self.flush_blocks or pending_bytes >= FLUSH_BYTES:
                self._decode(pending)
                pending, pending_blocks, pending_bytes = [], 0, 0
            yield
        if pending:
            self._decode(pending)
            yield

    def _decode(self, pending: list[tuple[bulk.MessageBatch, int]]) -> None:
        """Decode waiting batches (file order), each topic's as one batch over their chunks end to end."""
        at: dict[int, int] = {}  # chunk buffer -> its offset in the joined buffer
        bufs: list[np.ndarray] = []
        for batch, _ in pending:
            if id(batch.buf) not in at:
                at[id(batch.buf)] = sum(len(b) for b in bufs)
                bufs.append(batch.buf)
        joined = bufs[0] if len(bufs) == 1 else np.concatenate(bufs)
        topics = dict.fromkeys(b.topic for b, _ in pending)  # in order of first appearance
        for topic in topics:
            mine = [b for b, _ in pending if b.topic == topic]
            first = next(f for b, f in pending if b.topic == topic)
            batch = bulk.MessageBatch(topic, mine[0].msgtype, joined,
                                      np.concatenate([b.start + at[id(b.buf)] for b in mine]),
                                      *(np.concatenate([getattr(b, key) for b in mine])
                                        for key in ("length", "log_time_ns", "publish_time_ns")))  # fmt: skip
            self._decode_batch(batch, first)

    def _decode_batch(self, batch: bulk.MessageBatch, first: int) -> None:
        """Decode one topic's batch (its first message is the topic's message ``first`` + 1) into :attr:`parts`."""
        parts = self.parts
        topic = batch.topic
        f, bad = bulk.decode_many(batch.msgtype, batch.buf, batch.start, batch.length, frame_ids=False)
        _per_message(batch, np.flatnonzero(bad), first, None, self.undecodable)
        if topic.endswith(_BLOCKS):
            spc = f.get("samples_per_channel", np.zeros(len(batch), np.uint32)).astype(np.int64)
            if not self.n_per and (~bad).any():
                self.n_per = int(spc[np.flatnonzero(~bad)[0]])
            n = self.n_per
            shape_ok = all(k in f and f[k].dtype.kind != "O" and f[k].ndim == 2 and f[k].shape[1] == (2 * n if k != "status" else 2)
                           for k in ("voltage", "current", "status"))  # fmt: skip
            use = ~bad & (spc == n) & shape_ok
            _per_message(batch, np.flatnonzero(~use & ~bad), first, f"not {n} samples per channel in 2 channels",
                         self.undecodable)  # fmt: skip
            if use.any():
                keep = slice(None) if use.all() else use  # (all used: views, no copy)
                parts.blocks.append(
                    {k: f[k][keep] for k in ("sequence", "header.stamp_ns", "voltage", "current", "status")}
                )
                parts.n_blocks += int(use.sum())
        else:
            kind = (
                parts.truth
                if topic.endswith(_TRUTH)
                else parts.cam_len
                if topic.endswith(_CAM_LENGTHS)
                else parts.cam_pose
            )
            kind.append({k: v[~bad] for k, v in f.items()} if bad.any() else f)

    def problems(self) -> list[str]:
        """What is wrong with the bag, once it has been read to its end."""
        reader = self.reader
        problems = [reader.problem] if reader.truncated else []
        if self.undecodable:
            problems.append(f"{len(self.undecodable)} undecodable message(s), first {self.undecodable[0]}")
        if not reader.truncated:  # a cut-off bag is reported as such; its metadata may be from the last flush
            problems += [p for p in [reader.check_counts(reader.counts)] if p]
        return problems

    def no_blocks(self, problems: list[str]) -> BagError:
        pre = self.pre or "/tplat/"
        return BagError(f"{self.path}: no {pre}amplifier/samples messages" + (f" ({problems[0]})" if problems else ""))

    def refuse(self, problems: list[str], seconds: float) -> BagError:
        return BagError(f"{self.path}: truncated or damaged ({'; '.join(problems)}); {seconds:.1f} s of samples "
                        "are readable before it. --allow-truncated uses them")  # fmt: skip


def load_bag(path: str | Path, ns: str | None = None, progress: Callable[[str, float], None] | None = None, *,
             allow_truncated: bool = False, truth: bool = True) -> BagData:  # fmt: skip
    """Read the amplifier blocks, ground truth and camera frames of a bag into memory.

    Bulk path (:mod:`tplat_sensing.bag.bulk`): whole chunks at a time, the fixed-layout messages
    decoded with numpy, and only the topics the estimators read (``truth=False`` skips the ground
    truth, which is most of a simulator bag's messages). :func:`iter_bag` reads the same in windows,
    in bounded memory. A bag that is cut off (a killed writer), damaged (a CRC or decoding error) or
    that disagrees with its metadata.yaml raises :class:`BagError`, unless ``allow_truncated``: then
    the data before the damage is returned with ``truncated`` set and ``problem`` saying what is
    wrong. ``progress(stage, fraction)`` is called now and then while reading.
    """
    t0 = time.perf_counter()
    dec = _Decoding(path, ns, truth)
    parts = dec.parts
    for _ in dec.feed():
        if progress is not None:
            progress("reading the bag", dec.reader.fraction_read)
    problems = dec.problems()
    if not parts.n_blocks:
        raise dec.no_blocks(problems)
    data = parts.build(dec.n_per, dec.reader.custom_data(), time.perf_counter() - t0, problems)
    if data.truncated and not allow_truncated:
        raise dec.refuse(problems, data.duration)
    return data


def iter_bag(path: str | Path, ns: str | None = None, *, window_s: float = 10.0, truth: bool = True,
             allow_truncated: bool = False, progress: Callable[[str, float], None] | None = None) -> Iterator[BagData]:  # fmt: skip
    """The bag of :func:`load_bag` in windows of about ``window_s`` seconds of amplifier blocks, in file order.

    Memory is bounded by the window, not by the bag. Each window's blocks are in sequence
    order; camera frames and ground truth come with the window in which the file holds them.
    ``custom`` is known before the first window (metadata.yaml, or the bag's metadata records).
    Damage is found when the read reaches it: a :class:`BagError` then (the windows before it
    have been yielded), unless ``allow_truncated``: the last window has ``truncated`` set.
    """
    dec = _Decoding(path, ns, truth)
    custom = dec.reader.peek_custom_data()
    min_blocks = max(1, int(window_s * 10_000 / 20))  # blocks of 20 samples until the first block says otherwise
    dec.flush_blocks = min_blocks  # a decode per window
    t_read, any_blocks, done_blocks = 0.0, False, 0
    t0 = time.perf_counter()
    for _ in dec.feed():
        if progress is not None:
            progress("reading the bag", dec.reader.fraction_read)
        if dec.n_per:
            min_blocks = max(1, int(window_s * 10_000 / dec.n_per))
        dec.flush_blocks = min_blocks
        if dec.parts.n_blocks >= min_blocks:
            t_read += time.perf_counter() - t0
            rest = dec.parts.take_unpaired_camera()
            window = dec.parts.build(dec.n_per, custom, t_read, [])
            any_blocks, done_blocks = True, done_blocks + dec.parts.n_blocks
            dec.parts = rest
            yield window
            t0 = time.perf_counter()
    parts = dec.parts
    problems = dec.problems()
    if not parts.n_blocks and not any_blocks:
        raise dec.no_blocks(problems)
    if problems and not allow_truncated:
        raise dec.refuse(problems, (done_blocks + parts.n_blocks) * (dec.n_per or 20) / 10_000)
    if parts.n_blocks or parts.cam_len or parts.cam_pose or parts.truth or problems:
        yield parts.build(dec.n_per or 20, custom, t_read + time.perf_counter() - t0, problems)

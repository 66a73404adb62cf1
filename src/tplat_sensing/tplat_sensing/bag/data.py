"""What the estimators read from a rig bag, in SI arrays: amplifier blocks, ground truth, camera frames.

:func:`load_bag` reads a rosbag2 MCAP bag (:class:`~tplat_sensing.bag.reader.BagReader`) once
into a :class:`BagData`; replay, calibration and the benchmarks work on that.
"""

from __future__ import annotations

import time
from collections.abc import Callable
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


def load_bag(path: str | Path, ns: str | None = None, progress: Callable[[str, float], None] | None = None, *,
             allow_truncated: bool = False, truth: bool = True) -> BagData:  # fmt: skip
    """Read the amplifier blocks, ground truth and camera frames of a bag.

    Bulk path (:mod:`tplat_sensing.bag.bulk`): whole chunks at a time, the fixed-layout messages
    decoded with numpy, and only the topics the estimators read (``truth=False`` skips the ground
    truth, which is most of a simulator bag's messages). A bag that is cut off (a killed writer),
    damaged (a CRC or decoding error) or that disagrees with its metadata.yaml raises
    :class:`BagError`, unless ``allow_truncated``: then the data before the damage is returned
    with ``truncated`` set and ``problem`` saying what is wrong. ``progress(stage, fraction)``
    is called now and then while reading.
    """
    t0 = time.perf_counter()
    reader = BagReader(path)
    pre = None if ns is None else (f"/{ns.strip('/')}/" if ns.strip("/") else "/")
    blocks: list[dict[str, np.ndarray]] = []
    truth_parts: list[dict[str, np.ndarray]] = []
    cam_len: list[dict[str, np.ndarray]] = []
    cam_pose: list[dict[str, np.ndarray]] = []
    seen: dict[str, int] = {}  # messages per topic decoded so far (for the index in an error)
    undecodable: list[str] = []
    n_per = 0
    wanted = lambda t: (_prefix(t, ns) is not None) and (truth or not t.endswith(_TRUTH))  # noqa: E731
    for batch in reader.batches(topics=None, select=wanted):
        if progress is not None:
            progress("reading the bag", reader.fraction_read)
        topic = batch.topic
        this_pre = _prefix(topic, ns)
        if pre is None and topic.endswith(_BLOCKS):
            pre = this_pre  # the first platform's namespace (a bag may hold several)
        first = seen.get(topic, 0)
        seen[topic] = first + len(batch)
        if pre is None or this_pre != pre:
            continue
        f, bad = bulk.decode_many(batch.msgtype, batch.buf, batch.start, batch.length)
        if topic.endswith(_BLOCKS):
            spc = f.get("samples_per_channel", np.zeros(len(batch), np.uint32)).astype(np.int64)
            if not n_per and (~bad).any():
                n_per = int(spc[np.flatnonzero(~bad)[0]])
            shape_ok = all(k in f and f[k].dtype.kind != "O" and f[k].ndim == 2 and f[k].shape[1] == (2 * n_per if k != "status" else 2)
                           for k in ("voltage", "current", "status"))  # fmt: skip
            use = ~bad & (spc == n_per) & shape_ok
            wrong = np.flatnonzero(~use & ~bad)
            _per_message(batch, np.flatnonzero(bad), first, None, undecodable)
            _per_message(batch, wrong, first, f"not {n_per} samples per channel in 2 channels", undecodable)
            if use.any():
                blocks.append({k: f[k][use] for k in ("sequence", "header.stamp_ns", "voltage", "current", "status")})
        else:
            _per_message(batch, np.flatnonzero(bad), first, None, undecodable)
            parts = truth_parts if topic.endswith(_TRUTH) else cam_len if topic.endswith(_CAM_LENGTHS) else cam_pose
            parts.append({k: v[~bad] for k, v in f.items() if k != "header.frame_id"})
    counts = reader.counts
    cat = lambda parts, key, shape: np.concatenate([p[key] for p in parts]) if parts else np.zeros(shape)  # noqa: E731
    if pre is None:
        pre = "/tplat/"
    seq = cat(blocks, "sequence", (0,)).astype(np.int64)
    problems = [reader.problem] if reader.truncated else []
    if undecodable:
        problems.append(f"{len(undecodable)} undecodable message(s), first {undecodable[0]}")
    if not reader.truncated:  # a cut-off bag is reported as such; its metadata may be from the last flush
        problems += [p for p in [reader.check_counts(counts)] if p]
    if not len(seq):
        raise BagError(f"{path}: no {pre}amplifier/samples messages" + (f" ({problems[0]})" if problems else ""))
    order = np.argsort(seq, kind="stable")

    # (n_blocks, 2, n_per) float32 -> (2, n_blocks * n_per) float64, in sequence order
    def samples(key: str) -> F64:
        blk = cat(blocks, key, (0,)).reshape(-1, 2, n_per)[order]
        return blk.transpose(1, 0, 2).reshape(2, -1).astype(np.float64)

    orient = cat(cam_pose, "orientation", (0, 4))
    data = BagData(
        sequence=seq[order], block_stamp=cat(blocks, "header.stamp_ns", (0,)).astype(np.int64)[order],
        samples_per_block=n_per, voltage=samples("voltage"), current=samples("current"),
        status=cat(blocks, "status", (0, 2)).astype(np.uint32)[order],
        truth_stamp=cat(truth_parts, "header.stamp_ns", (0,)).astype(np.int64),
        truth={k: cat(truth_parts, k, (0, 3 if k in ("q", "q_dot") else 2)).astype(float) for k in _TRUTH_FIELDS},
        camera_stamp=cat(cam_len, "header.stamp_ns", (0,)).astype(np.int64),
        camera_pivot=cat(cam_len, "pivot_distance", (0, 2)).astype(float).reshape(-1, 2),
        camera_q=np.column_stack([cat(cam_pose, "position", (0, 3))[:, :2],
                                  2 * np.arctan2(orient[:, 2], orient[:, 3])]).astype(float).reshape(-1, 3),
        custom=reader.custom_data(), read_seconds=time.perf_counter() - t0,
        truncated=bool(problems), problem="; ".join(problems),
    )  # fmt: skip
    if data.truncated and not allow_truncated:
        raise BagError(f"{path}: truncated or damaged ({data.problem}); {data.duration:.1f} s of samples are "
                       "readable before it. --allow-truncated uses them")  # fmt: skip
    return data

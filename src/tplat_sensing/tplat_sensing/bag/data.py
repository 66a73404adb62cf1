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


def _ns_prefix(reader: BagReader, ns: str | None) -> str:
    if ns is not None:
        return f"/{ns.strip('/')}/" if ns.strip("/") else "/"
    for m in reader.messages():
        if m.topic.endswith("/amplifier/samples"):
            return m.topic[: -len("amplifier/samples")]
        break
    for topic in reader.topics:
        if topic.endswith("/amplifier/samples"):
            return topic[: -len("amplifier/samples")]
    return "/tplat/"


def load_bag(path: str | Path, ns: str | None = None, progress: Callable[[str, float], None] | None = None, *,
             allow_truncated: bool = False) -> BagData:  # fmt: skip
    """Read the amplifier blocks, ground truth and camera frames of a bag.

    A bag that is cut off (a killed writer), damaged (a CRC or decoding error) or that
    disagrees with its metadata.yaml raises :class:`BagError`, unless ``allow_truncated``:
    then the data before the damage is returned with ``truncated`` set and ``problem`` saying
    what is wrong. ``progress(stage, fraction)`` is called now and then while reading.
    """
    t0 = time.perf_counter()
    reader = BagReader(path)
    pre = _ns_prefix(reader, ns)
    seq, stamps, volts, currs, status = [], [], [], [], []
    truth: dict[str, list] = {k: [] for k in ("q", "q_dot", "dea_length", "capacitance", "actuation_voltage")}
    t_stamp, c_stamp, c_piv, c_q = [], [], [], []
    counts: dict[str, int] = {}
    undecodable: list[str] = []
    n_per = 0
    for i, m in enumerate(reader.messages()):
        counts[m.topic] = counts.get(m.topic, 0) + 1
        if progress is not None and i % 5000 == 0:
            progress("reading the bag", reader.fraction_read)
        try:
            if m.topic == pre + "amplifier/samples":
                d = m.decode()
                n = int(d["samples_per_channel"])
                if n_per and n != n_per:
                    raise CdrError(f"{n} samples per channel after {n_per}")
                n_per = n
                v, c = d["voltage"].reshape(2, n), d["current"].reshape(2, n)
                seq.append(int(d["sequence"]))
                stamps.append(d["header"]["stamp_ns"])
                volts.append(v)
                currs.append(c)
                status.append(d["status"].reshape(2))
            elif m.topic == pre + "ground_truth/state":
                d = m.decode()
                row = {k: np.asarray(d[k], float).reshape(3 if k in ("q", "q_dot") else 2) for k in truth}
                t_stamp.append(d["header"]["stamp_ns"])
                for k in truth:
                    truth[k].append(row[k])
            elif m.topic == pre + "camera/dea_lengths":
                d = m.decode()
                piv = np.asarray(d["pivot_distance"], float).reshape(2)
                c_stamp.append(d["header"]["stamp_ns"])
                c_piv.append(piv)
            elif m.topic == pre + "camera/pose":
                d = m.decode()
                o = d["orientation"]
                c_q.append((d["position"][0], d["position"][1], 2 * np.arctan2(o[2], o[3])))
        except (CdrError, ValueError, KeyError, IndexError) as exc:
            undecodable.append(f"{m.topic} message {counts[m.topic]}: {exc}")
    problems = [reader.problem] if reader.truncated else []
    if undecodable:
        problems.append(f"{len(undecodable)} undecodable message(s), first {undecodable[0]}")
    if not reader.truncated:  # a cut-off bag is reported as such; its metadata may be from the last flush
        problems += [p for p in [reader.check_counts(counts)] if p]
    if not seq:
        raise BagError(f"{path}: no {pre}amplifier/samples messages" + (f" ({problems[0]})" if problems else ""))
    order = np.argsort(np.asarray(seq), kind="stable")
    cat = lambda a: np.concatenate([a[i] for i in order], axis=1).astype(np.float64)  # noqa: E731
    data = BagData(
        sequence=np.asarray(seq)[order], block_stamp=np.asarray(stamps, dtype=np.int64)[order], samples_per_block=n_per,
        voltage=cat(volts), current=cat(currs), status=np.asarray(status, dtype=np.uint32)[order],
        truth_stamp=np.asarray(t_stamp, dtype=np.int64), truth={k: np.asarray(v, float) for k, v in truth.items()},
        camera_stamp=np.asarray(c_stamp, dtype=np.int64), camera_pivot=np.asarray(c_piv, float).reshape(-1, 2),
        camera_q=np.asarray(c_q, float).reshape(-1, 3), custom=reader.custom_data(), read_seconds=time.perf_counter() - t0,
        truncated=bool(problems), problem="; ".join(problems),
    )  # fmt: skip
    if data.truncated and not allow_truncated:
        raise BagError(f"{path}: truncated or damaged ({data.problem}); {data.duration:.1f} s of samples are "
                       "readable before it. --allow-truncated uses them")  # fmt: skip
    return data

"""What the estimators read from a rig bag, in SI arrays: amplifier blocks, ground truth, camera frames.

:func:`load_bag` reads a rosbag2 MCAP bag (:class:`~tplat_sensing.bag.reader.BagReader`) once
into a :class:`BagData`; replay, calibration and the benchmarks work on that.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.bag.reader import BagReader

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


def load_bag(path: str | Path, ns: str | None = None, progress: Callable[[str, float], None] | None = None) -> BagData:
    """Read the amplifier blocks, ground truth and camera frames of a bag.

    ``progress(stage, fraction)`` is called now and then while reading (a progress bar).
    """
    t0 = time.perf_counter()
    reader = BagReader(path)
    pre = _ns_prefix(reader, ns)
    seq, stamps, volts, currs, status = [], [], [], [], []
    truth: dict[str, list] = {k: [] for k in ("q", "q_dot", "dea_length", "capacitance", "actuation_voltage")}
    t_stamp, c_stamp, c_piv, c_q = [], [], [], []
    n_per = 0
    for i, m in enumerate(reader.messages()):
        if progress is not None and i % 5000 == 0:
            progress("reading the bag", reader.fraction_read)
        if m.topic == pre + "amplifier/samples":
            d = m.decode()
            n_per = int(d["samples_per_channel"])
            seq.append(int(d["sequence"]))
            stamps.append(d["header"]["stamp_ns"])
            volts.append(d["voltage"].reshape(2, n_per))
            currs.append(d["current"].reshape(2, n_per))
            status.append(d["status"])
        elif m.topic == pre + "ground_truth/state":
            d = m.decode()
            t_stamp.append(d["header"]["stamp_ns"])
            for k in truth:
                truth[k].append(d[k])
        elif m.topic == pre + "camera/dea_lengths":
            d = m.decode()
            c_stamp.append(d["header"]["stamp_ns"])
            c_piv.append(d["pivot_distance"])
        elif m.topic == pre + "camera/pose":
            d = m.decode()
            o = d["orientation"]
            c_q.append((d["position"][0], d["position"][1], 2 * np.arctan2(o[2], o[3])))
    if not seq:
        raise ValueError(f"{path}: no {pre}amplifier/samples messages")
    order = np.argsort(np.asarray(seq), kind="stable")
    cat = lambda a: np.concatenate([a[i] for i in order], axis=1).astype(np.float64)  # noqa: E731
    return BagData(
        sequence=np.asarray(seq)[order], block_stamp=np.asarray(stamps, dtype=np.int64)[order], samples_per_block=n_per,
        voltage=cat(volts), current=cat(currs), status=np.asarray(status, dtype=np.uint32)[order],
        truth_stamp=np.asarray(t_stamp, dtype=np.int64), truth={k: np.asarray(v, float) for k, v in truth.items()},
        camera_stamp=np.asarray(c_stamp, dtype=np.int64), camera_pivot=np.asarray(c_piv, float).reshape(-1, 2),
        camera_q=np.asarray(c_q, float).reshape(-1, 3), custom=reader.custom_data(), read_seconds=time.perf_counter() - t0,
    )  # fmt: skip

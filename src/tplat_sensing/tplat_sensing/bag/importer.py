"""Real recordings in and out: CSV or MATLAB logs of the amplifier signals as rosbag2 MCAP bags.

A lab's rig logs the DEA voltages and currents at the amplifier's sample rate, e.g.
a Speedgoat target's MATLAB log (the thesis' setup, sec. 4.3.1) or a CSV. :func:`import_log`
turns such a log into the bag that ``tplat replay`` and ``tplat calibrate`` read: the
samples as ``tplat_msgs/AmplifierBlock`` on ``/tplat/amplifier/samples`` in blocks of 20
(2 ms, as the simulated hardware node publishes them) and, where the log has them, the
camera's pose and pivot distances on ``/tplat/camera/pose`` and ``/tplat/camera/dea_lengths``
(rows where the camera columns are finite are frames).

Column mapping (:class:`ColumnMapping`; defaults in brackets): ``time`` [time], ``v_1``,
``v_2`` [v_1, v_2], ``i_1``, ``i_2`` [i_1, i_2]; optional ``q_x``, ``q_y``, ``alpha`` (the
camera pose) and ``pivot_1``, ``pivot_2`` (the camera's pivot distances). Each quantity's
scale to SI (``time``, ``v``, ``i``, ``q``, ``alpha``, ``pivot``: e.g. ``v: 1000`` for a log in
kV) and the amplifier's full scale (``clip``: ``v`` [3100 V], ``i`` [5 mA]) come from a small
YAML file or the command line. A MATLAB file holds either one vector per column name or
one matrix (``matrix: NAME``) whose rows or columns are the signals, named by their index.

Checks, each with a clear error (:class:`LogImportError`): the sample rate must be the
actuator stage's 10 kHz (sec. 4.3.1); time must rise and stay on the 10 kHz grid; gaps
(missing samples) and NaN samples are refused unless allowed (a block that a gap cuts is
left out, so the sequence numbers skip it as a lost block; NaN samples are skipped by
the RLS); samples at the full scale are flagged saturated in their block's status, and
counted. Blocks are on the 2 ms grid from the first sample; a block the log's end cuts is
left out.
:func:`export_log` writes a bag's samples and camera frames as such a CSV (the inverse).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from tplat_sensing.bag import cdr
from tplat_sensing.flags import AmpStatus

__all__ = ["ColumnMapping", "LogImportError", "import_log", "export_log", "read_log"]

F64 = NDArray[np.float64]
SAMPLE_RATE = 10_000.0  # [Hz] the actuator stage's rate (capacitance_rls.RlsConfig.sample_rate)
BLOCK = 20  # samples per AmplifierBlock (2 ms), as the hardware node publishes
DEFAULT_START_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z: the stamp of the log's first sample
SIGNALS = ("time", "v_1", "v_2", "i_1", "i_2")
CAMERA = ("q_x", "q_y", "alpha", "pivot_1", "pivot_2")
SCALE_OF = {"time": "time", "v_1": "v", "v_2": "v", "i_1": "i", "i_2": "i", "q_x": "q", "q_y": "q", "alpha": "alpha",
            "pivot_1": "pivot", "pivot_2": "pivot"}  # fmt: skip


class LogImportError(ValueError):
    """The log cannot be imported as it is; the message says why and what to pass."""


@dataclass(frozen=True)
class ColumnMapping:
    """Which column is which, the scales to SI, and the amplifier's full scale."""

    columns: dict[str, str] = field(default_factory=lambda: {k: k for k in (*SIGNALS, *CAMERA)})
    scale: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(("time", "v", "i", "q", "alpha", "pivot"), 1.0)
    )
    clip: dict[str, float] = field(default_factory=lambda: {"v": 3100.0, "i": 5e-3})
    matrix: str | None = None  # MATLAB: the variable holding all signals, columns named by index

    @classmethod
    def load(cls, path: str | Path | None = None, **overrides: dict[str, Any]) -> ColumnMapping:
        """Defaults, updated by a YAML file (keys columns, scale, clip, matrix) and then by ``overrides``."""
        m = cls()
        parts: list[dict[str, Any]] = []
        if path is not None:
            try:
                doc = yaml.safe_load(Path(path).read_text()) or {}
            except (OSError, yaml.YAMLError) as exc:
                raise LogImportError(f"{path}: not a readable YAML mapping ({exc})") from None
            if not isinstance(doc, dict) or set(doc) - {"columns", "scale", "clip", "matrix"}:
                raise LogImportError(f"{path}: a mapping has the keys columns, scale, clip and matrix")
            parts.append(doc)
        parts.append({k: v for k, v in overrides.items() if v})
        for doc in parts:
            cols = {**m.columns, **{str(k): str(v) for k, v in (doc.get("columns") or {}).items()}}
            bad = set(cols) - set(SIGNALS) - set(CAMERA)
            scale = {**m.scale, **{str(k): float(v) for k, v in (doc.get("scale") or {}).items()}}
            clip = {**m.clip, **{str(k): float(v) for k, v in (doc.get("clip") or {}).items()}}
            if bad or set(scale) - set(m.scale) or set(clip) - {"v", "i"}:
                raise LogImportError(f"unknown names in the mapping: {sorted(bad | (set(scale) - set(m.scale)) | (set(clip) - {'v', 'i'}))}; "
                                   f"columns are {', '.join((*SIGNALS, *CAMERA))}, scales {', '.join(m.scale)}, clip v and i")  # fmt: skip
            if not all(math.isfinite(v) and v > 0 for v in (*scale.values(), *clip.values())):
                raise LogImportError("scales and full-scale values must be positive numbers")
            m = replace(m, columns=cols, scale=scale, clip=clip, matrix=doc.get("matrix", m.matrix))
        return m


def _read_csv(path: Path) -> dict[str, F64]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(row for row in fh if row.strip() and not row.lstrip().startswith("#")))
    if len(rows) < 2:
        raise LogImportError(f"{path}: no header line and data rows")
    head = [h.strip() for h in rows[0]]
    try:
        data = np.array([[float(v) if v.strip() else math.nan for v in r] for r in rows[1:]], float)
    except ValueError as exc:
        raise LogImportError(f"{path}: a value is not a number ({exc})") from None
    if data.ndim != 2 or data.shape[1] != len(head):
        raise LogImportError(f"{path}: every row needs {len(head)} values, as the header has")
    return {h: data[:, k] for k, h in enumerate(head)}


def _read_mat(path: Path, mapping: ColumnMapping) -> dict[str, F64]:
    from scipy import io

    try:
        mat = {k: v for k, v in io.loadmat(str(path)).items() if not k.startswith("__")}
    except (OSError, ValueError, NotImplementedError) as exc:
        raise LogImportError(
            f"{path}: not a readable MATLAB file ({exc}; v7.3 files are HDF5: save with -v7)"
        ) from None
    if mapping.matrix is None:
        return {k: np.asarray(v, float).reshape(-1) for k, v in mat.items() if np.asarray(v).dtype.kind in "fiu"}
    if mapping.matrix not in mat:
        raise LogImportError(f"{path}: no variable {mapping.matrix!r} (it has {', '.join(sorted(mat))})")
    a = np.asarray(mat[mapping.matrix], float)
    if a.ndim != 2:
        raise LogImportError(f"{path}: {mapping.matrix} is not a matrix")
    if a.shape[0] < a.shape[1]:  # signals in rows (the Speedgoat layout: time in the first row)
        a = a.T
    return {str(k): a[:, k] for k in range(a.shape[1])}


def read_log(path: str | Path, mapping: ColumnMapping) -> dict[str, F64]:
    """The mapped columns of a CSV file, a directory of CSV files (in name order) or a .mat file, in SI."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.csv"))
        if not files:
            raise LogImportError(f"{path}: no .csv files in the directory")
        parts = [_read_csv(f) for f in files]
        keys = set(parts[0])
        if any(set(p) != keys for p in parts):
            raise LogImportError(f"{path}: the CSV files do not all have the same columns")
        raw = {k: np.concatenate([p[k] for p in parts]) for k in keys}
    elif not path.is_file():
        raise LogImportError(f"{path}: no such file or directory")
    elif path.suffix.lower() == ".mat":
        raw = _read_mat(path, mapping)
    else:
        raw = _read_csv(path)
    out: dict[str, F64] = {}
    for name, col in mapping.columns.items():
        if col in raw:
            out[name] = raw[col] * mapping.scale[SCALE_OF[name]]
        elif name in SIGNALS:
            raise LogImportError(f"{path}: no column {col!r} for {name} (columns: {', '.join(sorted(raw))}); "
                               f"map it with --columns {name}=NAME or a mapping file")  # fmt: skip
    return out


def import_log(path: str | Path, out: str | Path, mapping: ColumnMapping | None = None, *,
               allow_gaps: bool = False, allow_nan: bool = False, start_ns: int = DEFAULT_START_NS,
               overwrite: bool = False, ns: str = "tplat") -> dict[str, Any]:  # fmt: skip
    """Write the bag of a log (see the module docstring); returns a summary (samples, blocks, frames, flags)."""
    from tplat_sensing.bag.writer import QOS_SENSOR_DATA, BagWriter

    mapping = mapping or ColumnMapping()
    cols = read_log(path, mapping)
    t = cols["time"]
    n = len(t)
    if n < BLOCK:
        raise LogImportError(f"{path}: {n} samples; at least one block of {BLOCK} is needed")
    if not np.all(np.isfinite(t)):
        raise LogImportError(
            f"{path}: the time column has NaN or inf at row(s) {np.flatnonzero(~np.isfinite(t))[:5].tolist()}"
        )
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise LogImportError(
            f"{path}: time does not rise at data row(s) {(np.flatnonzero(dt <= 0)[:5] + 2).tolist()} (1 = the first)"
        )
    rate = 1.0 / float(np.median(dt))
    if abs(rate / SAMPLE_RATE - 1.0) > 1e-3:
        raise LogImportError(f"{path}: sampled at {rate:.1f} Hz; the actuator stage runs at {SAMPLE_RATE:.0f} Hz "
                           "(sec. 4.3.1: 1 kHz sensing signal, 10 samples per period). Check the time scale "
                           "(--scale time=1e-3 for a log in ms) or resample the log")  # fmt: skip
    k = np.round((t - t[0]) * SAMPLE_RATE).astype(np.int64)  # sample index of each row on the 10 kHz grid
    if np.any(np.abs((t - t[0]) * SAMPLE_RATE - k) > 0.25):
        raise LogImportError(f"{path}: sample times jitter by more than a quarter period from the 10 kHz grid")
    gaps = np.flatnonzero(np.diff(k) > 1)
    if len(gaps) and not allow_gaps:
        g = gaps[0]
        raise LogImportError(f"{path}: {len(gaps)} gap(s) in time, the first after t = {t[g]:.6f} s "
                           f"({int(k[g + 1] - k[g] - 1)} samples missing). --allow-gaps imports it with the "
                           "blocks there marked lost")  # fmt: skip
    sig = np.stack([cols["v_1"], cols["v_2"], cols["i_1"], cols["i_2"]])
    nan = ~np.isfinite(sig)
    if nan.any() and not allow_nan:
        rows = np.flatnonzero(nan.any(axis=0))
        raise LogImportError(f"{path}: {len(rows)} row(s) with NaN or inf samples, the first at data row {rows[0] + 1} "
                           "(t = {:.6f} s). --allow-nan imports them (the RLS skips such samples)".format(t[rows[0]]))  # fmt: skip
    clipped = (np.abs(sig[:2]) >= mapping.clip["v"]) | (np.abs(sig[2:]) >= mapping.clip["i"])  # (2 DEAs, n)
    cam = [c for c in CAMERA if c in cols]
    has_pose = {"q_x", "q_y", "alpha"} <= set(cam)
    has_pivot = {"pivot_1", "pivot_2"} <= set(cam)
    if cam and not (has_pose or has_pivot):
        raise LogImportError(
            f"{path}: camera columns {cam}: the pose needs q_x, q_y and alpha, the lengths pivot_1 and pivot_2"
        )
    topic = lambda rel: f"/{ns.strip('/')}/{rel}"  # noqa: E731
    stamp = start_ns + np.round(k * (1e9 / SAMPLE_RATE)).astype(np.int64)
    blocks = k // BLOCK  # the block each sample belongs to, on the grid (a gap skips block numbers)
    n_blocks, n_sat, frames = 0, 0, 0
    with BagWriter(out, overwrite=overwrite, atomic=True) as bag:
        bag.add_topic(topic("amplifier/samples"), "tplat_msgs/msg/AmplifierBlock", QOS_SENSOR_DATA)
        if has_pose:
            bag.add_topic(topic("camera/pose"), "geometry_msgs/msg/PoseWithCovarianceStamped", QOS_SENSOR_DATA)
        if has_pivot:
            bag.add_topic(topic("camera/dea_lengths"), "tplat_msgs/msg/TrackedLengths", QOS_SENSOR_DATA)
        bag.set_custom_data("import", {"source": str(path), "mapping": {"columns": mapping.columns, "scale": mapping.scale,
                                                                           "clip": mapping.clip, "matrix": mapping.matrix},
                                       "sample_rate_hz": rate, "start_ns": int(start_ns)})  # fmt: skip
        starts = np.flatnonzero(np.r_[True, np.diff(blocks) != 0])
        ends = np.r_[starts[1:], n]
        if has_pose or has_pivot:
            need = [
                c for c in (("q_x", "q_y", "alpha") if has_pose else ()) + (("pivot_1", "pivot_2") if has_pivot else ())
            ]
            is_frame = np.all([np.isfinite(cols[c]) for c in need], axis=0)
            frame_rows = np.flatnonzero(is_frame)
        else:
            frame_rows = np.zeros(0, np.int64)
        fi, dropped = 0, 0
        for a, b in zip(starts, ends, strict=True):
            if b - a != BLOCK:  # a block that a gap or the log's end cuts: its samples are left out (a lost block)
                dropped += int(b - a)
                continue
            status = np.where(clipped[:, a:b].any(axis=1), int(AmpStatus.SATURATED), 0).astype(np.uint32)
            n_sat += int(clipped[:, a:b].sum())
            msg = {"header": {"stamp_ns": int(stamp[a]), "frame_id": "base_link"}, "sequence": int(blocks[a]),
                   "sample_rate": SAMPLE_RATE, "num_channels": 2, "samples_per_channel": int(b - a),
                   "voltage": sig[:2, a:b].astype(np.float32).reshape(-1), "current": sig[2:, a:b].astype(np.float32).reshape(-1),
                   "status": status}  # fmt: skip
            end_ns = int(stamp[b - 1]) + int(1e9 / SAMPLE_RATE)
            bag.write(topic("amplifier/samples"), end_ns, cdr.encode("tplat_msgs/msg/AmplifierBlock", msg), end_ns)
            n_blocks += 1
            while fi < len(frame_rows) and frame_rows[fi] < b:  # frames up to this block's end
                r = int(frame_rows[fi])
                s = int(stamp[r])
                if has_pose:
                    a_ = float(cols["alpha"][r])
                    pose = {"header": {"stamp_ns": s, "frame_id": "base_link"},
                            "position": [float(cols["q_x"][r]), float(cols["q_y"][r]), 0.0],
                            "orientation": (0.0, 0.0, math.sin(a_ / 2.0), math.cos(a_ / 2.0)), "covariance": np.zeros(36)}  # fmt: skip
                    bag.write(
                        topic("camera/pose"), s, cdr.encode("geometry_msgs/msg/PoseWithCovarianceStamped", pose), s
                    )
                if has_pivot:
                    lens = {"header": {"stamp_ns": s, "frame_id": "base_link"},
                            "pivot_distance": [float(cols["pivot_1"][r]), float(cols["pivot_2"][r])], "stddev": 0.0}  # fmt: skip
                    bag.write(topic("camera/dea_lengths"), s, cdr.encode("tplat_msgs/msg/TrackedLengths", lens), s)
                frames += 1
                fi += 1
    return {"bag": str(out), "source": str(path), "samples": n, "seconds": n / SAMPLE_RATE, "blocks": n_blocks,
            "lost_blocks": int(blocks[-1] - blocks[0] + 1 - n_blocks), "gaps": len(gaps), "dropped_samples": dropped,
            "nan_samples": int(nan.sum()), "saturated_samples": n_sat, "camera_frames": frames}  # fmt: skip


def export_log(bag: str | Path, out: str | Path) -> dict[str, Any]:
    """A bag's amplifier samples (and camera frames, on the sample rows nearest their stamps) as a CSV in SI.

    The columns are those :func:`import_log` reads by default; rows without a camera frame
    leave the camera columns empty.
    """
    from tplat_sensing.bag.data import load_bag

    data = load_bag(bag, truth=False)
    n_per = data.samples_per_block
    t_ns = (data.block_stamp[:, None] + np.round(np.arange(n_per) * (1e9 / SAMPLE_RATE)).astype(np.int64)).reshape(-1)
    t = (t_ns - t_ns[0]) / 1e9
    cam = np.full((len(t), 5), np.nan)
    if len(data.camera_stamp):
        rows = np.clip(np.round((data.camera_stamp - t_ns[0]) / 1e9 * SAMPLE_RATE).astype(np.int64), 0, len(t) - 1)
        m = min(len(rows), len(data.camera_q))
        cam[rows[:m], :3] = data.camera_q[:m]
        cam[rows[: len(data.camera_pivot)], 3:] = data.camera_pivot[: len(rows)]
    from tplat_sensing.fileio import atomic_write_text

    fh = io.StringIO(newline="")
    w = csv.writer(fh)
    w.writerow([*SIGNALS, *CAMERA])
    for r in range(len(t)):
        w.writerow([f"{t[r]:.7f}", *(f"{v:.9g}" for v in (data.voltage[0, r], data.voltage[1, r], data.current[0, r],
                                                            data.current[1, r])),
                    *("" if not math.isfinite(v) else f"{v:.17g}" for v in cam[r])])  # fmt: skip
    atomic_write_text(out, fh.getvalue())  # one rename: a killed export leaves no half-written CSV
    return {"csv": str(out), "bag": str(bag), "samples": len(t), "camera_frames": int(np.isfinite(cam[:, 0]).sum())}

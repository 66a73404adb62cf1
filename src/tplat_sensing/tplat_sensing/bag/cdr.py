"""CDR (XCDR1, little endian) encoding of the message types tplat records, without ROS.

The bytes equal what rclpy's ``serialize_message`` produces for the same message
(``tests/ros/test_cdr_matches_rclpy.py`` checks it), so bags written offline by
``tplat sim`` and recorded live are interchangeable. Decoding of sample arrays is
zero-copy (``numpy.frombuffer``), which keeps offline replay fast.

A message is a plain dict: ``header`` is ``{"stamp_ns": int, "frame_id": str}``,
fixed arrays and sequences are sequences of numbers or numpy arrays.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

__all__ = ["TYPES", "encode", "encode_many", "decode", "CdrError"]

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options

#: Field layout per type: (name, kind) with kind one of header, string, bool, i32, u64, u32, f64, f64[N], u32[N],
#: f32[], u32[]
TYPES: dict[str, tuple[tuple[str, str], ...]] = {
    "tplat_msgs/msg/AmplifierBlock": (
        ("header", "header"), ("sequence", "u64"), ("sample_rate", "f64"), ("num_channels", "u32"),
        ("samples_per_channel", "u32"), ("voltage", "f32[]"), ("current", "f32[]"), ("status", "u32[]"),
    ),
    "tplat_msgs/msg/VoltageCommand": (("header", "header"), ("voltage", "f64[2]")),
    "tplat_msgs/msg/TrackedLengths": (("header", "header"), ("pivot_distance", "f64[2]"), ("stddev", "f64")),
    "tplat_msgs/msg/PlantState": (
        ("header", "header"), ("q", "f64[3]"), ("q_dot", "f64[3]"), ("dea_length", "f64[2]"),
        ("capacitance", "f64[2]"), ("actuation_voltage", "f64[2]"), ("external_force", "f64[3]"),
    ),
    "tplat_msgs/msg/DeaEstimate": (
        ("header", "header"), ("length", "f64[2]"), ("capacitance", "f64[2]"), ("resistance", "f64[2]"),
        ("actuation_voltage", "f64[2]"), ("excitation", "f64[2]"), ("covariance_trace", "f64[2]"),
        ("health", "u32[2]"), ("skipped_samples", "u32"), ("lost_blocks", "u64"),
    ),
    "tplat_msgs/msg/EstimatorHealth": (("header", "header"), ("nis", "f64"), ("resets", "u32"), ("updates", "u32")),
    "tplat_msgs/msg/ControllerState": (
        ("header", "header"), ("mode", "string"), ("well", "i32"), ("target_well", "i32"), ("alpha_reference", "f64"),
        ("alpha_error", "f64"), ("delta_v", "f64"), ("saturated", "bool"), ("switch_impossible", "bool"),
        ("attempts", "u32"), ("stop_reason", "string"),
    ),
    "std_msgs/msg/String": (("data", "string"),),
    # nav_msgs/Odometry flattened: pose (Point, Quaternion, covariance), twist (linear, angular, covariance)
    "nav_msgs/msg/Odometry": (
        ("header", "header"), ("child_frame_id", "string"), ("position", "f64[3]"), ("orientation", "f64[4]"),
        ("pose_covariance", "f64[36]"), ("linear", "f64[3]"), ("angular", "f64[3]"), ("twist_covariance", "f64[36]"),
    ),
    # geometry_msgs/PoseWithCovariance flattened: Point (x, y, z), Quaternion (x, y, z, w), covariance
    "geometry_msgs/msg/PoseWithCovarianceStamped": (
        ("header", "header"), ("position", "f64[3]"), ("orientation", "f64[4]"), ("covariance", "f64[36]"),
    ),
}  # fmt: skip


class CdrError(ValueError):
    """A payload cannot be decoded as the named type (truncated or malformed)."""


def _pad(buf: bytearray, align: int) -> None:
    # alignment is relative to the start of the payload, after the 4-byte encapsulation header
    rem = (len(buf) - 4) % align
    if rem:
        buf.extend(b"\x00" * (align - rem))


def encode(msgtype: str, msg: dict[str, Any]) -> bytes:
    """Serialize ``msg`` (a dict, see module docstring) as ``msgtype`` to CDR bytes."""
    try:
        layout = TYPES[msgtype]
    except KeyError:
        raise CdrError(f"no CDR layout for {msgtype}") from None
    buf = bytearray(ENCAPSULATION)
    for name, kind in layout:
        value = msg[name]
        if kind == "header":
            ns = int(value["stamp_ns"])
            sec, nsec = divmod(ns, 1_000_000_000)
            frame = str(value.get("frame_id", "")).encode()
            _pad(buf, 4)
            buf.extend(struct.pack("<iII", sec, nsec, len(frame) + 1))
            buf.extend(frame + b"\x00")
        elif kind == "string":
            raw = str(value).encode()
            _pad(buf, 4)
            buf.extend(struct.pack("<I", len(raw) + 1))
            buf.extend(raw + b"\x00")
        elif kind == "u64":
            _pad(buf, 8)
            buf.extend(struct.pack("<Q", int(value)))
        elif kind == "u32":
            _pad(buf, 4)
            buf.extend(struct.pack("<I", int(value)))
        elif kind == "i32":
            _pad(buf, 4)
            buf.extend(struct.pack("<i", int(value)))
        elif kind == "bool":
            buf.append(1 if value else 0)
        elif kind == "f64":
            _pad(buf, 8)
            buf.extend(struct.pack("<d", float(value)))
        elif kind.startswith("f64["):
            n = int(kind[4:-1])
            arr = np.asarray(value, dtype="<f8").reshape(-1)
            if arr.size != n:
                raise CdrError(f"{msgtype}.{name}: expected {n} values, got {arr.size}")
            _pad(buf, 8)
            buf.extend(arr.tobytes())
        elif kind.startswith("u32[") and kind != "u32[]":
            n = int(kind[4:-1])
            arr = np.asarray(value, dtype="<u4").reshape(-1)
            if arr.size != n:
                raise CdrError(f"{msgtype}.{name}: expected {n} values, got {arr.size}")
            _pad(buf, 4)
            buf.extend(arr.tobytes())
        elif kind in ("f32[]", "u32[]"):
            arr = np.asarray(value, dtype="<f4" if kind == "f32[]" else "<u4").reshape(-1)
            _pad(buf, 4)
            buf.extend(struct.pack("<I", arr.size))
            buf.extend(arr.tobytes())
        else:  # pragma: no cover - layout table is static
            raise CdrError(f"unknown field kind {kind}")
    return bytes(buf)


class FixedEncoder:
    """:func:`encode` of one message type whose strings are fixed (a node's frame ids): one ``struct`` format
    for the whole payload, one pack call per message (the sensing node encodes four messages per 2 ms block).

    ``frame_id`` is the header's, ``strings`` the other string fields'; a message with other strings is
    refused, as are types with sequences (no fixed layout). Same bytes as :func:`encode`
    (``tests/test_sim_batch.py``).
    """

    _SCALARS = {"u64": (8, "Q"), "u32": (4, "I"), "i32": (4, "i"), "f64": (8, "d"), "bool": (1, "?")}

    def __init__(self, msgtype: str, frame_id: str = "", strings: dict[str, str] | None = None) -> None:
        try:
            layout = TYPES[msgtype]
        except KeyError:
            raise CdrError(f"no CDR layout for {msgtype}") from None
        self.msgtype, self.frame_id, self.strings = msgtype, frame_id, dict(strings or {})
        fmt, pos = ["<"], 4
        self._fields: list[tuple[str, str, Any]] = []

        def align(a: int) -> None:
            nonlocal pos
            rem = (pos - 4) % a
            if rem:
                fmt.append(f"{a - rem}x")
                pos += a - rem

        for name, kind in layout:
            if kind in ("header", "string"):
                text = frame_id if kind == "header" else self.strings.get(name)
                if text is None:
                    raise CdrError(f"{msgtype}.{name}: a FixedEncoder needs the string's value")
                raw = text.encode() + b"\x00"
                align(4)
                fmt.append(f"iII{len(raw)}s" if kind == "header" else f"I{len(raw)}s")
                pos += (12 if kind == "header" else 4) + len(raw)
                self._fields.append((name, kind, raw))
            elif kind in self._SCALARS:
                a, code = self._SCALARS[kind]
                align(a)
                fmt.append(code)
                pos += a
                self._fields.append((name, kind, None))
            elif kind.startswith(("f64[", "u32[")) and not kind.endswith("[]"):
                k = int(kind[4:-1])
                a, dt, code = (8, "<f8", "d") if kind.startswith("f64") else (4, "<u4", "I")
                align(a)
                fmt.append(f"{k}{code}")
                pos += a * k
                self._fields.append((name, "array", (dt, k)))
            else:
                raise CdrError(f"{msgtype}.{name}: {kind} fields have no fixed layout (FixedEncoder)")
        self._struct = struct.Struct("".join(fmt))

    def encode(self, msg: dict[str, Any]) -> bytes:
        args: list[Any] = []
        for name, kind, spec in self._fields:
            value = msg[name]
            if kind == "header":
                if value.get("frame_id", "") != self.frame_id:
                    raise CdrError(f"{self.msgtype}: frame_id {value.get('frame_id')!r}, encoder for {self.frame_id!r}")
                sec, nsec = divmod(int(value["stamp_ns"]), 1_000_000_000)
                args += (sec, nsec, len(spec), spec)
            elif kind == "string":
                if str(value) != self.strings[name]:
                    raise CdrError(f"{self.msgtype}.{name}: {value!r}, encoder for {self.strings[name]!r}")
                args += (len(spec), spec)
            elif kind == "array":
                dt, k = spec
                arr = np.asarray(value, dtype=dt).reshape(-1)
                if arr.size != k:
                    raise CdrError(f"{self.msgtype}.{name}: expected {k} values, got {arr.size}")
                args += arr.tolist()
            elif kind == "f64":
                args.append(float(value))
            elif kind == "bool":
                args.append(bool(value))
            else:
                args.append(int(value))
        try:
            return ENCAPSULATION + self._struct.pack(*args)
        except struct.error as exc:
            raise CdrError(f"{self.msgtype}: {exc}") from None


def encode_many(msgtype: str, count: int, fields: dict[str, Any], frame_id: str = "") -> np.ndarray:
    """Serialize ``count`` messages of ``msgtype`` at once: one row of a (count, L) uint8 matrix per message.

    Row i is :func:`encode` of message i (``tests/test_bulk_encode.py`` checks it). ``fields`` holds
    one array per field with the messages on the first axis: the header as its stamps [ns] (all
    with the same ``frame_id``), scalars as (count,), fixed arrays as (count, N), sequences as
    (count, k): every message of a call has the same sequence lengths, hence the same layout.
    Strings and booleans are not supported (no fixed-layout type of the simulator has them).
    """
    try:
        layout = TYPES[msgtype]
    except KeyError:
        raise CdrError(f"no CDR layout for {msgtype}") from None
    frame = frame_id.encode() + b"\x00"
    pos = 4
    plan: list[tuple[int, str, np.ndarray]] = []  # (offset, dtype, values (count, k))

    def align(a: int) -> None:
        nonlocal pos
        rem = (pos - 4) % a
        if rem:
            pos += a - rem

    for name, kind in layout:
        value = fields[name]
        if kind == "header":
            ns = np.asarray(value, dtype=np.int64).reshape(count)
            sec, nsec = np.divmod(ns, 1_000_000_000)
            if count and (sec.min() < -(2**31) or sec.max() >= 2**31):
                raise CdrError(f"{msgtype}.{name}: a stamp is outside the int32 seconds of builtin_interfaces/Time")
            align(4)
            plan.append((pos, "<i4", sec.reshape(count, 1)))
            plan.append((pos + 4, "<u4", nsec.reshape(count, 1)))
            plan.append((pos + 8, "<u4", np.full((count, 1), len(frame))))
            pos += 12
            plan.append((pos, "u1", np.broadcast_to(np.frombuffer(frame, np.uint8), (count, len(frame)))))
            pos += len(frame)
        elif kind in ("u64", "u32", "i32", "f64"):
            a, dt = {"u64": (8, "<u8"), "u32": (4, "<u4"), "i32": (4, "<i4"), "f64": (8, "<f8")}[kind]
            align(a)
            plan.append((pos, dt, np.asarray(value).reshape(count, 1)))
            pos += a
        elif kind.startswith(("f64[", "u32[")) and not kind.endswith("[]"):
            k = int(kind[4:-1])
            a, dt = (8, "<f8") if kind.startswith("f64") else (4, "<u4")
            arr = np.asarray(value).reshape(count, -1)
            if arr.shape[1] != k:
                raise CdrError(f"{msgtype}.{name}: expected {k} values per message, got {arr.shape[1]}")
            align(a)
            plan.append((pos, dt, arr))
            pos += a * k
        elif kind in ("f32[]", "u32[]"):
            arr = np.asarray(value).reshape(count, -1)
            align(4)
            plan.append((pos, "<u4", np.full((count, 1), arr.shape[1])))
            pos += 4
            plan.append((pos, "<f4" if kind == "f32[]" else "<u4", arr))
            pos += 4 * arr.shape[1]
        else:
            raise CdrError(f"{msgtype}.{name}: {kind} fields are not supported by encode_many")
    out = np.zeros((count, pos), dtype=np.uint8)
    out[:, :4] = np.frombuffer(ENCAPSULATION, np.uint8)
    for off, dt, values in plan:
        raw = np.ascontiguousarray(values, dtype=dt).view(np.uint8).reshape(count, -1)
        out[:, off : off + raw.shape[1]] = raw
    return out


def decode(msgtype: str, data: bytes | memoryview) -> dict[str, Any]:
    """Deserialize CDR bytes of ``msgtype``; raises :class:`CdrError` on malformed input."""
    try:
        layout = TYPES[msgtype]
    except KeyError:
        raise CdrError(f"no CDR layout for {msgtype}") from None
    mv = memoryview(data)
    if len(mv) < 4 or bytes(mv[:2]) != b"\x00\x01":
        raise CdrError(f"{msgtype}: not a little-endian CDR payload")
    pos = 4
    out: dict[str, Any] = {}

    def align(a: int) -> None:
        nonlocal pos
        rem = (pos - 4) % a
        if rem:
            pos += a - rem

    def take(n: int) -> memoryview:
        nonlocal pos
        if pos + n > len(mv):
            raise CdrError(f"{msgtype}: payload truncated at byte {pos} (need {n} more, have {len(mv) - pos})")
        chunk = mv[pos : pos + n]
        pos += n
        return chunk

    for name, kind in layout:
        if kind == "header":
            align(4)
            sec, nsec, slen = struct.unpack("<iII", take(12))
            if slen == 0 or slen > 4096:
                raise CdrError(f"{msgtype}: implausible frame_id length {slen}")
            frame = bytes(take(slen))[:-1].decode(errors="replace")
            out[name] = {"stamp_ns": sec * 1_000_000_000 + nsec, "frame_id": frame}
        elif kind == "string":
            align(4)
            (slen,) = struct.unpack("<I", take(4))
            if slen == 0 or slen > 64_000_000:
                raise CdrError(f"{msgtype}.{name}: implausible string length {slen}")
            out[name] = bytes(take(slen))[:-1].decode(errors="replace")
        elif kind == "u64":
            align(8)
            out[name] = struct.unpack("<Q", take(8))[0]
        elif kind == "u32":
            align(4)
            out[name] = struct.unpack("<I", take(4))[0]
        elif kind == "i32":
            align(4)
            out[name] = struct.unpack("<i", take(4))[0]
        elif kind == "bool":
            out[name] = bool(take(1)[0])
        elif kind == "f64":
            align(8)
            out[name] = struct.unpack("<d", take(8))[0]
        elif kind.startswith("f64["):
            n = int(kind[4:-1])
            align(8)
            out[name] = np.frombuffer(take(8 * n), dtype="<f8")
        elif kind.startswith("u32[") and kind != "u32[]":
            n = int(kind[4:-1])
            align(4)
            out[name] = np.frombuffer(take(4 * n), dtype="<u4")
        else:
            align(4)
            (count,) = struct.unpack("<I", take(4))
            if count > 50_000_000:
                raise CdrError(f"{msgtype}.{name}: implausible sequence length {count}")
            out[name] = np.frombuffer(take(4 * count), dtype="<f4" if kind == "f32[]" else "<u4")
    return out

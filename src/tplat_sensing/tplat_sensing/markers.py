"""The T-Platform as visualization_msgs/MarkerArray: backbone, both DEAs, top plate, drawn from the kinematics.

For a pose q = (q_x, q_y, alpha) and a parameter set, in ``base_link`` (REP 103: the thesis' plane
is x-y, alpha the yaw about z):

* the top plate's centre of mass c = (q_x, l_b + b_top/2 + q_y) and its rotation R(alpha) (4.2)-(4.3);
* the upper DEA pivots p_j = c + R s_j, the lower ones d_1 = (-a_1, b_1), d_2 = (a_2, b_2), as in
  (4.4)-(4.6) (:func:`tplat_sensing.models.tplatform.pivot_vectors` is the same geometry);
* each DEA's elastomer as a cylinder of the effective length l_DE = ||p_j - d_j|| - 2 l_crj (4.7)
  between its rigid clamps (lines of l_crj at both ends), its radius R_o sqrt(L_1 / l_DE)
  (incompressible roll, strongly uniaxial as (3.57));
* the steel backbone from the clamp at the origin to the plate's lower edge, as the cubic of a
  clamped beam with the tip's displacement and slope (the shape the BCM (4.12) assumes to first order).

Markers of one platform have ids 0..4 in a namespace (``estimate``, ``camera``), so each message
replaces the previous one. :func:`encode_marker_array` writes the CDR bytes that rclpy's
``serialize_message`` writes for the same message, padding aside (``tests/ros/test_cdr_matches_rclpy.py``): the live nodes
publish them raw, and ``replay --out`` writes them to bags without ROS. :class:`RateLimit` keeps a
stream at or under 30 Hz on its stamps.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from numpy.typing import ArrayLike

from tplat_sensing.params import TPlatformParams

__all__ = ["MARKER_ARRAY", "MAX_RATE_HZ", "Marker", "platform_markers", "encode_marker_array", "decode_marker_array",
           "RateLimit", "MarkerStream", "STYLES"]  # fmt: skip

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
MAX_RATE_HZ = 30.0
#: visualization_msgs/Marker types used here
LINE_STRIP, LINE_LIST, CUBE, CYLINDER = 4, 5, 1, 3
BACKBONE_POINTS = 17

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class Style:
    backbone: RGBA
    dea: RGBA
    clamp: RGBA
    plate: RGBA


#: the estimate solid, the camera's pose as a translucent green ghost
STYLES = {"estimate": Style((0.55, 0.57, 0.6, 1.0), (1.0, 0.55, 0.1, 0.9), (0.25, 0.25, 0.25, 1.0), (0.2, 0.4, 0.9, 0.9)),
          "camera": Style((0.1, 0.75, 0.25, 0.45), (0.1, 0.75, 0.25, 0.35), (0.1, 0.75, 0.25, 0.45),
                          (0.1, 0.75, 0.25, 0.35))}  # fmt: skip


@dataclass(frozen=True)
class Marker:
    """One visualization_msgs/Marker (action ADD, lifetime 0, not frame-locked)."""

    ns: str
    id: int
    type: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # x, y, z, w
    scale: tuple[float, float, float]
    color: RGBA
    points: list[tuple[float, float, float]] = field(default_factory=list)


def _yaw_quaternion(alpha: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(alpha / 2), math.cos(alpha / 2))


def _z_to(dx: float, dy: float) -> tuple[float, float, float, float]:
    """The quaternion turning the z axis (a cylinder's) onto the in-plane direction (dx, dy)."""
    norm = max(math.hypot(dx, dy), 1e-12)
    s = math.sqrt(0.5)
    return (-dy / norm * s, dx / norm * s, 0.0, s)  # about z x d, by 90 degrees


#: the backbone's curve parameter and the cubic's shape functions at it (clamped beam, tip displacement and slope)
_T = [k / (BACKBONE_POINTS - 1) for k in range(BACKBONE_POINTS)]
_H_DISP = [3 * t * t - 2 * t**3 for t in _T]
_H_SLOPE = [t**3 - t * t for t in _T]


def platform_markers(q: ArrayLike, p: TPlatformParams, ns: str = "estimate") -> list[Marker]:
    """The platform at pose q (SI) as markers 0..4 of namespace ``ns``: backbone, DEA 1, DEA 2, clamps, plate.

    Plain floats (no numpy on 2-vectors: 5x cheaper, the same values as the kinematics of
    :mod:`tplat_sensing.models.tplatform` to rounding; ``tests/test_markers.py``).
    """
    qx, qy, alpha = (float(v) for v in q)
    st = STYLES.get(ns, STYLES["estimate"])
    c, s = math.cos(alpha), math.sin(alpha)
    cx, cy = qx, p.l_b + p.b_top / 2 + qy  # the plate's centre of mass, (4.3)
    rot = lambda x, y: (cx + c * x - s * y, cy + s * x + c * y)  # noqa: E731 - c + R(alpha) (x, y), (4.2)
    upper = (rot(-p.w_1, p.b_top / 2 - p.v_1), rot(p.w_2, p.b_top / 2 - p.v_2))  # (4.4)-(4.6)
    lower = ((-p.a_1, p.b_1), (p.a_2, p.b_2))
    tip_x, tip_y = rot(0.0, -p.b_top / 2)
    slope = -math.tan(alpha)  # dx/dy of the backbone at the plate (its tangent turned by alpha)
    backbone = [
        (tip_x * hd + tip_y * slope * hs, t * tip_y, 0.0) for t, hd, hs in zip(_T, _H_DISP, _H_SLOPE, strict=True)
    ]
    out = [Marker(ns, 0, LINE_STRIP, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0015, 0.0, 0.0), st.backbone, backbone)]
    clamps: list[tuple[float, float, float]] = []
    for j in range(2):
        (lx, ly), (ux, uy) = lower[j], upper[j]
        ex, ey = ux - lx, uy - ly
        dist = math.hypot(ex, ey)
        lcr = p.l_cr1 if j == 0 else p.l_cr2
        nx, ny = ex / max(dist, 1e-12), ey / max(dist, 1e-12)
        l_de = max(dist - 2 * lcr, 1e-6)  # (4.7)
        diameter = 2 * p.R_o[j] * math.sqrt(p.L_1[j] / l_de)
        m = lcr + l_de / 2
        out.append(Marker(ns, 1 + j, CYLINDER, (lx + nx * m, ly + ny * m, 0.0), _z_to(ex, ey), (diameter, diameter, l_de),
                          st.dea))  # fmt: skip
        clamps += [
            (lx, ly, 0.0),
            (lx + nx * lcr, ly + ny * lcr, 0.0),
            (ux - nx * lcr, uy - ny * lcr, 0.0),
            (ux, uy, 0.0),
        ]
    out.append(Marker(ns, 3, LINE_LIST, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.002, 0.0, 0.0), st.clamp, clamps))
    width = 2 * max(abs(p.w_1), abs(p.w_2)) + 0.004
    out.append(Marker(ns, 4, CUBE, (cx, cy, 0.0), _yaw_quaternion(alpha), (width, max(p.b_top, 0.001), 0.02), st.plate))
    return out


# ---- CDR (XCDR1, little endian), as rclpy serializes visualization_msgs/MarkerArray
class _Buf:
    def __init__(self) -> None:
        self.b = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        rem = (len(self.b) - 4) % n
        if rem:
            self.b.extend(b"\x00" * (n - rem))

    def pack(self, align: int, fmt: str, *v: object) -> None:
        self.align(align)
        self.b.extend(struct.pack("<" + fmt, *v))

    def string(self, s: str) -> None:
        raw = s.encode()
        self.pack(4, "I", len(raw) + 1)
        self.b.extend(raw + b"\x00")

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.pack(4, "iI", sec, nsec)
        self.string(frame_id)


def encode_marker_array(markers: list[Marker], stamp_ns: int, frame_id: str = "base_link") -> bytes:
    """Serialized visualization_msgs/MarkerArray of ``markers``, each stamped ``stamp_ns`` in ``frame_id``."""
    w = _Buf()
    w.pack(4, "I", len(markers))
    for m in markers:
        w.header(stamp_ns, frame_id)
        w.string(m.ns)
        w.pack(4, "iii", m.id, m.type, 0)  # action ADD
        w.pack(8, "7d", *m.position, *m.orientation)
        w.pack(8, "3d", *m.scale)
        w.pack(4, "4f", *m.color)
        w.pack(4, "iI", 0, 0)  # lifetime 0: until replaced
        w.b.append(0)  # frame_locked
        w.pack(4, "I", len(m.points))
        if m.points:  # consecutive Points stay 8-aligned: one pack for all of them
            w.pack(8, f"{3 * len(m.points)}d", *(v for pt in m.points for v in pt))
        w.pack(4, "I", 0)  # colors
        w.string("")  # texture_resource
        w.header(0, "")  # texture (sensor_msgs/CompressedImage): header, format, data
        w.string("")
        w.pack(4, "I", 0)
        w.pack(4, "I", 0)  # uv_coordinates
        w.string("")  # text
        w.string("")  # mesh_resource
        w.string("")  # mesh_file (visualization_msgs/MeshFile): filename, data
        w.pack(4, "I", 0)
        w.b.append(0)  # mesh_use_embedded_materials
    return bytes(w.b)


class _Reader:
    def __init__(self, data: bytes | memoryview) -> None:
        self.d, self.i = memoryview(data), 4

    def unpack(self, align: int, fmt: str) -> tuple:
        self.i += (-(self.i - 4)) % align
        size = struct.calcsize("<" + fmt)
        if self.i + size > len(self.d):
            raise ValueError("MarkerArray payload is truncated")
        v = struct.unpack_from("<" + fmt, self.d, self.i)
        self.i += size
        return v

    def string(self) -> str:
        (n,) = self.unpack(4, "I")
        if n == 0 or self.i + n > len(self.d):
            raise ValueError("MarkerArray payload has a bad string length")
        s = bytes(self.d[self.i : self.i + n - 1]).decode()
        self.i += n
        return s

    def skip_seq(self, align: int, item: str) -> None:
        (n,) = self.unpack(4, "I")
        for _ in range(n):
            self.unpack(align, item)


def decode_marker_array(data: bytes | memoryview) -> tuple[int, str, list[Marker]]:
    """(stamp_ns, frame_id, markers) of a serialized MarkerArray (the first marker's header; any writer's
    bytes). Textures, UVs, meshes and per-point colors are skipped; raises ValueError on a malformed payload."""
    r = _Reader(data)
    (n,) = r.unpack(4, "I")
    stamp, frame, out = 0, "", []
    for k in range(n):
        sec, nsec = r.unpack(4, "iI")
        fid = r.string()
        if k == 0:
            stamp, frame = sec * 1_000_000_000 + nsec, fid
        ns = r.string()
        mid, mtype, _action = r.unpack(4, "iii")
        pose = r.unpack(8, "7d")
        scale = r.unpack(8, "3d")
        color = r.unpack(4, "4f")
        r.unpack(4, "iI")  # lifetime
        r.unpack(1, "B")  # frame_locked
        (npts,) = r.unpack(4, "I")
        points = [r.unpack(8, "3d") for _ in range(npts)]
        r.skip_seq(4, "4f")  # colors
        r.string()  # texture_resource
        r.unpack(4, "iI")  # texture: header, format, data
        r.string()
        r.string()
        r.skip_seq(1, "B")
        r.skip_seq(4, "2f")  # uv_coordinates
        r.string()  # text
        r.string()  # mesh_resource
        r.string()  # mesh_file: filename, data
        r.skip_seq(1, "B")
        r.unpack(1, "B")  # mesh_use_embedded_materials
        out.append(Marker(ns, mid, mtype, pose[:3], pose[3:], scale, color, points))
    return stamp, frame, out


class RateLimit:
    """Passes a stamp when at least 1 / ``rate_hz`` has gone by since the last one it passed."""

    def __init__(self, rate_hz: float = MAX_RATE_HZ) -> None:
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"marker rate must be in (0, {MAX_RATE_HZ:g}] Hz, got {rate_hz}")
        self.period_ns = int(math.ceil(1e9 / rate_hz))
        self.last: int | None = None

    def __call__(self, stamp_ns: int) -> bool:
        if self.last is not None and stamp_ns - self.last < self.period_ns:
            return False
        self.last = int(stamp_ns)
        return True


class MarkerStream:
    """One namespace's platform markers, at most ``rate_hz`` on the stamps: what the nodes and ``replay --out`` publish.

    ``due(stamp_ns)`` takes the rate slot (check it before decoding a pose); ``encode(stamp_ns, q)``
    is the serialized MarkerArray of the platform at q, stamped ``stamp_ns`` in ``frame_id``.
    """

    def __init__(self, params: TPlatformParams, ns: str, frame_id: str = "base_link",
                 rate_hz: float = MAX_RATE_HZ) -> None:  # fmt: skip
        self.params, self.ns, self.frame_id = params, ns, frame_id
        self.due = RateLimit(rate_hz)

    def encode(self, stamp_ns: int, q: ArrayLike) -> bytes:
        return encode_marker_array(platform_markers(q, self.params, self.ns), stamp_ns, self.frame_id)

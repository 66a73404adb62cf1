"""The platform markers: drawn from the kinematics (4.2)-(4.7), rate-limited, CDR as rosbag2 stores it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tplat_sensing.markers import CYLINDER, RateLimit, encode_marker_array, platform_markers
from tplat_sensing.models.tplatform import dea_lengths, pivot_vectors
from tplat_sensing.params import load_params


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0), (-0.0098, -0.0004, 0.37), (0.004, 0.0002, -0.2)])
def test_markers_follow_the_kinematics(q):
    p = load_params("genb")
    ms = platform_markers(q, p)
    assert [m.id for m in ms] == [0, 1, 2, 3, 4] and {m.ns for m in ms} == {"estimate"}
    backbone, dea1, dea2, clamps, plate = ms
    # the DEAs' cylinders are the effective lengths (4.7), and the clamps join them to the pivots (4.4)-(4.6)
    assert [dea1.scale[2], dea2.scale[2]] == pytest.approx(list(dea_lengths(q, p)), abs=1e-12)
    e = pivot_vectors(q, p)
    for j in range(2):
        lower, upper = np.array(clamps.points[4 * j][:2]), np.array(clamps.points[4 * j + 3][:2])
        assert upper - lower == pytest.approx(e[j], abs=1e-12)
    # the cylinders lie along their pivot vectors: z axis turned by the quaternion
    for m, ej in ((dea1, e[0]), (dea2, e[1])):
        x, y, z, w = m.orientation
        axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        assert axis[:2] == pytest.approx(ej / np.linalg.norm(ej), abs=1e-12) and abs(axis[2]) < 1e-12
        assert m.type == CYLINDER
    # the backbone leaves the clamp vertically and meets the plate's lower edge with the plate's slope
    pts = np.array(backbone.points)[:, :2]
    assert pts[0] == pytest.approx([0.0, 0.0])
    assert abs(pts[1, 0] - pts[0, 0]) < 0.02 * abs(pts[1, 1] - pts[0, 1])  # vertical to O(1/16) at the clamp
    c, s = math.cos(q[2]), math.sin(q[2])
    com = np.array([q[0], p.l_b + p.b_top / 2 + q[1]])
    assert pts[-1] == pytest.approx(com + np.array([s, -c]) * p.b_top / 2, abs=1e-12)
    d = pts[-1] - pts[-2]
    assert math.atan2(-d[0], d[1]) == pytest.approx(q[2], abs=0.02)  # the tangent turned by alpha
    assert plate.position[:2] == pytest.approx(tuple(com)) and 2 * math.atan2(
        plate.orientation[2], plate.orientation[3]
    ) == pytest.approx(q[2])


def test_rate_limit_keeps_at_most_30_hz():
    lim = RateLimit(30.0)
    stamps = np.arange(0, 3_000_000_000, 1_000_000)  # 3 s of 1 kHz poses
    passed = [int(t) for t in stamps if lim(int(t))]
    assert 85 <= len(passed) <= 90 and min(np.diff(passed)) >= 1e9 / 30  # never faster than 30 Hz
    with pytest.raises(ValueError):
        RateLimit(60.0)


def test_encoding_layout():
    ms = platform_markers((0.0, 0.0, 0.1), load_params("genb"))
    data = encode_marker_array(ms, 1_767_225_600_123_456_789)
    assert data[:4] == b"\x00\x01\x00\x00" and int.from_bytes(data[4:8], "little") == 5
    assert encode_marker_array([], 0) == b"\x00\x01\x00\x00\x00\x00\x00\x00"


def test_decode_is_the_inverse_of_encode():
    from tplat_sensing.markers import decode_marker_array

    ms = platform_markers((0.003, -0.0001, 0.25), load_params("genb"), ns="camera")
    stamp, frame, back = decode_marker_array(encode_marker_array(ms, 1_767_225_600_000_000_123, "tplat1/base_link"))
    assert (stamp, frame) == (1_767_225_600_000_000_123, "tplat1/base_link")
    for a, b in zip(ms, back, strict=True):
        assert (a.ns, a.id, a.type) == (b.ns, b.id, b.type) and a.scale == b.scale and a.position == b.position
        assert a.points == [tuple(p) for p in b.points] and np.allclose(a.color, b.color, atol=1e-7)
    with pytest.raises(ValueError):
        decode_marker_array(encode_marker_array(ms, 0)[:-7])

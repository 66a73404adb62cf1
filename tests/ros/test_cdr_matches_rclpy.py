"""tplat's ROS-free CDR codec and rclpy agree on every recorded type, both ways."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String

from tplat_msgs.msg import AmplifierBlock, ControllerState, EstimatorHealth, PlantState, TrackedLengths, VoltageCommand
from tplat_sensing.bag import cdr

pytestmark = pytest.mark.ros
RNG = np.random.default_rng(3)


def _header(m, stamp_ns=1_767_225_600_123_456_789, frame="tplat1/base_link"):
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    m.header.frame_id = frame
    return {"stamp_ns": stamp_ns, "frame_id": frame}


def cases():
    m = AmplifierBlock()
    h = _header(m)
    v, i = RNG.normal(size=40).astype(np.float32) * 1000, RNG.normal(size=40).astype(np.float32) * 1e-3
    m.sequence, m.sample_rate, m.num_channels, m.samples_per_channel = 2**33 + 1, 10000.0, 2, 20
    m.voltage, m.current, m.status = v.tolist(), i.tolist(), [1, 24]
    yield "tplat_msgs/msg/AmplifierBlock", m, {"header": h, "sequence": 2**33 + 1, "sample_rate": 1e4, "num_channels": 2,
                                               "samples_per_channel": 20, "voltage": v, "current": i, "status": [1, 24]}  # fmt: skip
    m = VoltageCommand()
    h = _header(m, frame="")
    m.voltage = [2999.5, 12.25]
    yield "tplat_msgs/msg/VoltageCommand", m, {"header": h, "voltage": [2999.5, 12.25]}
    m = TrackedLengths()
    h = _header(m)
    m.pivot_distance, m.stddev = [0.0433, 0.0445], 2.8e-5
    yield "tplat_msgs/msg/TrackedLengths", m, {"header": h, "pivot_distance": [0.0433, 0.0445], "stddev": 2.8e-5}
    m = PlantState()
    h = _header(m)
    vals = {k: RNG.normal(size=n) for k, n in (("q", 3), ("q_dot", 3), ("dea_length", 2), ("capacitance", 2),
                                               ("actuation_voltage", 2), ("external_force", 3))}  # fmt: skip
    for k, val in vals.items():
        setattr(m, k, val.tolist())
    yield "tplat_msgs/msg/PlantState", m, {"header": h, **vals}
    m = PoseWithCovarianceStamped()
    h = _header(m)
    cov = RNG.normal(size=36)
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = 1.0, -2.0, 0.5
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = 0.2, 0.98
    m.pose.covariance = cov.tolist()
    yield "geometry_msgs/msg/PoseWithCovarianceStamped", m, {"header": h, "position": [1.0, -2.0, 0.5],
                                                               "orientation": [0.0, 0.0, 0.2, 0.98], "covariance": cov}  # fmt: skip
    m = EstimatorHealth()
    h = _header(m)
    m.nis, m.resets, m.updates = 3.25, 2, 4_000_000_000
    yield "tplat_msgs/msg/EstimatorHealth", m, {"header": h, "nis": 3.25, "resets": 2, "updates": 4_000_000_000}
    m = ControllerState()
    h = _header(m, frame="")
    vals = {"mode": "capture", "well": -1, "target_well": 1, "alpha_reference": 0.36, "alpha_error": -2e-3,
            "delta_v": -2999.5, "saturated": True, "switch_impossible": False, "attempts": 3, "stop_reason": "x"}  # fmt: skip
    for k, val in vals.items():
        setattr(m, k, val)
    yield "tplat_msgs/msg/ControllerState", m, {"header": h, **vals}
    m = String(data='{"plant_seed": 1}')
    yield "std_msgs/msg/String", m, {"data": '{"plant_seed": 1}'}


def _same(a, b):
    if isinstance(b, dict):
        return all(_same(a[k], b[k]) for k in b)
    if isinstance(b, str):
        return a == b
    return np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=0, atol=0)


@pytest.mark.parametrize(("msgtype", "ros_msg", "plain"), list(cases()), ids=lambda x: x if isinstance(x, str) else "")
def test_both_directions(msgtype, ros_msg, plain):
    ours = cdr.encode(msgtype, plain)
    theirs = serialize_message(ros_msg)
    assert len(ours) == len(theirs)  # same layout; padding bytes are unspecified in CDR
    assert deserialize_message(ours, type(ros_msg)) == ros_msg
    assert _same(cdr.decode(msgtype, theirs), plain)


@pytest.mark.parametrize("ns, q", [("estimate", (-0.0098, -0.0004, 0.37)), ("camera", (0.004, 0.0, -0.2))])
def test_marker_array_bytes_equal_rclpy(ns, q):
    """tplat_sensing.markers writes the layout rclpy serializes for the same visualization_msgs/MarkerArray."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    from tplat_sensing.markers import encode_marker_array, platform_markers
    from tplat_sensing.params import load_params

    ours = platform_markers(q, load_params("genb"), ns=ns)
    stamp = 1_767_225_600_123_456_789
    arr = MarkerArray()
    for m in ours:
        r = Marker()
        _header(r, stamp, "base_link")
        r.ns, r.id, r.type, r.action = m.ns, m.id, m.type, Marker.ADD
        (r.pose.position.x, r.pose.position.y, r.pose.position.z) = m.position
        (r.pose.orientation.x, r.pose.orientation.y, r.pose.orientation.z, r.pose.orientation.w) = m.orientation
        r.scale.x, r.scale.y, r.scale.z = m.scale
        r.color.r, r.color.g, r.color.b, r.color.a = (float(np.float32(c)) for c in m.color)  # float32 on the wire
        r.points = [Point(x=x, y=y, z=z) for x, y, z in m.points]
        arr.markers.append(r)
    data = encode_marker_array(ours, stamp, "base_link")
    assert len(data) == len(serialize_message(arr))  # same layout; padding bytes are unspecified in CDR
    assert deserialize_message(data, MarkerArray) == arr  # every field, exactly

"""Helper process for test_msgs_two_process: publishes or receives each tplat_msgs message.

usage: msg_peer.py pub|sub
The publisher sends fixed AmplifierBlock and VoltageCommand messages until killed;
the subscriber prints one JSON line with the fields it received, then exits.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.qos import qos_profile_sensor_data

from tplat_msgs.msg import (
    AmplifierBlock,
    ControllerState,
    DeaEstimate,
    EstimatorHealth,
    PlantState,
    TrackedLengths,
    VoltageCommand,
)


def make_block() -> AmplifierBlock:
    m = AmplifierBlock()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345
    m.header.frame_id = "tplat"
    m.sequence = 2**40 + 7
    m.sample_rate = 10000.0
    m.num_channels = 2
    m.samples_per_channel = 3
    m.voltage = [1.0, 2.0, 3.0, 4.0, 5.0, 6.5]
    m.current = [1e-4, -2e-4, 3e-4, 0.0, 5e-6, -6e-6]
    m.status = [AmplifierBlock.STATUS_CLAMPED, AmplifierBlock.STATUS_INJECTION_OFF | AmplifierBlock.STATUS_SATURATED]
    return m


def make_command() -> VoltageCommand:
    m = VoltageCommand()
    m.header.stamp.sec = 99
    m.voltage = [2500.0, 0.0]
    return m


def make_lengths() -> TrackedLengths:
    m = TrackedLengths()
    m.header.stamp.sec = 7
    m.pivot_distance = [0.0433, 0.0451]
    m.stddev = 2.8e-5
    return m


def make_state() -> PlantState:
    m = PlantState()
    m.header.stamp.sec = 8
    m.q, m.q_dot = [0.001, -0.002, 0.3], [0.01, 0.0, -0.5]
    m.dea_length, m.capacitance = [0.0379, 0.0393], [1.7e-9, 1.76e-9]
    m.actuation_voltage, m.external_force = [2500.0, 0.0], [0.1, 0.0, 0.0]
    return m


def make_estimate() -> DeaEstimate:
    m = DeaEstimate()
    m.header.stamp.sec = 9
    m.length, m.capacitance, m.resistance = [0.038, 0.039], [1.7e-9, 1.8e-9], [2000.0, 2001.0]
    m.actuation_voltage, m.excitation, m.covariance_trace = [10.0, 20.0], [4e-4, 5e-4], [1e9, 2e9]
    m.health = [DeaEstimate.HEALTH_LOW_EXCITATION, DeaEstimate.HEALTH_OK]
    m.skipped_samples, m.lost_blocks = 3, 2**35
    return m


def make_health() -> EstimatorHealth:
    m = EstimatorHealth()
    m.header.stamp.sec = 10
    m.nis, m.resets, m.updates = 2.5, 1, 2**31 + 5
    return m


def make_controller_state() -> ControllerState:
    m = ControllerState()
    m.header.stamp.sec = 11
    m.mode, m.well, m.target_well, m.alpha_reference, m.alpha_error = "capture", -1, 1, 0.36, -0.002
    m.delta_v, m.saturated, m.switch_impossible, m.attempts, m.stop_reason = -2999.0, True, False, 2, "none"
    return m


EXTRA = {
    "lengths": (TrackedLengths, make_lengths),
    "state": (PlantState, make_state),
    "estimate": (DeaEstimate, make_estimate),
    "health": (EstimatorHealth, make_health),
    "controller": (ControllerState, make_controller_state),
}


def main() -> int:
    role = sys.argv[1]
    rclpy.init()
    node = rclpy.create_node(f"tplat_msg_{role}")
    if role == "pub":
        pub_b = node.create_publisher(AmplifierBlock, "amplifier/samples", qos_profile_sensor_data)
        pub_c = node.create_publisher(VoltageCommand, "voltage_command", 10)
        extra = {k: (node.create_publisher(t, f"test/{k}", 10), make) for k, (t, make) in EXTRA.items()}
        try:
            while rclpy.ok():
                pub_b.publish(make_block())
                pub_c.publish(make_command())
                for pub, make in extra.values():
                    pub.publish(make())
                rclpy.spin_once(node, timeout_sec=0.05)
        except KeyboardInterrupt:
            pass
        return 0
    got: dict[str, dict] = {}

    def on_block(m: AmplifierBlock) -> None:
        got["block"] = {
            "stamp": [m.header.stamp.sec, m.header.stamp.nanosec], "frame_id": m.header.frame_id,
            "sequence": m.sequence, "sample_rate": m.sample_rate, "num_channels": m.num_channels,
            "samples_per_channel": m.samples_per_channel, "voltage": [float(v) for v in m.voltage],
            "current": [float(c) for c in m.current], "status": [int(s) for s in m.status],
        }  # fmt: skip

    def on_command(m: VoltageCommand) -> None:
        got["command"] = {"stamp": m.header.stamp.sec, "voltage": [float(v) for v in m.voltage]}

    node.create_subscription(AmplifierBlock, "amplifier/samples", on_block, qos_profile_sensor_data)
    node.create_subscription(VoltageCommand, "voltage_command", on_command, 10)

    def on_extra(key: str, m: object) -> None:
        fields = {f: getattr(m, f) for f in m.get_fields_and_field_types() if f != "header"}
        got[key] = {f: (v.tolist() if hasattr(v, "tolist") else v) for f, v in fields.items()}
        got[key]["stamp"] = m.header.stamp.sec

    for key, (t, _make) in EXTRA.items():
        node.create_subscription(t, f"test/{key}", lambda m, k=key: on_extra(k, m), 10)
    deadline = time.monotonic() + 20.0
    while len(got) < 2 + len(EXTRA) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps(got), flush=True)
    return 0 if len(got) == 2 + len(EXTRA) else 1


if __name__ == "__main__":
    sys.exit(main())

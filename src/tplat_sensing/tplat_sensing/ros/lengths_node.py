"""Lengths node: actuator-level self-sensing (thesis sec. 5.1.1) of one T-Platform.

Subscribes ``amplifier/samples`` (tplat_msgs/AmplifierBlock, sensor-data QoS) and
publishes ``dea/estimates`` (tplat_msgs/DeaEstimate): per DEA the length,
capacitance, series resistance, actuation voltage and health, once per
injection period (1 kHz by default, ``output_decimation`` = 1), each stamped
with the time of the last sample it describes. Lost blocks (sequence gaps) are
counted in every message and logged at most once per second.

The work is :class:`tplat_sensing.estimators.actuator.ActuatorEstimator`, the
same code ``tplat replay --stage lengths`` runs.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from tplat_msgs.msg import AmplifierBlock, DeaEstimate
from tplat_sensing.bag import cdr
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.capacitance_rls import RlsConfig
from tplat_sensing.estimators.length_map import (
    PhysicsLengthMap,
    length_map_from_calibration,
    load_calibration,
)
from tplat_sensing.params import load_params
from tplat_sensing.ros.spin import run_node


class LengthsNode(Node):
    def __init__(self) -> None:
        super().__init__("lengths")
        d = lambda text: ParameterDescriptor(description=text)  # noqa: E731
        self.declare_parameter("params", "genb", d("nominal parameter set (gena, genb or a YAML file)"))
        self.declare_parameter("calib", "", d("calibration YAML; empty = the committed reference-robot calibration"))
        self.declare_parameter("physics_map", False, d("use the uncalibrated SU length map (3.57)"))
        self.declare_parameter(
            "forgetting", RlsConfig.forgetting, d("RLS forgetting factor lambda (memory 1/(1-lambda) samples)")
        )
        self.declare_parameter(
            "min_excitation", RlsConfig.min_excitation, d("[A] RMS current difference below which updates freeze")
        )
        self.declare_parameter("output_decimation", 1, d("publish every n-th injection period (1 = 1 kHz)"))
        self.declare_parameter("frame_id", "base_link", d("frame id of the output header"))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        params = load_params(gp("params"))
        lmap = PhysicsLengthMap.from_params(params) if gp("physics_map") else length_map_from_calibration(
            load_calibration(gp("calib") or None), params)  # fmt: skip
        cfg = RlsConfig(forgetting=float(gp("forgetting")), min_excitation=float(gp("min_excitation")))
        self.estimator = ActuatorEstimator(lmap, cfg)
        ActuatorEstimator(lmap, cfg).process(
            0, 0, np.zeros((2, 20)), np.zeros((2, 20))
        )  # load the kernel before data arrives
        self.decimation = max(1, int(gp("output_decimation")))
        self.frame_id = gp("frame_id")
        self.count = 0
        self._last_gap_log = 0.0
        self._logged_lost = 0
        self.pub = self.create_publisher(DeaEstimate, "dea/estimates", 200)
        # best effort like the publisher, but a 400 ms queue: a scheduling stall must not drop blocks
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(AmplifierBlock, "amplifier/samples", self._on_block, qos, raw=True)
        self.get_logger().info(f"length map: {lmap.kind}; RLS lambda {cfg.forgetting}")

    def _on_block(self, data: bytes) -> None:
        try:
            m = cdr.decode("tplat_msgs/msg/AmplifierBlock", data)
        except cdr.CdrError as exc:
            self.get_logger().warning(f"undecodable amplifier block skipped: {exc}")
            return
        n = int(m["samples_per_channel"])
        if m["voltage"].size != 2 * n or m["current"].size != 2 * n:
            self.get_logger().warning("amplifier block with inconsistent array sizes skipped")
            return
        out = self.estimator.process(int(m["sequence"]), int(m["header"]["stamp_ns"]),
                                     m["voltage"].reshape(2, n).astype(np.float64), m["current"].reshape(2, n).astype(np.float64),
                                     m["status"] if m["status"].size == 2 else None)  # fmt: skip
        if out.lost_blocks > self._logged_lost and time.monotonic() - self._last_gap_log > 1.0:
            self.get_logger().warning(f"{out.lost_blocks - self._logged_lost} amplifier block(s) lost (sequence gap); "
                                      f"{out.lost_blocks} in total")  # fmt: skip
            self._logged_lost = out.lost_blocks
            self._last_gap_log = time.monotonic()
        for r in range(len(out)):
            self.count += 1
            if self.count % self.decimation:
                continue
            msg = {"header": {"stamp_ns": int(out.stamp_ns[r]), "frame_id": self.frame_id},
                   "length": np.nan_to_num(out.length[r]), "capacitance": out.capacitance[r], "resistance": out.resistance[r],
                   "actuation_voltage": out.actuation_voltage[r], "excitation": out.excitation[r],
                   "covariance_trace": out.covariance_trace[r], "health": out.health[r],
                   "skipped_samples": int(out.skipped[r]), "lost_blocks": int(out.lost_blocks)}  # fmt: skip
            self.pub.publish(cdr.encode("tplat_msgs/msg/DeaEstimate", msg))


def main(args: list[str] | None = None) -> int:
    return run_node(LengthsNode, "lengths", args)


if __name__ == "__main__":
    sys.exit(main())

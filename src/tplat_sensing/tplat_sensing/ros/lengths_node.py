"""Lengths node: actuator-level self-sensing (thesis sec. 5.1.1) of one T-Platform.

Subscribes ``amplifier/samples`` (tplat_msgs/AmplifierBlock, sensor-data QoS) and
publishes ``dea/estimates`` (tplat_msgs/DeaEstimate): per DEA the length,
capacitance, series resistance, actuation voltage and health, once per
injection period (1 kHz by default, ``output_decimation`` = 1), each stamped
with the time of the last sample it describes. Lost blocks (sequence gaps) are
counted in every message and logged at most once per second. ``/diagnostics`` (1 Hz): the
stage's status (:func:`tplat_sensing.diagnostics.actuator_status`: blocks, lost blocks,
health bits, CPU).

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
from tplat_sensing.diagnostics import CpuShare, actuator_status
from tplat_sensing.ros.diagnostics_pub import DiagnosticsPublisher
from tplat_sensing.ros.spin import run_node
from tplat_sensing.ros.stages import (
    actuator_stage,
    dea_estimate_cdr,
    declare_actuator_parameters,
    declare_common,
    decode_block,
    load_calibration,
    quiet_pub,
    quiet_sub,
)

#: best effort (it matches any publisher: the hardware node's reliable one, or a bag played with the
#: sensor-data QoS it records), with a 2 s queue (1000 blocks of 2 ms, under 1 MB): a scheduling
#: stall must not drop blocks. The callbacks themselves never stall: the stages load every kernel
#: before the subscription exists (``warm_up``).
#: history of the 1 kHz streams the nodes publish reliably (dea/estimates, pose/odometry): 2 s, so that
#: a subscriber that stalls (the recorder among five other processes on two cores) gets every message
#: resent; a history of 50 (50 ms) lost most of a pose stream once
STREAM_HISTORY = 2000
BLOCK_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


class LostBlockLog:
    """Logs sequence gaps at most once per second."""

    def __init__(self, node: Node) -> None:
        self.node, self.logged, self.last = node, 0, 0.0

    def __call__(self, lost_blocks: int) -> None:
        if lost_blocks > self.logged and time.monotonic() - self.last > 1.0:
            self.node.get_logger().warning(f"{lost_blocks - self.logged} amplifier block(s) lost (sequence gap); "
                                           f"{lost_blocks} in total")  # fmt: skip
            self.logged, self.last = lost_blocks, time.monotonic()


class LengthsNode(Node):
    def __init__(self) -> None:
        super().__init__("lengths")
        declare_common(self)
        declare_actuator_parameters(self)
        d = lambda text: ParameterDescriptor(description=text)  # noqa: E731
        self.declare_parameter("output_decimation", 1, d("publish every n-th injection period (1 = 1 kHz)"))
        self.declare_parameter("frame_id", "base_link", d("frame id of the output header"))
        self.estimator = actuator_stage(self, load_calibration(self))
        self.decimation = max(1, int(self.get_parameter("output_decimation").value))
        self.frame_id = self.get_parameter("frame_id").value
        self.count = 0
        self.log_lost = LostBlockLog(self)
        self.pub = self.create_publisher(DeaEstimate, "dea/estimates", STREAM_HISTORY, event_callbacks=quiet_pub())
        self.diag = DiagnosticsPublisher(self, event_callbacks=quiet_pub())
        self._period = {"blocks": 0, "health_bits": 0}
        self.lost, self._lost_reported = 0, 0
        self.cpu_share = CpuShare()
        self.create_timer(1.0, self._diagnostics)
        self.create_subscription(
            AmplifierBlock, "amplifier/samples", self._on_block, BLOCK_QOS, raw=True, event_callbacks=quiet_sub()
        )

    def _on_block(self, data: bytes) -> None:
        try:
            block = decode_block(data)
        except cdr.CdrError as exc:
            self.get_logger().warning(f"undecodable amplifier block skipped: {exc}")
            return
        out = self.estimator.process(*block)
        self.log_lost(out.lost_blocks)
        self.lost = int(out.lost_blocks)
        self._period["blocks"] += 1
        if len(out):
            self._period["health_bits"] |= int(np.bitwise_or.reduce(out.health, axis=None))
        for r in range(len(out)):
            self.count += 1
            if self.count % self.decimation == 0:
                self.pub.publish(dea_estimate_cdr(out, r, self.frame_id))

    def _diagnostics(self) -> None:
        """/diagnostics: the actuator stage over the last second (tplat_sensing.diagnostics.actuator_status)."""
        period, self._period = self._period, {"blocks": 0, "health_bits": 0}
        share, seconds = self.cpu_share()
        fields = {**period, "lost_blocks": self.lost - self._lost_reported, "lost_blocks_total": self.lost,
                  "cpu_share": share}  # fmt: skip
        self._lost_reported = self.lost
        self.diag.publish([actuator_status(fields, name=self.diag.name("lengths"), hardware_id=self.diag.hardware_id,
                                           period_blocks=int(seconds * 500))])  # fmt: skip


def main(args: list[str] | None = None) -> int:
    return run_node(LengthsNode, "lengths", args)


if __name__ == "__main__":
    sys.exit(main())

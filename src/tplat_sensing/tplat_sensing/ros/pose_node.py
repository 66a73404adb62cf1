"""Pose node: system-level self-sensing (thesis sec. 5.1.2) of one T-Platform, for controllers.

Subscribes ``dea/estimates`` (tplat_msgs/DeaEstimate, from the lengths node) and
publishes per update:

* ``pose/odometry`` (nav_msgs/Odometry): the top plate in ``base_link`` (REP 103/105:
  the thesis' plane is the x-y plane, alpha the yaw about z). child_frame_id
  ``top_plate``. Pose and twist with the EKF covariance; unobserved entries are zero.
* ``markers`` (visualization_msgs/MarkerArray, 30 Hz): the platform at the estimate (namespace
  ``estimate``; ``estimate_ekf3`` for a node named pose_ekf3);
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): the pose stage's status, as the sensing
  node's (:func:`tplat_sensing.diagnostics.pose_status`);
* ``pose/diagnostics`` (std_msgs/String, JSON, 10 Hz): smallest eigenvalue of P, last
  NIS, resets, rejected (out-of-order) measurements.

Service ``pose/reset`` (std_srvs/Trigger) restarts the filter at the model's
equilibrium. The filter is :class:`tplat_sensing.estimators.pose.StreamingEkf`.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from tplat_msgs.msg import DeaEstimate
from tplat_sensing.bag import cdr
from tplat_sensing.diagnostics import CpuShare, pose_status
from tplat_sensing.markers import MarkerStream
from tplat_sensing.ros.diagnostics_pub import DiagnosticsPublisher
from tplat_sensing.ros.lengths_node import STREAM_HISTORY
from tplat_sensing.ros.spin import run_node
from tplat_sensing.ros.stages import (
    DEA_ESTIMATE,
    MARKER_HISTORY,
    PoseStats,
    declare_common,
    declare_pose_parameters,
    load_calibration,
    pose_stage,
    pose_step_cdr,
    quiet_pub,
    quiet_sub,
)


def declare_pose_outputs(node: Node) -> tuple[str, str]:
    """Frames of the pose output (REP 105): fixed base and moving top plate."""
    d = lambda text: ParameterDescriptor(description=text)  # noqa: E731
    node.declare_parameter("frame_id", "base_link", d("fixed frame of the pose"))
    node.declare_parameter("child_frame_id", "top_plate", d("frame of the top plate"))
    return node.get_parameter("frame_id").value, node.get_parameter("child_frame_id").value


class PoseNode(Node):
    def __init__(self) -> None:
        super().__init__("pose")
        declare_common(self)
        declare_pose_parameters(self)
        self.frame_id, self.child_frame_id = declare_pose_outputs(self)
        self.ekf = pose_stage(self, load_calibration(self))
        self.pub = self.create_publisher(Odometry, "pose/odometry", STREAM_HISTORY, event_callbacks=quiet_pub())
        self.pub_diag = self.create_publisher(String, "pose/diagnostics", 10, event_callbacks=quiet_pub())
        self.pub_markers = self.create_publisher(MarkerArray, "markers", MARKER_HISTORY, event_callbacks=quiet_pub())
        self.markers = MarkerStream(self.ekf.params, self.get_name().replace("pose_", "estimate_").replace("pose", "estimate"),
                                    self.frame_id)  # fmt: skip
        # a 2 s queue (2000 estimates of under 200 B): a stall of the node (a cache load, both cores busy)
        # must not drop estimates; 0.2 s (the old depth) lost 60 % of a 1.5 s run once on a fresh clone
        self.create_subscription(DeaEstimate, "dea/estimates", self._on_estimate,
                                 QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE), raw=True,
                                 event_callbacks=quiet_sub())  # fmt: skip
        self.create_service(Trigger, "pose/reset", self._on_reset)
        self.create_timer(0.1, self._diagnostics)
        self.stats = PoseStats(self.ekf)
        self.diag = DiagnosticsPublisher(self, event_callbacks=quiet_pub())
        self.lost, self.latency_ms = 0, []
        self.cpu_share = CpuShare()
        self.create_timer(1.0, self._status)

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.ekf.reset()
        resp.success, resp.message = True, "EKF restarts at the model equilibrium with the next measurement"
        return resp

    def _on_estimate(self, data: bytes) -> None:
        try:
            m = cdr.decode(DEA_ESTIMATE, data)
        except cdr.CdrError as exc:
            self.get_logger().warning(f"undecodable DEA estimate skipped: {exc}")
            return
        stamp = int(m["header"]["stamp_ns"])
        odo, P, q = pose_step_cdr(self.ekf, stamp, m["length"], m["actuation_voltage"],
                                  bool(np.all(m["health"] == 0)), self.frame_id, self.child_frame_id)  # fmt: skip
        if odo is None:
            return
        self.stats.record(P)
        self.pub.publish(odo)
        if self.markers.due(stamp):
            self.pub_markers.publish(self.markers.encode(stamp, q))
        self.lost = int(m["lost_blocks"])
        self.latency_ms.append((time.time_ns() - stamp) / 1e6)

    def _diagnostics(self) -> None:
        self.pub_diag.publish(String(data=json.dumps(self.stats.fields())))

    def _status(self) -> None:
        """/diagnostics: the pose stage over the last second, as the sensing node's (diagnostics.pose_status)."""
        share, period = self.cpu_share()
        lat, self.latency_ms = self.latency_ms, []
        fields = self.stats.period_fields(self.lost, lat, share)
        self.diag.publish([pose_status(fields, name=self.diag.name("pose"), hardware_id=self.diag.hardware_id,
                                       period_blocks=int(period * 500))])  # fmt: skip


def main(args: list[str] | None = None) -> int:
    return run_node(PoseNode, "pose", args)


if __name__ == "__main__":
    sys.exit(main())

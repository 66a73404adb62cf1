"""Pose node: system-level self-sensing (thesis sec. 5.1.2) of one T-Platform, for controllers.

Subscribes ``dea/estimates`` (tplat_msgs/DeaEstimate, from the lengths node) and
publishes per update:

* ``pose/odometry`` (nav_msgs/Odometry): the top plate in ``base_link`` (REP 103/105:
  the thesis' plane is the x-y plane, alpha the yaw about z). child_frame_id
  ``top_plate``. Pose and twist with the EKF covariance; unobserved entries are zero.
* ``pose/diagnostics`` (std_msgs/String, JSON, 10 Hz): smallest eigenvalue of P, last
  NIS, resets, rejected (out-of-order) measurements.

Service ``pose/reset`` (std_srvs/Trigger) restarts the filter at the model's
equilibrium. The filter is :class:`tplat_sensing.estimators.pose.StreamingEkf`.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from tplat_msgs.msg import DeaEstimate
from tplat_sensing.bag import cdr
from tplat_sensing.estimators.length_map import load_calibration
from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf
from tplat_sensing.params import load_params
from tplat_sensing.replay import params_with_calibration
from tplat_sensing.ros.spin import run_node


class PoseNode(Node):
    def __init__(self) -> None:
        super().__init__("pose")
        d = lambda text: ParameterDescriptor(description=text)  # noqa: E731
        self.declare_parameter("estimator", "ekf2", d("ekf2 (reduced model 4.26) or ekf3 (full model 4.19)"))
        self.declare_parameter("integrator", "rk4", d("euler, rk4, rk45 or sdirk (stiff; for ekf3 at 1 kHz)"))
        self.declare_parameter("rate_hz", 1000.0, d("EKF integration rate [Hz]; sub-steps between measurements"))
        self.declare_parameter("gate", EkfConfig.gate, d("NIS gate of the measurement update"))
        self.declare_parameter("params", "genb", d("nominal parameter set"))
        self.declare_parameter("calib", "", d("calibration YAML (kinematics); empty = reference-robot calibration"))
        self.declare_parameter("frame_id", "base_link", d("fixed frame of the pose"))
        self.declare_parameter("child_frame_id", "top_plate", d("frame of the top plate"))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        cfg = EkfConfig(estimator=gp("estimator"), integrator=gp("integrator"), rate_hz=float(gp("rate_hz")),
                        gate=float(gp("gate")))  # fmt: skip
        params = params_with_calibration(load_params(gp("params")), load_calibration(gp("calib") or None))
        self.ekf = StreamingEkf(params, cfg)
        self.ekf.step(0, np.array([0.037, 0.039]), np.zeros(2))  # load the kernels before data arrives
        self.ekf.step(1_000_000, np.array([0.037, 0.039]), np.zeros(2))
        self.ekf = StreamingEkf(params, cfg)
        self.frame_id, self.child_frame_id = gp("frame_id"), gp("child_frame_id")
        self.pub = self.create_publisher(Odometry, "pose/odometry", 50)
        self.pub_diag = self.create_publisher(String, "pose/diagnostics", 10)
        self.create_subscription(DeaEstimate, "dea/estimates", self._on_estimate,
                                 QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE), raw=True)  # fmt: skip
        self.create_service(Trigger, "pose/reset", self._on_reset)
        self.create_timer(0.1, self._diagnostics)
        self.min_eig = math.nan
        self.count = 0

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.ekf.reset()
        resp.success, resp.message = True, "EKF restarts at the model equilibrium with the next measurement"
        return resp

    def _on_estimate(self, data: bytes) -> None:
        try:
            m = cdr.decode("tplat_msgs/msg/DeaEstimate", data)
        except cdr.CdrError as exc:
            self.get_logger().warning(f"undecodable DEA estimate skipped: {exc}")
            return
        valid = bool(np.all(m["health"] == 0))
        out = self.ekf.step(int(m["header"]["stamp_ns"]), m["length"], m["actuation_voltage"], valid)
        if out is None:
            return
        x, P = out
        q = self.ekf.pose(x)
        if not np.all(np.isfinite(q)):
            return
        self.count += 1
        if self.count % 100 == 0:
            self.min_eig = float(np.min(np.linalg.eigvalsh(P)))
        od = Odometry()
        od.header.stamp.sec, od.header.stamp.nanosec = divmod(int(m["header"]["stamp_ns"]), 1_000_000_000)
        od.header.frame_id = self.frame_id
        od.child_frame_id = self.child_frame_id
        od.pose.pose.position.x, od.pose.pose.position.y = float(q[0]), float(q[1])
        od.pose.pose.orientation.z, od.pose.pose.orientation.w = math.sin(q[2] / 2), math.cos(q[2] / 2)
        pc = np.zeros((6, 6))
        tc = np.zeros((6, 6))
        if self.ekf.cfg.estimator == "ekf2":  # state [q_x, alpha, q_x_dot, alpha_dot]
            idx = {0: 0, 5: 1}
            for a, i in idx.items():
                for b, j in idx.items():
                    pc[a, b] = P[i, j]
                    tc[a, b] = P[i + 2, j + 2]
            od.twist.twist.linear.x, od.twist.twist.angular.z = float(x[2]), float(x[3])
        else:  # [q_x, q_y, alpha, dq_x, dq_y, dalpha]
            idx = {0: 0, 1: 1, 5: 2}
            for a, i in idx.items():
                for b, j in idx.items():
                    pc[a, b] = P[i, j]
                    tc[a, b] = P[i + 3, j + 3]
            od.twist.twist.linear.x, od.twist.twist.linear.y, od.twist.twist.angular.z = (
                float(x[3]),
                float(x[4]),
                float(x[5]),
            )
        od.pose.covariance = pc.reshape(-1).tolist()
        od.twist.covariance = tc.reshape(-1).tolist()
        self.pub.publish(od)

    def _diagnostics(self) -> None:
        diag = {"min_p_eigenvalue": self.min_eig, "last_nis": self.ekf.last_nis, "resets": self.ekf.resets,
                "rejected_out_of_order": self.ekf.rejected_order, "updates": self.count}  # fmt: skip
        self.pub_diag.publish(String(data=json.dumps(diag)))


def main(args: list[str] | None = None) -> int:
    return run_node(PoseNode, "pose", args)


if __name__ == "__main__":
    sys.exit(main())

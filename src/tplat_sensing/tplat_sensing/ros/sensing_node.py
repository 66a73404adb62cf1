"""Sensing node: actuator- and system-level self-sensing of one T-Platform in one process.

What ``tplat run`` starts. It is the lengths node and the pose node in one
callback: each amplifier block goes through the RLS + length map (sec. 5.1.1), and
each 1 kHz length estimate straight into the EKF (sec. 5.1.2). It publishes

* ``dea/estimates`` (tplat_msgs/DeaEstimate), as the lengths node (``publish_estimates``);
* ``pose/odometry`` (nav_msgs/Odometry), as the pose node;
* ``markers`` (visualization_msgs/MarkerArray, 30 Hz): the platform drawn at the estimate
  (namespace ``estimate``; :mod:`tplat_sensing.markers`);
* ``pose/health`` (tplat_msgs/EstimatorHealth) with the last pose of each block, with
  ``publish_health`` (what the controller node needs: that update's NIS and the resets);
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): the pose stage's status with
  its level (:func:`tplat_sensing.diagnostics.pose_status`: P, NIS, resets, lost blocks,
  latency, CPU against documented thresholds);
* ``pose/diagnostics`` (std_msgs/String, JSON, 1 Hz): the pose node's fields plus
  the sample-to-pose latency (publish wall time - stamp of the last sample
  described) p50/p99/max over the last second, lost blocks, and the node's CPU
  share. With ``summary_file`` it writes whole-run figures at shutdown, including
  the node's own share of the latency (block callback start to pose published).

Service ``pose/reset`` as the pose node. Parameters: those of both nodes
(``config/sensing.yaml``). A managed node (:mod:`tplat_sensing.ros.managed`): configure loads the
calibration and warms both stages' kernels, activate starts the estimation, deactivate pauses it
(blocks that arrive meanwhile are counted and dropped; RLS and EKF keep their state). Skipping the message hop between the stages saves a
serialisation, a DDS transfer and an executor wake-up per estimate. That is most
of the chain's latency and CPU on a loaded machine.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from tplat_msgs.msg import AmplifierBlock, DeaEstimate, EstimatorHealth
from tplat_sensing.bag import cdr
from tplat_sensing.diagnostics import CpuShare, pose_status
from tplat_sensing.markers import MarkerStream
from tplat_sensing.ros.diagnostics_pub import DiagnosticsPublisher
from tplat_sensing.ros.lengths_node import BLOCK_QOS, STREAM_HISTORY, LostBlockLog
from tplat_sensing.ros.managed import ManagedNode
from tplat_sensing.ros.pose_node import declare_pose_outputs
from tplat_sensing.ros.spin import run_node
from tplat_sensing.ros.stages import (
    MARKER_HISTORY,
    LatencyHistogram,
    PoseStats,
    actuator_stage,
    dea_estimate_cdr,
    declare_actuator_parameters,
    declare_common,
    declare_pose_parameters,
    decode_block,
    load_calibration,
    pose_stage,
    pose_step_cdr,
    quiet_pub,
    quiet_sub,
)


class SensingNode(ManagedNode):
    def __init__(self) -> None:
        super().__init__("sensing")
        declare_common(self)
        declare_actuator_parameters(self)
        declare_pose_parameters(self)
        declare_pose_outputs(self)
        self.declare_parameter("publish_estimates", True,
                               ParameterDescriptor(description="also publish dea/estimates (the actuator stage)"))  # fmt: skip
        self.declare_parameter("publish_health", False,
                               ParameterDescriptor(description="also publish pose/health per pose (for the controller)"))  # fmt: skip
        self.declare_parameter("summary_file", "",
                               ParameterDescriptor(description="write a JSON run summary here at shutdown (soak)"))  # fmt: skip
        self.summary_file = str(self.get_parameter("summary_file").value)
        self.ekf = None
        self.dropped_inactive = 0  # amplifier blocks that arrived while the node was inactive

    def configure(self) -> None:
        calibration = load_calibration(self)
        self.actuator = actuator_stage(self, calibration)
        self.ekf = pose_stage(self, calibration)
        self.frame_id = self.get_parameter("frame_id").value
        self.child_frame_id = self.get_parameter("child_frame_id").value
        self.publish_estimates = bool(self.get_parameter("publish_estimates").value)
        publish_health = bool(self.get_parameter("publish_health").value)
        self.log_lost = LostBlockLog(self)
        own = self.own
        q = quiet_pub  # no QoS event handlers: fewer wait-set entities per block (design notes sec. 16)
        lpub = lambda t, topic, depth: own("lifecycle_publisher", self.create_lifecycle_publisher(  # noqa: E731
            t, topic, depth, event_callbacks=q()))  # fmt: skip
        self.pub_dea = lpub(DeaEstimate, "dea/estimates", STREAM_HISTORY) if self.publish_estimates else None
        self.pub = lpub(Odometry, "pose/odometry", STREAM_HISTORY)
        self.pub_health = lpub(EstimatorHealth, "pose/health", STREAM_HISTORY) if publish_health else None
        self.pub_diag = own("publisher", self.create_publisher(String, "pose/diagnostics", 10, event_callbacks=q()))
        self.pub_markers = lpub(MarkerArray, "markers", MARKER_HISTORY)
        self.markers = MarkerStream(self.ekf.params, "estimate", self.frame_id)
        own("subscription", self.create_subscription(AmplifierBlock, "amplifier/samples", self._on_block, BLOCK_QOS,
                                                     raw=True, event_callbacks=quiet_sub()))  # fmt: skip
        own("service", self.create_service(Trigger, "pose/reset", self._on_reset))
        self.diag = DiagnosticsPublisher(self, event_callbacks=q())
        own("publisher", self.diag.pub)
        own("timer", self.create_timer(1.0, self._diagnostics))
        self.stats = PoseStats(self.ekf)
        self.lost = 0
        self.latency_ns: list[int] = []  # the current diagnostics period
        self.processing_ns: list[int] = []  # block callback start -> pose published (this node's own share)
        self.latency_hist, self.processing_hist = LatencyHistogram(), LatencyHistogram()  # the whole run
        self.cpu_share = CpuShare()
        self._cpu_first: tuple[float, float] | None = None  # CPU and wall clock at the first block

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.ekf.reset()
        resp.success, resp.message = True, "EKF restarts at the model equilibrium with the next measurement"
        return resp

    def cleanup(self) -> None:
        self.ekf = None

    def _on_block(self, data: bytes) -> None:
        if not self.active:
            self.dropped_inactive += 1
            return
        t_cb = time.time_ns()
        try:
            block = decode_block(data)
        except cdr.CdrError as exc:
            self.get_logger().warning(f"undecodable amplifier block skipped: {exc}")
            return
        if self._cpu_first is None:
            self._cpu_first = (time.process_time(), time.monotonic())
        out = self.actuator.process(*block)
        self.lost = out.lost_blocks
        self.log_lost(out.lost_blocks)
        valid = (out.health == 0).all(axis=1)
        for r in range(len(out)):
            if self.pub_dea is not None:
                self.pub_dea.publish(dea_estimate_cdr(out, r, self.frame_id))
            stamp = int(out.stamp_ns[r])
            odo, P, q = pose_step_cdr(self.ekf, stamp, out.length[r], out.actuation_voltage[r],
                                      bool(valid[r]), self.frame_id, self.child_frame_id)  # fmt: skip
            if odo is None:
                continue
            if self.pub_health is not None and r == len(out) - 1:
                # once per block, before its last pose: the controller takes the newest of each at its ticks
                self.pub_health.publish(cdr.encode("tplat_msgs/msg/EstimatorHealth",
                                                   {"header": {"stamp_ns": stamp, "frame_id": self.frame_id},
                                                    "nis": self.ekf.last_nis, "resets": self.ekf.resets,
                                                    "updates": self.stats.updates + 1}))  # fmt: skip
            self.pub.publish(odo)
            if self.markers.due(stamp):
                self.pub_markers.publish(self.markers.encode(stamp, q))
            now = time.time_ns()
            self.latency_ns.append(now - stamp)
            self.processing_ns.append(now - t_cb)
            self.stats.record(P)

    def _fold_period(self) -> np.ndarray:
        """Move the current period's latencies into the whole-run histograms; returns them [ms]."""
        lat = np.asarray(self.latency_ns, float) / 1e6
        self.latency_hist.add(lat)
        self.processing_hist.add(np.asarray(self.processing_ns, float) / 1e6)
        self.latency_ns, self.processing_ns = [], []
        return lat

    def _diagnostics(self) -> None:
        lat = self._fold_period()
        share, period = self.cpu_share()
        fields = self.stats.fields()
        diag = {**fields, "lost_blocks": self.lost,
                "latency_ms": {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                               "max": float(lat.max()), "n": len(lat)} if len(lat) else None,
                "cpu_share": share, "state": "active" if self.active else "inactive",
                "dropped_inactive": self.dropped_inactive}  # fmt: skip
        self.pub_diag.publish(String(data=json.dumps(diag)))
        period_fields = self.stats.period_fields(self.lost, lat, share)
        self.diag.publish([pose_status(period_fields, name=self.diag.name("pose"), hardware_id=self.diag.hardware_id,
                                       period_blocks=int(period * 500))])  # fmt: skip

    def summary(self) -> dict:
        """Whole-run figures: latency percentiles, CPU share from the first block on, counts."""
        self._fold_period()
        cpu = None
        if self._cpu_first is not None:
            cpu = (time.process_time() - self._cpu_first[0]) / max(time.monotonic() - self._cpu_first[1], 1e-9)
        lh, ph = self.latency_hist, self.processing_hist
        return {"latency_ms": {"p50": lh.percentile(50), "p90": lh.percentile(90), "p99": lh.percentile(99),
                               "p999": lh.percentile(99.9), "max": lh.max_ms, "n": lh.n},
                "processing_ms": {"p50": ph.percentile(50), "p99": ph.percentile(99), "max": ph.max_ms},
                "cpu_share_running": cpu, "updates": self.stats.updates, "lost_blocks": int(self.lost),
                "resets": self.ekf.resets, "rejected_out_of_order": self.ekf.rejected_order,
                "estimator": self.ekf.cfg.estimator, "integrator": self.ekf.cfg.integrator}  # fmt: skip

    def destroy_node(self) -> None:
        if self.summary_file and self.ekf is not None:
            summary = json.dumps(self.summary())
            with open(self.summary_file, "w") as fh:
                fh.write(summary)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(SensingNode, "sensing", args)


if __name__ == "__main__":
    sys.exit(main())

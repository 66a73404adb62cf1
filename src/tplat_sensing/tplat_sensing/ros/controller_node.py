"""Controller node: sensorless closed-loop control of one T-Platform on its estimated pose.

Thin wrapper of :class:`tplat_sensing.control.ControlLoop` (the same loop ``tplat control sim``
runs offline). It reads (relative names, so it runs under the platform's namespace):

* ``pose/odometry`` (nav_msgs/Odometry, the sensing node's): alpha is the yaw, alpha_dot the
  angular z rate, the alpha variance the pose covariance's yaw entry;
* ``pose/health`` (tplat_msgs/EstimatorHealth, the sensing node's with ``publish_health``):
  the NIS of each update and the resets;
* ``camera/pose`` (geometry_msgs/PoseWithCovarianceStamped) instead, for ``controller: camera``;
* ``pose_reference`` (geometry_msgs/PoseStamped, alpha as the yaw of its orientation): a
  reference from outside; it replaces the ``program`` from the first message on.

It ticks at ``control.CONTROL_RATE_HZ`` (200 Hz). At each tick it takes the newest estimate
(depth-1 subscriptions of a second, never-spun node: no executor wake-up per 1 kHz pose) and,
if it is new, publishes the answer: one ``voltage_command`` (tplat_msgs/VoltageCommand, best
effort, stamped with the stamp of the estimate it answers, so that now - stamp is the
sample-to-command latency). Without a new estimate it is the watchdog: 20 ms without one
(``control.STALE_S``) and both DEAs ramp to 0 V. A pose older than ``max_pose_age`` (0.1 s) on
the wall clock when taken (the chain lags) counts as none. ``controller/state`` (tplat_msgs/ControllerState)
goes with every 10th command and every change of mode, ``controller/diagnostics``
(std_msgs/String, JSON, 1 Hz) has the mode, wells, events, safe stops and the latency. No NaN
and no value outside 0..3 kV is ever published (the command is checked before it leaves).

Parameters (``config/controller.yaml``): ``params``, ``calib`` (as the sensing node),
``controller`` (sensorless | camera | openloop), ``program`` (a reference program of
:data:`tplat_sensing.control.CONTROL_SCENES`, or ``constant`` with ``alpha_reference_deg``),
``kp``, ``ki``, ``kd``, ``camera_latency``. A managed node (:mod:`tplat_sensing.ros.managed`):
configure builds the well map and the loop, activate starts the ticks, deactivate stops commanding
(the amplifiers' watchdog then ramps them to 0 V) and keeps the loop's state.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import String

from tplat_msgs.msg import ControllerState, EstimatorHealth, VoltageCommand
from tplat_sensing.bag import cdr
from tplat_sensing.calibration import Calibration
from tplat_sensing.control import (
    CONTROL_RATE_HZ,
    CONTROL_SCENES,
    CameraRate,
    ControllerConfig,
    ControlLoop,
    Reference,
    WellController,
    estimate_from_odometry,
    safe_voltages,
    yaw_of,
)
from tplat_sensing.diagnostics import controller_status
from tplat_sensing.params import load_params
from tplat_sensing.ros import stages
from tplat_sensing.ros.diagnostics_pub import DiagnosticsPublisher
from tplat_sensing.ros.lengths_node import STREAM_HISTORY
from tplat_sensing.ros.managed import ManagedNode
from tplat_sensing.ros.spin import run_node

CONTROLLERS = ("sensorless", "camera", "openloop")
STATE_EVERY = 10  # controller/state with every 10th command (100 Hz) and at every change of mode


class ControllerNode(ManagedNode):
    def __init__(self) -> None:
        super().__init__("controller")
        d = lambda text: ParameterDescriptor(description=text)  # noqa: E731
        self.declare_parameter("params", "genb", d("nominal parameter set (gena, genb or a YAML file)"))
        self.declare_parameter("calib", "", d("calibration YAML; empty = the committed reference calibration"))
        self.declare_parameter("controller", "sensorless", d("sensorless (EKF pose) | camera | openloop"))
        self.declare_parameter("program", "track_steps", d("reference program (control scene) or 'constant'"))
        self.declare_parameter("alpha_reference_deg", 20.0, d("[deg] reference of the 'constant' program"))
        cfg = ControllerConfig()
        self.declare_parameter("kp", cfg.kp, d("feedback gain in units of the well's static gain"))
        self.declare_parameter("ki", cfg.ki, d("[1/s] integral rate, same units"))
        self.declare_parameter("kd", cfg.kd, d("[s] derivative gain on alpha_dot, same units"))
        self.declare_parameter("camera_latency", 0.008, d("[s] the camera's latency (controller: camera)"))
        self.declare_parameter("max_pose_age", 0.1, d("[s] a pose older than this (wall clock) is not acted on"))
        self.inbox = None

    def configure(self) -> None:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.kind = str(gp("controller"))
        if self.kind not in CONTROLLERS:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {self.kind!r}")
        program = str(gp("program"))
        if program != "constant" and program not in CONTROL_SCENES:
            raise ValueError(f"program must be 'constant' or one of {', '.join(CONTROL_SCENES)}, got {program!r}")
        calibration = Calibration.load(gp("calib") or None)
        gains = ControllerConfig(kp=float(gp("kp")), ki=float(gp("ki")), kd=float(gp("kd")))
        ctrl = WellController.for_calibration(calibration, load_params(gp("params")), gains,
                                              feedback=self.kind != "openloop")  # fmt: skip
        if program == "constant":
            alpha_ref = math.radians(float(gp("alpha_reference_deg")))
            reference = lambda _t: alpha_ref  # noqa: E731
        else:
            reference = Reference(CONTROL_SCENES[program], ctrl)
        self.external_ref: float | None = None
        self.loop = ControlLoop(ctrl, lambda t: reference(t) if self.external_ref is None else self.external_ref)
        self.camera_latency = float(gp("camera_latency"))
        self.max_age_ns = float(gp("max_pose_age")) * 1e9
        self.camera = CameraRate()
        self.t0_ns: int | None = None  # the loop's clock: stamp of the first estimate acted on
        self.last_wall: float | None = None  # wall clock when that estimate arrived
        self.nis, self.resets, self.resets_seen = 0.0, 0, 0
        self.rejected = 0  # commands that had to be made safe before leaving (NaN or out of range)
        self.ages_ms: list[float] = []  # sample-to-command latency of this diagnostics period [ms]
        self.n_commands, self.last_mode = 0, ""
        reliable = QoSProfile(depth=STREAM_HISTORY, reliability=ReliabilityPolicy.RELIABLE)
        # no QoS event handlers on the high-rate entities (each is one more entity in every wait set)
        quiet_pub, quiet_sub = stages.quiet_pub(), stages.quiet_sub()
        # reliable, so that a recorder gets every command (the amplifier's own subscription is best effort)
        own = self.own
        self.pub_cmd = own("lifecycle_publisher", self.create_lifecycle_publisher(
            VoltageCommand, "voltage_command", reliable, event_callbacks=quiet_pub))  # fmt: skip
        self.pub_state = own("lifecycle_publisher", self.create_lifecycle_publisher(
            ControllerState, "controller/state", reliable, event_callbacks=quiet_pub))  # fmt: skip
        self.pub_diag = own("publisher", self.create_publisher(String, "controller/diagnostics", 10))
        own("subscription", self.create_subscription(PoseStamped, "pose_reference", self._on_reference, 10))
        # Estimates are taken at the ticks, newest only, from a second node that is never spun. One callback
        # per pose (1 kHz) cost this node 40-45 % of a core; on a busy machine it fell behind a queue of
        # poses and acted on ones 0.2-1 s old.
        self.inbox = own("node", rclpy.create_node("controller_inbox", namespace=self.get_namespace(),
                                                   context=self.context))  # fmt: skip
        latest = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        self.sub_health = self.inbox.create_subscription(EstimatorHealth, "pose/health", _unused, latest, raw=True,
                                                         event_callbacks=quiet_sub)  # fmt: skip
        if self.kind == "camera":
            self.sub_pose = self.inbox.create_subscription(PoseWithCovarianceStamped, "camera/pose", _unused,
                                                           qos_profile_sensor_data, raw=True, event_callbacks=quiet_sub)  # fmt: skip
        else:  # created last: the hardware node waits for this subscription before its clock starts
            self.sub_pose = self.inbox.create_subscription(Odometry, "pose/odometry", _unused, latest, raw=True,
                                                           event_callbacks=quiet_sub)  # fmt: skip
        self.last_stamp = -1
        self.stale_poses = 0  # poses older than max_pose_age when taken (the chain lagged): not acted on
        own("timer", self.create_timer(1.0 / CONTROL_RATE_HZ, self._tick))
        self.diag = DiagnosticsPublisher(self)
        own("publisher", self.diag.pub)
        self._diag_last: dict[str, int] = {}
        own("timer", self.create_timer(1.0, self._diagnostics))
        self.get_logger().info(f"{self.kind} controller, program {program}; wells {json.dumps(ctrl.map.describe())}"
                               + ("; one 0-V well: switching impossible" if ctrl.switch_impossible else ""))  # fmt: skip

    # ---- inputs
    def _on_reference(self, msg: PoseStamped) -> None:
        q = msg.pose.orientation
        alpha = 2.0 * math.atan2(q.z, q.w)
        if not math.isfinite(alpha):
            self.get_logger().warning("pose_reference with a non-finite orientation ignored")
            return
        self.external_ref = alpha

    def _loop_origin(self, stamp_ns: int) -> int:
        if self.t0_ns is None:
            self.t0_ns = stamp_ns
        return self.t0_ns

    def _take(self, sub: Any, msgtype: str) -> dict[str, Any] | None:
        """The newest message of an inbox subscription (None if none since the last take, or undecodable)."""
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, sub.raw)  # as the executor takes it
        if got is None:
            return None
        try:
            return cdr.decode(msgtype, got[0])
        except cdr.CdrError as exc:
            self.get_logger().warning(f"undecodable {msgtype} skipped: {exc}")
            return None

    def _tick(self) -> None:
        """One controller tick: the newest estimate if there is a new one, else the watchdog."""
        if not self.active:
            return
        h = self._take(self.sub_health, "tplat_msgs/msg/EstimatorHealth")
        if h is not None:
            self.nis, self.resets = float(h["nis"]), int(h["resets"])
        now = time.monotonic()
        camera = self.kind == "camera"
        m = self._take(
            self.sub_pose, "geometry_msgs/msg/PoseWithCovarianceStamped" if camera else "nav_msgs/msg/Odometry"
        )
        if m is not None and not camera and time.time_ns() - int(m["header"]["stamp_ns"]) > self.max_age_ns:
            # older than max_pose_age on the wall clock (the stamps are the rig's sample times, on this host's
            # clock): the chain lags; not acted on, so the watchdog below stops the platform if it lasts
            self.stale_poses += 1
            m = None
        if m is not None and int(m["header"]["stamp_ns"]) > self.last_stamp:
            stamp = self.last_stamp = int(m["header"]["stamp_ns"])
            if camera:
                t_capture = (stamp - self._loop_origin(stamp)) / 1e9
                o = m["orientation"]
                est = self.camera(t_capture, yaw_of(o), t_capture + self.camera_latency)
            else:
                reset = self.resets > self.resets_seen
                self.resets_seen = self.resets
                est = estimate_from_odometry(m, self._loop_origin(stamp), self.nis, reset)
            self.last_wall = now
            self._publish(stamp, self.loop.on_estimate(est))
            return
        if self.last_wall is None or self.loop.last is None or self.t0_ns is None:
            return
        # the watchdog: the loop's clock advanced by wall time since the last estimate, in whole nanoseconds so
        # that the command's stamp gives the offline loop the same time (tests/ros/test_control_live.py)
        stamp = self.t0_ns + int(round((self.loop.last.t + now - self.last_wall) * 1e9))
        v = self.loop.on_watchdog((stamp - self.t0_ns) / 1e9)
        if v is not None:
            self._publish(stamp, v)

    # ---- outputs
    def _publish(self, stamp_ns: int, v: tuple[float, float]) -> None:
        safe = safe_voltages(v)
        if safe != tuple(v):
            self.rejected += 1
            if self.rejected == 1:
                self.get_logger().error(f"controller produced {v}: sent {safe} instead (counted; logged once)")
        self.pub_cmd.publish(cdr.encode("tplat_msgs/msg/VoltageCommand",
                                        {"header": {"stamp_ns": stamp_ns, "frame_id": ""}, "voltage": safe}))  # fmt: skip
        self.ages_ms.append((time.time_ns() - stamp_ns) / 1e6)
        fields = self.loop.state_fields()
        self.n_commands += 1
        if fields["mode"] != self.last_mode or self.n_commands % STATE_EVERY == 0:
            self.last_mode = fields["mode"]
            self.pub_state.publish(cdr.encode("tplat_msgs/msg/ControllerState",
                                              {"header": {"stamp_ns": stamp_ns, "frame_id": ""}, **fields}))  # fmt: skip

    def cleanup(self) -> None:
        self.inbox = None  # destroyed with the other owned entities

    def _diagnostics(self) -> None:
        c = self.loop.ctrl
        events = c.state.events
        diag = {**self.loop.state_fields(), "updates": self.loop.updates, "wells": c.map.describe(),
                "safe_stops": sum(e["event"] == "safe_stop" for e in events),
                "switches_done": sum(e["event"] == "switch_done" for e in events),
                "switch_aborts": sum(e["event"] == "switch_aborted" for e in events),
                "unsafe_commands_replaced": self.rejected, "stale_poses": self.stale_poses, "last_events": events[-5:],
                "sample_to_command_ms": {"p50": float(np.percentile(self.ages_ms, 50)),
                                         "p99": float(np.percentile(self.ages_ms, 99)),
                                         "max": float(np.max(self.ages_ms))} if self.ages_ms else None}  # fmt: skip
        self.ages_ms = []
        self.pub_diag.publish(String(data=json.dumps(diag, default=float)))
        last, self._diag_last = self._diag_last, {k: diag[k] for k in ("stale_poses", "unsafe_commands_replaced",
                                                                        "switch_aborts", "safe_stops")}  # fmt: skip
        fields = {**{k: v - last.get(k, 0) for k, v in self._diag_last.items()}, "mode": diag.get("mode"),
                  "stop_reason": diag.get("stop_reason"), "updates": diag["updates"]}  # fmt: skip
        self.diag.publish([controller_status(fields, name=self.diag.name("controller"),
                                             hardware_id=self.diag.hardware_id)])  # fmt: skip


def _unused(_msg: object) -> None:  # pragma: no cover - the inbox node is never spun: its messages are taken
    pass


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, "controller", args)


if __name__ == "__main__":
    sys.exit(main())

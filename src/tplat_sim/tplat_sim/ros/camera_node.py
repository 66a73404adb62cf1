"""Camera node: the optical-tracking stub at 120 fps, fed by the plant's ground truth.

Subscribes ``ground_truth/state`` (1 kHz, from the hardware node) and publishes,
each frame ``latency`` after its capture time:

* ``camera/pose`` (geometry_msgs/PoseWithCovarianceStamped): the top plate in
  ``base_link`` (REP 103/105; x-y plane = the thesis' plane, alpha = yaw about z),
* ``camera/dea_lengths`` (tplat_msgs/TrackedLengths): pivot-to-pivot distances;
* ``markers`` (visualization_msgs/MarkerArray, 30 Hz): the platform where the camera sees it
  (namespace ``camera``, the true geometry);
* ``/diagnostics`` (1 Hz): frames published, ground truth received
  (:func:`tplat_sensing.diagnostics.camera_status`).

The model is :class:`tplat_sim.camera.CameraStub`, the same one ``tplat sim``
uses, with the same noise stream for the same seed. For evaluation only.
"""

from __future__ import annotations

import heapq
import sys
import time

from geometry_msgs.msg import PoseWithCovarianceStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from visualization_msgs.msg import MarkerArray

from tplat_msgs.msg import PlantState, TrackedLengths
from tplat_sensing.bag import cdr
from tplat_sensing.control import yaw_of
from tplat_sensing.diagnostics import camera_status
from tplat_sensing.markers import MarkerStream
from tplat_sensing.ros.diagnostics_pub import DiagnosticsPublisher
from tplat_sensing.ros.spin import run_node
from tplat_sensing.ros.stages import MARKER_HISTORY
from tplat_sim.camera import CameraStub
from tplat_sim.outputs import camera_messages
from tplat_sim.plant import CameraConfig, RigSimulator, _from_dict
from tplat_sim.scene import load_scene


class CameraNode(Node):
    def __init__(self) -> None:
        super().__init__("camera")
        self.declare_parameter(
            "scene", "sine", ParameterDescriptor(description="scene (for the camera settings and plant)")
        )
        self.declare_parameter("seed", 0, ParameterDescriptor(description="noise seed of the run"))
        self.declare_parameter("plant_seed", 1, ParameterDescriptor(description="seed of the plant draw"))
        self.declare_parameter("frame_prefix", "", ParameterDescriptor(description="prefix of frame ids"))
        self.declare_parameter("fidelity", "", ParameterDescriptor(description="rig fidelity ('' = the scene's)"))
        self.declare_parameter("raw_draw", False, ParameterDescriptor(description="realistic rig: no assembly"))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        scene = load_scene(gp("scene"))
        if gp("fidelity"):
            scene = scene.with_fidelity(gp("fidelity"))
        self.cfg: CameraConfig = _from_dict(CameraConfig, scene.camera, "camera")
        # the true plant geometry, drawn exactly as the hardware node draws it
        plant = RigSimulator.plant_params(scene, gp("plant_seed"), raw_draw=bool(gp("raw_draw")))
        self.stub = CameraStub(self.cfg, plant, gp("seed"))
        self.frame_prefix = gp("frame_prefix")
        self.epoch_ns: int | None = None
        self.received = 0
        self.pending: list[tuple[float, int, str, bytes]] = []
        self._n = 0
        self.pub_pose = self.create_publisher(PoseWithCovarianceStamped, "camera/pose", qos_profile_sensor_data)
        self.pub_len = self.create_publisher(TrackedLengths, "camera/dea_lengths", qos_profile_sensor_data)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(PlantState, "ground_truth/state", self._on_truth, qos, raw=True)
        self.pub_markers = self.create_publisher(MarkerArray, "markers", MARKER_HISTORY)
        self.markers = MarkerStream(plant, "camera", f"{self.frame_prefix}base_link")
        self.create_timer(0.005, self._release)  # frames are also released on each truth message
        self.diag = DiagnosticsPublisher(self)
        self._period = {"frames": 0, "truth": 0}
        self.create_timer(1.0, self._diagnostics)

    def _diagnostics(self) -> None:
        """/diagnostics: frames published and truth received in the last second (diagnostics.camera_status)."""
        period, self._period = self._period, {"frames": 0, "truth": 0}
        self.diag.publish([camera_status(period, name=self.diag.name("camera"), hardware_id=self.diag.hardware_id)])

    def _on_truth(self, data: bytes) -> None:
        m = cdr.decode("tplat_msgs/msg/PlantState", data)
        stamp = m["header"]["stamp_ns"]
        self.received += 1
        self._period["truth"] += 1
        if self.epoch_ns is None:
            self.epoch_ns = stamp  # the first truth sample is sample 0 of the scene
        t = (stamp - self.epoch_ns) / 1e9
        fr = self.stub.feed([t], [m["q"]])
        if len(fr.t):
            wall_offset = time.monotonic() - time.time()  # publish at capture + latency on the wall clock
            for rel, _stamp, pub_ns, payload in camera_messages(self.cfg, fr.t, fr.q, fr.pivot_distance,
                                                                 epoch_ns=self.epoch_ns, frame_prefix=self.frame_prefix):  # fmt: skip
                heapq.heappush(self.pending, (pub_ns / 1e9 + wall_offset, self._n, rel, payload))
                self._n += 1
        self._release()

    def _release(self) -> None:
        now = time.monotonic()
        while self.pending and self.pending[0][0] <= now:
            _due, _n, rel, payload = heapq.heappop(self.pending)
            (self.pub_pose if rel == "camera/pose" else self.pub_len).publish(payload)
            if rel == "camera/pose":
                self._period["frames"] += 1
                pose = cdr.decode("geometry_msgs/msg/PoseWithCovarianceStamped", payload)
                stamp = int(pose["header"]["stamp_ns"])
                if self.markers.due(stamp):
                    q = (pose["position"][0], pose["position"][1], yaw_of(pose["orientation"]))
                    self.pub_markers.publish(self.markers.encode(stamp, q))


def main(args: list[str] | None = None) -> int:
    return run_node(CameraNode, "camera", args)


if __name__ == "__main__":
    sys.exit(main())

"""What the self-sensing nodes share: parameter declaration and message conversion of each stage.

The lengths node runs the actuator stage, the pose node the system stage, and the
sensing node both in one process (one callback per amplifier block, no message hop
between the stages). Each builds its stages here, so a parameter means the same in all three.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node

from tplat_sensing.bag import cdr
from tplat_sensing.calibration import Calibration, NoiseEntry, with_noise
from tplat_sensing.estimators.actuator import ActuatorEstimator, DeaEstimates
from tplat_sensing.estimators.capacitance_rls import RlsConfig
from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf, min_active_eig, odometry_fields
from tplat_sensing.params import load_params

AMPLIFIER_BLOCK = "tplat_msgs/msg/AmplifierBlock"


def quiet_pub() -> PublisherEventCallbacks:
    """No QoS event handlers on a publisher: each is one more entity in every wait set of the node's executor.

    The sensing node's default handlers (two per publisher and subscription) were 12 of its 22
    wait-set entities; the executor's per-wait cost grows with them (design notes sec. 16).
    """
    return PublisherEventCallbacks(use_default_callbacks=False)


def quiet_sub() -> SubscriptionEventCallbacks:
    """:func:`quiet_pub` for a subscription."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)


#: history of the ``markers`` topic (visualization_msgs/MarkerArray, reliable, 30 Hz): a second
MARKER_HISTORY = 30
DEA_ESTIMATE = "tplat_msgs/msg/DeaEstimate"
ODOMETRY = "nav_msgs/msg/Odometry"


class PoseStats:
    """What both pose-publishing nodes report about their EKF: updates, smallest eigenvalue of P (every 100th)."""

    def __init__(self, ekf: StreamingEkf) -> None:
        self.ekf, self.updates, self.min_eig = ekf, 0, math.nan
        self._last: dict[str, int] = {}  # the counts at the last period_fields()

    def record(self, P: np.ndarray) -> None:
        self.updates += 1
        if self.updates % 100 == 0:
            self.min_eig = min_active_eig(self.ekf.cfg, P)  # an augmented EKF2: its estimated states only

    def fields(self) -> dict:
        return {"min_p_eigenvalue": self.min_eig, "last_nis": self.ekf.last_nis, "resets": self.ekf.resets,
                "rejected_out_of_order": self.ekf.rejected_order, "updates": self.updates}  # fmt: skip

    def period_fields(self, lost_blocks: int, latency_ms: np.ndarray | list[float], cpu_share: float) -> dict:
        """The figures of :func:`tplat_sensing.diagnostics.pose_status` for the period since the last call: the
        period's updates, resets and lost blocks, P's smallest eigenvalue, the last NIS, latency p99, CPU."""
        f = self.fields()
        last, self._last = self._last, {"updates": f["updates"], "resets": f["resets"], "lost_blocks": int(lost_blocks)}
        return {**{k: v - last.get(k, 0) for k, v in self._last.items()}, "min_p_eigenvalue": f["min_p_eigenvalue"],
                "last_nis": f["last_nis"], "latency_p99_ms": float(np.percentile(latency_ms, 99)) if len(latency_ms) else None,
                "cpu_share": cpu_share, "resets_total": f["resets"], "lost_blocks_total": int(lost_blocks),
                "estimator": f"{self.ekf.cfg.estimator} ({self.ekf.cfg.integrator})"}  # fmt: skip


class LatencyHistogram:
    """Latencies in log-spaced bins (1 us .. 100 s, 0.5 % wide): percentiles in bounded memory for any run length."""

    def __init__(self) -> None:
        self.edges_ms = np.geomspace(1e-3, 1e5, 3700)
        self.counts = np.zeros(len(self.edges_ms) + 1, np.int64)
        self.max_ms = 0.0

    def add(self, values_ms: np.ndarray) -> None:
        if len(values_ms):
            np.add.at(self.counts, np.searchsorted(self.edges_ms, values_ms), 1)
            self.max_ms = max(self.max_ms, float(np.max(values_ms)))

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def percentile(self, q: float) -> float | None:
        """Upper edge of the bin holding the q-th percentile (0.5 % resolution); None if empty."""
        if not self.n:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.n))
        return float(self.edges_ms[min(k, len(self.edges_ms) - 1)]) if k < len(self.edges_ms) else self.max_ms


def _describe(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text)


def declare_common(node: Node) -> None:
    """``params`` and ``calib`` (declared, not loaded: :func:`load_calibration` at configure)."""
    node.declare_parameter("params", "genb", _describe("nominal parameter set (gena, genb or a YAML file)"))
    node.declare_parameter(
        "calib", "", _describe("calibration YAML; empty = the committed reference-robot calibration")
    )


def load_calibration(node: Node) -> Calibration:
    """The node's ``calib``, loaded and validated (raises CalibrationError)."""
    return Calibration.load(node.get_parameter("calib").value or None)


def declare_actuator_parameters(node: Node) -> None:
    """The parameters of the actuator stage (sec. 5.1.1)."""
    d = _describe
    node.declare_parameter("physics_map", False, d("use the uncalibrated SU length map (3.57)"))
    node.declare_parameter("forgetting", RlsConfig.forgetting, d("RLS forgetting factor (memory 1/(1-lambda) samples)"))
    node.declare_parameter(
        "min_excitation", RlsConfig.min_excitation, d("[A] RMS current difference below which updates freeze")
    )


def actuator_stage(node: Node, calibration: Calibration) -> ActuatorEstimator:
    """The RLS + length map of sec. 5.1.1 with the node's parameters (kernels loaded)."""
    gp = lambda n: node.get_parameter(n).value  # noqa: E731
    params = load_params(gp("params"))
    lmap = calibration.length_map_for(params, physics=bool(gp("physics_map")))
    cfg = RlsConfig(forgetting=float(gp("forgetting")), min_excitation=float(gp("min_excitation")))
    stage = ActuatorEstimator(lmap, cfg)
    stage.warm_up()  # every kernel loaded before the node subscribes
    node.get_logger().info(f"length map: {lmap.kind}; RLS lambda {cfg.forgetting}")
    return stage


def declare_pose_parameters(node: Node) -> None:
    """The parameters of the pose stage (sec. 5.1.2)."""
    d = _describe
    node.declare_parameter("estimator", "ekf2", d("ekf2 (reduced model 4.26) or ekf3 (full model 4.19)"))
    node.declare_parameter("integrator", "rk4", d("euler, rk4, rk45 or sdirk (stiff; for ekf3 at 1 kHz)"))
    node.declare_parameter("rate_hz", 1000.0, d("EKF integration rate [Hz]; sub-steps between measurements"))
    states = (
        "the EKF's optional random-walk states: 'calibration' (its noise.ekf2_states, or ekf3_states for "
        "ekf3), 'none', or e.g. 'moment'"
    )
    node.declare_parameter("augment", "calibration", d(states))
    node.declare_parameter("gate", EkfConfig.gate, d("NIS gate of the measurement update"))
    node.declare_parameter("s_f", [0.0], d("process noise diagonal S_f (5.5); [0.0] = tuned value of calib"))
    node.declare_parameter("s_h", [0.0], d("measurement noise diagonal S_h [m^2]; [0.0] = tuned value of calib"))


def pose_stage(node: Node, calibration: Calibration) -> StreamingEkf:
    """The EKF of sec. 5.1.2 with the node's parameters; S_f/S_h default to the calibration's tuned ones."""
    gp = lambda n: node.get_parameter(n).value  # noqa: E731
    states = None if gp("augment") == "calibration" else str(gp("augment"))  # None: the calibration's choice
    cfg = EkfConfig(estimator=gp("estimator"), integrator=gp("integrator"), rate_hz=float(gp("rate_hz")),
                    gate=float(gp("gate")), augment=calibration.states_for(gp("estimator"), states))  # fmt: skip
    cfg = calibration.config_with_noise(cfg)  # the tuned S_f/S_h, unless the parameters name their own
    s_f, s_h = [float(v) for v in gp("s_f")], [float(v) for v in gp("s_h")]
    if any(s_f) or any(s_h):  # checked as a calibration's noise entry is (length, finite, positive)
        entry = {"estimator": cfg.estimator, "integrator": cfg.integrator, "rate_hz": cfg.rate_hz,
                 **({"augment": list(cfg.augment)} if cfg.augment else {}),
                 "s_f": s_f if any(s_f) else list(cfg.s_f), "s_h": s_h if any(s_h) else list(cfg.s_h)}  # fmt: skip
        cfg = with_noise(cfg, NoiseEntry.from_dict(entry, "node parameters s_f/s_h"))
    params = calibration.apply_to(load_params(gp("params")))
    stage = StreamingEkf(params, cfg)
    stage.warm_up()  # every kernel loaded before the node subscribes
    g3 = lambda vs: ", ".join(f"{v:.3g}" for v in vs)  # noqa: E731
    node.get_logger().info(
        f"EKF: {cfg.label} {cfg.integrator} {cfg.rate_hz:g} Hz, S_f [{g3(cfg.s_f)}], S_h [{g3(cfg.s_h)}]"
    )
    return stage


def decode_block(data: bytes) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray | None]:
    """(sequence, stamp_ns, voltage (2, n), current (2, n), status) of an AmplifierBlock; raises CdrError."""
    m = cdr.decode(AMPLIFIER_BLOCK, data)
    n = int(m["samples_per_channel"])
    if m["voltage"].size != 2 * n or m["current"].size != 2 * n:
        raise cdr.CdrError("amplifier block with inconsistent array sizes")
    return (int(m["sequence"]), int(m["header"]["stamp_ns"]), m["voltage"].reshape(2, n).astype(np.float64),
            m["current"].reshape(2, n).astype(np.float64), m["status"] if m["status"].size == 2 else None)  # fmt: skip


@functools.cache
def _encoder(msgtype: str, frame_id: str, child_frame_id: str | None = None) -> cdr.FixedEncoder:
    """The node's encoder of ``msgtype`` (its frame ids are fixed): the bytes of cdr.encode at half the cost."""
    return cdr.FixedEncoder(msgtype, frame_id, None if child_frame_id is None else {"child_frame_id": child_frame_id})


def dea_estimate_cdr(out: DeaEstimates, r: int, frame_id: str) -> bytes:
    """Row r of the actuator stage's output as a serialized tplat_msgs/DeaEstimate (a NaN length is sent as 0)."""
    length = out.length[r]
    msg = {"header": {"stamp_ns": int(out.stamp_ns[r]), "frame_id": frame_id},
           "length": length if np.isfinite(length).all() else np.nan_to_num(length),
           "capacitance": out.capacitance[r], "resistance": out.resistance[r],
           "actuation_voltage": out.actuation_voltage[r], "excitation": out.excitation[r],
           "covariance_trace": out.covariance_trace[r], "health": out.health[r],
           "skipped_samples": int(out.skipped[r]), "lost_blocks": int(out.lost_blocks)}  # fmt: skip
    return _encoder(DEA_ESTIMATE, frame_id).encode(msg)


def pose_step_cdr(ekf: StreamingEkf, stamp_ns: int, length: np.ndarray, voltage: np.ndarray, valid: bool,
                  frame_id: str, child_frame_id: str) -> tuple[bytes | None, np.ndarray | None, np.ndarray | None]:  # fmt: skip
    """One EKF step; the serialized nav_msgs/Odometry (None if the stamp was rejected), P and the pose q."""
    out = ekf.step(stamp_ns, length, voltage, valid)
    if out is None:
        return None, None, None
    x, P = out
    q = ekf.pose(x)
    if not (np.all(np.isfinite(q)) and math.isfinite(float(np.sum(P)))):
        return None, None, None
    msg = {"header": {"stamp_ns": stamp_ns, "frame_id": frame_id}, "child_frame_id": child_frame_id,
           **odometry_fields(ekf.cfg.estimator, q, x, P)}  # fmt: skip
    return _encoder(ODOMETRY, frame_id, child_frame_id).encode(msg), P, q

"""What the simulated rig publishes: topics, types, and the CDR payloads of each block.

One conversion for both paths: the live nodes publish these bytes (rclpy accepts
serialized messages), and ``tplat sim`` writes the same bytes to a bag. Topic
names are relative; the namespace (``--ns``) is prepended by the caller.

Frames (REP 103/105): ``base_link`` is the platform's fixed bottom clamp (the
robot's base, fixed in the world); the thesis' plane (x right, y up along the
backbone) is its x-y plane and alpha is the yaw about z. Pose messages describe
the top plate's centre of mass in ``base_link``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from tplat_sensing.bag import cdr
from tplat_sensing.bag.writer import QOS_RELIABLE, QOS_SENSOR_DATA
from tplat_sim.plant import SIM_EPOCH_NS, Block, BlockBatch, RigSimulator

__all__ = [
    "TOPICS",
    "Outgoing",
    "block_messages",
    "batch_messages",
    "messages_per_block",
    "SCENE_BATCH_S",
    "MessageGroup",
    "OrderedQueue",
    "full_topic",
    "TIE_RANK",
]

#: relative topic -> (type, QoS profile, what it is)
TOPICS: dict[str, tuple[str, str, str]] = {
    "amplifier/samples": ("tplat_msgs/msg/AmplifierBlock", QOS_SENSOR_DATA, "10 kHz DEA voltage/current blocks"),
    "camera/pose": ("geometry_msgs/msg/PoseWithCovarianceStamped", QOS_SENSOR_DATA, "tracked top-plate pose, 120 Hz"),
    "camera/dea_lengths": ("tplat_msgs/msg/TrackedLengths", QOS_SENSOR_DATA, "tracked pivot distances, 120 Hz"),
    "ground_truth/state": ("tplat_msgs/msg/PlantState", QOS_RELIABLE, "true plant state, 1 kHz (simulator only)"),
    "voltage_command": ("tplat_msgs/msg/VoltageCommand", QOS_RELIABLE, "commanded DEA voltages (input)"),
    "rig/info": ("std_msgs/msg/String", QOS_RELIABLE, "JSON: scene, seeds, plant draw (latched)"),
}


def full_topic(ns: str, rel: str) -> str:
    ns = ns.strip("/")
    return f"/{ns}/{rel}" if ns else f"/{rel}"


@dataclass(order=True)
class Outgoing:
    """A message due at ``publish_ns`` (sim time, ns since the epoch)."""

    publish_ns: int
    order: int
    topic: str = field(compare=False)
    stamp_ns: int = field(compare=False)
    data: bytes = field(compare=False)


def _quat_z(alpha: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(alpha / 2.0), math.cos(alpha / 2.0))


def block_messages(sim: RigSimulator, block: Block, seq: int, *, epoch_ns: int = SIM_EPOCH_NS,
                   frame_prefix: str = "") -> Iterator[tuple[str, int, int, bytes]]:  # fmt: skip
    """(relative topic, stamp_ns, publish_ns, cdr) of everything ``block`` produced.

    Stamps are sample (or capture) times. Publish time: the end of the block for
    sample blocks and ground truth, capture + latency for camera frames.
    """
    fs = sim.adc.sample_rate
    to_ns = lambda t: epoch_ns + int(round(t * 1e9))  # noqa: E731
    block_end_ns = to_ns((block.k0 + block.n) / fs)
    base = f"{frame_prefix}base_link"
    if block.voltage is not None:
        msg = {"header": {"stamp_ns": to_ns(block.k0 / fs), "frame_id": base}, "sequence": seq, "sample_rate": fs,
               "num_channels": 2, "samples_per_channel": block.n, "voltage": block.voltage.reshape(-1),
               "current": block.current.reshape(-1), "status": block.status}  # type: ignore[union-attr]  # fmt: skip
        yield (
            "amplifier/samples",
            msg["header"]["stamp_ns"],
            block_end_ns,
            cdr.encode(TOPICS["amplifier/samples"][0], msg),
        )
    if block.truth:
        tr = block.truth
        for i, t in enumerate(block.truth_t):
            m = {"header": {"stamp_ns": to_ns(float(t)), "frame_id": base}, "q": tr["q"][i], "q_dot": tr["q_dot"][i],
                 "dea_length": tr["dea_length"][i], "capacitance": tr["capacitance"][i],
                 "actuation_voltage": tr["actuation_voltage"][i], "external_force": tr["external_force"][i]}  # fmt: skip
            yield (
                "ground_truth/state",
                m["header"]["stamp_ns"],
                block_end_ns,
                cdr.encode(TOPICS["ground_truth/state"][0], m),
            )
    if len(block.camera_t):
        yield from camera_messages(sim.cam, block.camera_t, block.camera["q"], block.camera["pivot_distance"],
                                   epoch_ns=epoch_ns, frame_prefix=frame_prefix)  # fmt: skip


def camera_messages(cam, t: np.ndarray, q: np.ndarray, dist: np.ndarray, *, epoch_ns: int,
                    frame_prefix: str = "") -> Iterator[tuple[str, int, int, bytes]]:  # fmt: skip
    """(relative topic, stamp_ns, publish_ns, cdr) of camera frames: pose and pivot distances."""
    base = f"{frame_prefix}base_link"
    sig = cam.position_sigma
    sig_a = math.sqrt(2) * sig / cam.dot_baseline
    cov = np.zeros(36)
    cov[0], cov[7], cov[35] = sig**2, sig**2, sig_a**2
    lat = int(round(cam.latency * 1e9))
    for i, tf in enumerate(t):
        stamp = epoch_ns + int(round(float(tf) * 1e9))
        pose = {"header": {"stamp_ns": stamp, "frame_id": base}, "position": [q[i][0], q[i][1], 0.0],
                "orientation": _quat_z(float(q[i][2])), "covariance": cov}  # fmt: skip
        yield "camera/pose", stamp, stamp + lat, cdr.encode(TOPICS["camera/pose"][0], pose)
        lens = {
            "header": {"stamp_ns": stamp, "frame_id": base},
            "pivot_distance": dist[i],
            "stddev": math.sqrt(2) * sig,
        }
        yield "camera/dea_lengths", stamp, stamp + lat, cdr.encode(TOPICS["camera/dea_lengths"][0], lens)


#: The hardware node's scene mode simulates and encodes this much of the scene ahead at once (live commands: one block)
SCENE_BATCH_S = 0.05

#: Order of messages due at the same publish time, as :class:`OrderedQueue` releases them from the
#: per-block path: camera frames (pushed a block or more earlier; pose before pivot distances), then
#: the block's amplifier samples, then its ground truth (by stamp).
TIE_RANK = {"camera/pose": 0, "camera/dea_lengths": 1, "amplifier/samples": 2, "ground_truth/state": 3}


@dataclass
class MessageGroup:
    """Messages of one topic with one payload layout: row i of ``payload`` is message i's CDR."""

    topic: str  # relative
    stamp_ns: np.ndarray  # (k,) int64
    publish_ns: np.ndarray  # (k,) int64
    payload: np.ndarray  # (k, L) uint8


def _ns(epoch_ns: int, t: np.ndarray) -> np.ndarray:
    """epoch + round(t * 1e9) per element, as the per-message path's int(round(t * 1e9)) (ties to even)."""
    return epoch_ns + np.rint(np.asarray(t, float) * 1e9).astype(np.int64)


def batch_messages(sim: RigSimulator, batch: BlockBatch, seq0: int, *, epoch_ns: int = SIM_EPOCH_NS,
                   frame_prefix: str = "", truth: bool | None = None) -> list[MessageGroup]:  # fmt: skip
    """What :func:`block_messages` gives for each block of ``batch`` (blocks seq0, seq0 + 1, ...), bulk-encoded.

    The same stamps, publish times and CDR bytes (``tests/test_sim_batch.py`` checks it), grouped
    per topic and layout instead of one Python object per message. ``truth``: encode the ground
    truth (default: if the scene records it; the hardware node publishes it whenever the batch has it,
    as :func:`block_messages` does, for a camera node).
    """
    fs = sim.adc.sample_rate
    base = f"{frame_prefix}base_link"
    nb, bs = batch.count, batch.block_size
    k_start = batch.k0 + bs * np.arange(nb)
    block_end = _ns(epoch_ns, (k_start + bs) / fs)
    groups: list[MessageGroup] = []
    if batch.voltage is not None:
        stamps = _ns(epoch_ns, k_start / fs)
        v = batch.voltage.reshape(2, nb, bs).transpose(1, 0, 2).reshape(nb, 2 * bs)
        c = batch.current.reshape(2, nb, bs).transpose(1, 0, 2).reshape(nb, 2 * bs)  # type: ignore[union-attr]
        fields = {"header": stamps, "sequence": seq0 + np.arange(nb), "sample_rate": np.full(nb, fs),
                  "num_channels": np.full(nb, 2), "samples_per_channel": np.full(nb, bs), "voltage": v, "current": c,
                  "status": batch.status}  # fmt: skip
        groups.append(MessageGroup("amplifier/samples", stamps, block_end,
                                   cdr.encode_many(TOPICS["amplifier/samples"][0], nb, fields, base)))  # fmt: skip
    if batch.truth and ("ground_truth" in sim.scene.outputs if truth is None else truth):
        tr = batch.truth
        m = len(batch.truth_t)
        stamps = _ns(epoch_ns, batch.truth_t)
        # each truth sample goes out at the end of its block
        k_truth = np.rint(batch.truth_t * fs).astype(np.int64)
        publish = block_end[(k_truth - batch.k0) // bs]
        fields = {"header": stamps, **{k: tr[k] for k in ("q", "q_dot", "dea_length", "capacitance", "actuation_voltage",
                                                          "external_force")}}  # fmt: skip
        groups.append(MessageGroup("ground_truth/state", stamps, publish,
                                   cdr.encode_many(TOPICS["ground_truth/state"][0], m, fields, base)))  # fmt: skip
    if len(batch.camera_t):
        groups.extend(camera_groups(sim.cam, batch.camera_t, batch.camera["q"], batch.camera["pivot_distance"],
                                    epoch_ns=epoch_ns, frame_prefix=frame_prefix))  # fmt: skip
    return groups


def messages_per_block(sim: RigSimulator, batch: BlockBatch, seq0: int, *, epoch_ns: int = SIM_EPOCH_NS,
                       frame_prefix: str = "") -> list[list[tuple[str, int, int, bytes]]]:  # fmt: skip
    """For each block of ``batch``, the list :func:`block_messages` yields for it, from one bulk encoding.

    The hardware node's scene mode (its voltages known ahead): ``count`` blocks simulated and encoded at
    once, then published block by block on the sample clock. A camera frame belongs to the block of the
    first ground-truth sample at or after its capture time, as :meth:`CameraStub.feed` delivers it when fed
    block by block (``tests/test_sim_batch.py`` checks the lists equal, also for blocks without truth).
    """
    groups = {g.topic: g for g in batch_messages(sim, batch, seq0, epoch_ns=epoch_ns, frame_prefix=frame_prefix,
                                                 truth=True)}  # fmt: skip
    fs, k0, bs = sim.adc.sample_rate, batch.k0, batch.block_size
    out: list[list[tuple[str, int, int, bytes]]] = [[] for _ in range(batch.count)]
    amp = groups.get("amplifier/samples")
    if amp is not None:
        for b in range(batch.count):
            out[b].append(("amplifier/samples", int(amp.stamp_ns[b]), int(amp.publish_ns[b]), amp.payload[b].tobytes()))
    truth_block = (np.rint(batch.truth_t * fs).astype(np.int64) - k0) // bs if len(batch.truth_t) else None
    gt = groups.get("ground_truth/state")
    if gt is not None and truth_block is not None:
        for i, b in enumerate(truth_block):
            out[b].append(("ground_truth/state", int(gt.stamp_ns[i]), int(gt.publish_ns[i]), gt.payload[i].tobytes()))
    pose, lens = groups.get("camera/pose"), groups.get("camera/dea_lengths")
    if pose is not None and lens is not None and truth_block is not None:
        first_truth = np.searchsorted(batch.truth_t, batch.camera_t - 1e-12, side="left")
        for i, j in enumerate(first_truth):
            b = int(truth_block[min(int(j), len(truth_block) - 1)])
            out[b].append(("camera/pose", int(pose.stamp_ns[i]), int(pose.publish_ns[i]), pose.payload[i].tobytes()))
            out[b].append(("camera/dea_lengths", int(lens.stamp_ns[i]), int(lens.publish_ns[i]),
                           lens.payload[i].tobytes()))  # fmt: skip
    return out


def camera_groups(cam, t: np.ndarray, q: np.ndarray, dist: np.ndarray, *, epoch_ns: int,
                  frame_prefix: str = "") -> list[MessageGroup]:  # fmt: skip
    """:func:`camera_messages` bulk-encoded: the pose and pivot-distance groups of frames captured at ``t``."""
    base = f"{frame_prefix}base_link"
    m = len(t)
    sig = cam.position_sigma
    sig_a = math.sqrt(2) * sig / cam.dot_baseline
    cov = np.zeros(36)
    cov[0], cov[7], cov[35] = sig**2, sig**2, sig_a**2
    stamps = _ns(epoch_ns, t)
    publish = stamps + int(round(cam.latency * 1e9))
    orient = np.array([_quat_z(float(a)) for a in q[:, 2]]).reshape(m, 4)  # math.sin/cos, as the per-message path
    pose = {"header": stamps, "position": np.column_stack([q[:, 0], q[:, 1], np.zeros(m)]), "orientation": orient,
            "covariance": np.broadcast_to(cov, (m, 36))}  # fmt: skip
    lens = {"header": stamps, "pivot_distance": dist, "stddev": np.full(m, math.sqrt(2) * sig)}
    return [
        MessageGroup("camera/pose", stamps, publish, cdr.encode_many(TOPICS["camera/pose"][0], m, pose, base)),
        MessageGroup("camera/dea_lengths", stamps, publish,
                     cdr.encode_many(TOPICS["camera/dea_lengths"][0], m, lens, base)),
    ]  # fmt: skip


class OrderedQueue:
    """Messages released in publish-time order (camera frames arrive after their latency)."""

    def __init__(self) -> None:
        self._heap: list[Outgoing] = []
        self._n = 0

    def push(self, topic: str, stamp_ns: int, publish_ns: int, data: bytes) -> None:
        heapq.heappush(self._heap, Outgoing(publish_ns, self._n, topic, stamp_ns, data))
        self._n += 1

    def pop_until(self, t_ns: int) -> Iterator[Outgoing]:
        while self._heap and self._heap[0].publish_ns <= t_ns:
            yield heapq.heappop(self._heap)

    def __len__(self) -> int:
        return len(self._heap)

    def drain(self) -> Iterator[Outgoing]:
        while self._heap:
            yield heapq.heappop(self._heap)

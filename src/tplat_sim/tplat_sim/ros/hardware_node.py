"""Hardware node: the simulated HV amplifiers of one T-Platform, paced to wall-clock time.

Publishes (relative names, so ``__ns`` runs several platforms side by side):

* ``amplifier/samples`` (tplat_msgs/AmplifierBlock, sensor-data QoS): blocks of
  ``block_size`` samples of both DEAs' voltage and current at 10 kHz.
* ``ground_truth/state`` (tplat_msgs/PlantState, reliable): the true plant state at
  1 kHz, when the scene has ground truth or a camera (the camera node reads it).
* ``rig/info`` (std_msgs/String, latched): JSON with the scene, seeds and plant draw.
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): the amplifiers' status over the
  last second (:func:`tplat_sensing.diagnostics.hardware_status`: status bits, dropped
  commands, publish lateness, CPU).
* with ``camera`` true: ``camera/pose`` and ``camera/dea_lengths`` as the camera node
  publishes them, from the simulator's own camera stub (the same frames), each
  released once its capture time + latency has passed, and ``markers``
  (visualization_msgs/MarkerArray, 30 Hz) of the platform where the camera sees it (namespace
  ``camera``). That saves the camera node's process and its 1 kHz ground-truth subscription.

Subscribes ``voltage_command`` (tplat_msgs/VoltageCommand) when
``command_source`` is ``topic``. Commands outside 0..3 kV are clamped, NaN/Inf
rejected, and commands older than the amplifier's timeout are stale (the output
ramps to 0 V). Each case is flagged in the block status and logged once.

The simulator core (:class:`tplat_sim.plant.RigSimulator`) computes each block
ahead; the block is published when its last sample's time has passed on the
wall clock. Deadlines are absolute from the start, so the sample clock does not
drift. Messages are the same CDR bytes that ``tplat sim`` writes to bags. With the
scene's voltage program (``command_source: scene``, the voltages known ahead) it simulates
and bulk-encodes ``SCENE_BATCH_S`` of blocks at once (:func:`tplat_sim.outputs.messages_per_block`:
the same messages): at 2 ms blocks the simulation and encoding cost a fifth of stepping block by
block (``benchmarks/bench_plant.py``), and the node's whole CPU halves (docs/design-notes.md sec. 20).
With live commands it steps one block at a time, so a command takes effect at the next block.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import deque

import numpy as np
import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from tplat_msgs.msg import AmplifierBlock, PlantState, TrackedLengths, VoltageCommand
from tplat_sensing.bag import cdr
from tplat_sensing.control import yaw_of
from tplat_sensing.diagnostics import CpuShare, hardware_status
from tplat_sensing.flags import AmpStatus
from tplat_sensing.markers import MarkerStream
from tplat_sensing.ros.diagnostics_pub import DiagnosticsPublisher
from tplat_sensing.ros.managed import ManagedNode
from tplat_sensing.ros.spin import run_node, spin_until_stopped
from tplat_sensing.ros.stages import MARKER_HISTORY, quiet_pub, quiet_sub
from tplat_sim.offline import DEFAULT_BLOCK_SIZE, run_info
from tplat_sim.outputs import SCENE_BATCH_S, OrderedQueue, block_messages, messages_per_block
from tplat_sim.plant import RigSimulator
from tplat_sim.scene import load_scene


def _desc(text: str, lo: int | None = None, hi: int | None = None) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text)
    if lo is not None:
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


class CommandRateLimit:
    """Token bucket: at most ``rate`` commands per second on average, bursts of ``burst``; counts the rest."""

    def __init__(self, rate: float, burst: int = 50) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"max_command_rate must be positive, got {rate}")
        self.rate, self.burst = rate, float(burst)
        self.tokens, self.dropped = float(burst), 0
        self.last: float | None = None

    def admit(self, now: float) -> bool:
        if self.last is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        self.dropped += 1
        return False


class HardwareNode(ManagedNode):
    """Runs the rig simulator in a pacing thread and publishes its blocks.

    A managed node (:mod:`tplat_sensing.ros.managed`): configure builds the simulator and warms its
    kernels, activate starts the sample clock (first time: once the expected subscribers are there),
    deactivate holds it (the simulated rig pauses: no samples, and the stamps after it resume on the
    wall clock, so that a consumer sees a gap as long as the pause), cleanup releases the simulator.
    """

    def __init__(self) -> None:
        super().__init__("hardware")
        self.declare_parameter("scene", "sine", _desc("built-in scene name or path to a scene YAML"))
        self.declare_parameter("seed", 0, _desc("noise seed of the run"))
        self.declare_parameter("plant_seed", 1, _desc("seed of the plant draw (1 = the reference robot)"))
        self.declare_parameter("fidelity", "", _desc("rig fidelity: '' (the scene's), 'ideal' or 'realistic'"))
        self.declare_parameter("raw_draw", False, _desc("realistic rig: no assembly step"))
        self.declare_parameter("duration", 0.0, _desc("override the scene duration [s]; 0 = the scene's own"))
        self.declare_parameter("block_size", DEFAULT_BLOCK_SIZE, _desc("samples per AmplifierBlock", 1, 10000))
        self.declare_parameter(
            "command_source", "scene", _desc("'scene' (voltage program) or 'topic' (voltage_command)")
        )
        self.declare_parameter("frame_prefix", "", _desc("prefix of frame ids, e.g. 'tplat1/'"))
        self.declare_parameter("start_delay", 0.5, _desc("seconds to wait before the first sample"))
        self.declare_parameter("camera", False, _desc("publish the camera topics here (no camera node needed)"))
        self.declare_parameter(
            "wait_for_subscribers",
            0,
            _desc("start the clock only when amplifier/samples has this many subscribers", 0, 100),
        )
        self.declare_parameter("wait_for_truth_subscribers", 0, _desc("... and ground_truth/state this many", 0, 100))
        self.declare_parameter(
            "wait_for_topics",
            [""],
            _desc("also wait for these 'topic:count' subscriptions (e.g. the recorder on other nodes' outputs)"),
        )
        self.declare_parameter(
            "subscriber_timeout",
            15.0,
            _desc("[s] give up (exit status 1) if the expected subscribers are not there by then"),
        )
        self.declare_parameter(
            "max_command_rate", 2000.0, _desc("[1/s] voltage commands accepted per second (a burst of 50 more); "
                                              "the rest are dropped, counted and logged once")
        )  # fmt: skip
        self.sim: RigSimulator | None = None
        self._thread: threading.Thread | None = None
        self.finished = threading.Event()
        self.stopping = threading.Event()
        self.running = threading.Event()  # set while active: the pacing thread holds the clock otherwise
        self.failed: str | None = None
        self.exit_code = 0

    def configure(self) -> None:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        scene = load_scene(gp("scene"))
        if gp("duration") > 0:
            scene = scene.with_duration(gp("duration"))
        if gp("fidelity"):
            scene = scene.with_fidelity(gp("fidelity"))
        self.sim = RigSimulator(scene, seed=gp("seed"), plant_seed=gp("plant_seed"), raw_draw=bool(gp("raw_draw")))
        self.block_size = int(gp("block_size"))
        self.live_commands = gp("command_source") == "topic"
        self.frame_prefix = gp("frame_prefix")
        self.start_delay = float(gp("start_delay"))
        self.wait_samples = int(gp("wait_for_subscribers"))
        self.wait_truth = int(gp("wait_for_truth_subscribers"))
        self.wait_topics = [(t.rsplit(":", 1)[0], int(t.rsplit(":", 1)[1])) for t in gp("wait_for_topics") if ":" in t]
        self.subscriber_timeout = float(gp("subscriber_timeout"))
        self.scene_batch = max(1, int(round(SCENE_BATCH_S * self.sim.adc.sample_rate / self.block_size)))
        # reliable, with a history of 2 s of blocks. After a stall (a command flood, or other processes
        # taking both cores) the node publishes the blocks it owes in a burst; best effort with the
        # sensor-data depth of 5 lost up to 12 of them on the way to the recorder (1 run in 3 of the
        # flood test). Reliable delivery resends them; best-effort readers still match.
        block_qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        own = self.own
        self.pub_samples = own(
            "publisher",
            self.create_publisher(AmplifierBlock, "amplifier/samples", block_qos, event_callbacks=quiet_pub()),
        )
        self.publish_truth = "ground_truth" in scene.outputs or scene.needs_camera
        truth_qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_truth = (
            own("publisher", self.create_publisher(PlantState, "ground_truth/state", truth_qos, event_callbacks=quiet_pub()))
            if self.publish_truth else None
        )  # fmt: skip
        self.pub_camera = {}
        self.camera_markers = None
        if gp("camera") and scene.needs_camera:
            self.pub_camera = {rel: own("publisher", self.create_publisher(msg, rel, qos_profile_sensor_data, event_callbacks=quiet_pub()))
                               for rel, msg in (("camera/pose", PoseWithCovarianceStamped),
                                                ("camera/dea_lengths", TrackedLengths))}  # fmt: skip
            # the platform where the camera sees it (its true geometry), 30 Hz, beside the estimate's markers
            self.pub_markers = own("publisher", self.create_publisher(MarkerArray, "markers", MARKER_HISTORY,
                                                                      event_callbacks=quiet_pub()))  # fmt: skip
            self.camera_markers = MarkerStream(self.sim.params, "camera", f"{self.frame_prefix}base_link")
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.pub_info = own(
            "publisher", self.create_publisher(String, "rig/info", latched, event_callbacks=quiet_pub())
        )
        info = {"run": run_info(self.sim, self.get_namespace(), self.block_size), "plant": self.sim.plant_record}
        self.pub_info.publish(String(data=json.dumps(info, default=float)))
        self._lock = threading.Lock()
        self._logged: set[int] = set()
        self.command_limit = CommandRateLimit(float(self.get_parameter("max_command_rate").value))
        if self.live_commands:  # raw: a flood costs a time check per message, not a deserialisation
            # best effort (matches reliable and best-effort writers; the controller node's is best effort)
            own("subscription", self.create_subscription(VoltageCommand, "voltage_command", self._on_command,
                                                         qos_profile_sensor_data, raw=True, event_callbacks=quiet_sub()))  # fmt: skip
        self.t0_mono = 0.0
        self.published_k = 0  # samples published so far
        self.lateness: list[float] = []
        self.diag = DiagnosticsPublisher(self, event_callbacks=quiet_pub())
        own("publisher", self.diag.pub)
        self._period = {"blocks": 0, "status_bits": 0, "late_max_ms": 0.0}
        self.cpu_share, self._dropped_reported = CpuShare(), 0
        own("timer", self.create_timer(1.0, self._diagnostics))
        self._warm_up()  # every kernel loaded before the clock can start

    def activate(self) -> None:
        self.running.set()
        if self._thread is None:  # the first activation starts the clock; later ones resume it
            self._thread = threading.Thread(target=self._run, name="hardware-pacer", daemon=True)
            self._thread.start()

    def deactivate(self) -> None:
        self.running.clear()

    def cleanup(self) -> None:
        self.stopping.set()
        self.running.set()  # a held pacing thread must see the stop
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread, self.sim = None, None
        self.stopping.clear()
        self.running.clear()
        self.finished.clear()

    def _diagnostics(self) -> None:
        """/diagnostics: the amplifiers' status over the last second (tplat_sensing.diagnostics.hardware_status)."""
        period, self._period = self._period, {"blocks": 0, "status_bits": 0, "late_max_ms": 0.0}
        dropped = self.command_limit.dropped
        sim, k = self.sim, self.published_k  # the samples published (scene mode simulates SCENE_BATCH_S ahead)
        fields = {**period, "dropped_commands": dropped - self._dropped_reported, "cpu_share": self.cpu_share()[0],
                  "samples_simulated_s": k / sim.adc.sample_rate, "scene": sim.scene.name,
                  "finished": sim.done and k >= sim.k}  # fmt: skip
        self._dropped_reported = dropped
        self.diag.publish(
            [hardware_status(fields, name=self.diag.name("amplifiers"), hardware_id=self.diag.hardware_id)]
        )

    def _on_command(self, data: bytes) -> None:
        now = time.monotonic()
        if not self.command_limit.admit(now):
            if self.command_limit.dropped == 1:
                self.get_logger().warning(f"voltage commands above {self.command_limit.rate:g}/s: dropping the "
                                          "excess (counted; logged once)")  # fmt: skip
            return
        try:
            voltage = cdr.decode("tplat_msgs/msg/VoltageCommand", data)["voltage"]
        except cdr.CdrError as exc:
            self.get_logger().warning(f"undecodable voltage command ignored: {exc}")
            return
        with self._lock:
            flags = self.sim.set_command((float(voltage[0]), float(voltage[1])), now - self.t0_mono)
        for bit, text in ((AmpStatus.CLAMPED, "outside 0..3 kV: clamped"), (AmpStatus.REJECTED, "NaN/Inf: rejected")):
            if flags & bit and bit not in self._logged:
                self._logged.add(bit)
                self.get_logger().warning(
                    f"voltage command {list(voltage)} {text} (reported in block status; logged once)"
                )

    def _warm_up(self) -> None:
        """Run one block on a throwaway simulator so that no JIT load happens on the paced clock."""
        spare = RigSimulator(
            self.sim.scene, seed=self.sim.seed, plant_seed=self.sim.plant_seed, raw_draw=self.sim.raw_draw
        )
        list(block_messages(spare, spare.step(self.block_size, live=self.live_commands), 0))
        if not self.live_commands and spare.n_total - spare.k >= 2 * self.block_size:
            messages_per_block(spare, spare.step_blocks(2, self.block_size), 1)

    def _simulate(self, seq: int, epoch_ns: int) -> list[tuple[int, np.ndarray, list]]:
        """The next blocks as (end sample, status bits, messages): a batch of SCENE_BATCH_S in scene mode (the
        voltages are known ahead), one block with live commands or for the scene's last, shorter block."""
        sim, bs = self.sim, self.block_size
        count = 0 if self.live_commands else min(self.scene_batch, (sim.n_total - sim.k) // bs)
        with self._lock:
            if count > 1:
                batch = sim.step_blocks(count, bs)
                msgs = messages_per_block(sim, batch, seq, epoch_ns=epoch_ns, frame_prefix=self.frame_prefix)
                return [(batch.k0 + (b + 1) * bs, batch.status[b], msgs[b]) for b in range(count)]
            block = sim.step(bs, live=self.live_commands)
        msgs = list(block_messages(sim, block, seq, epoch_ns=epoch_ns, frame_prefix=self.frame_prefix))
        return [(block.k0 + block.n, block.status, msgs)]

    def _release_frames(self, frames: OrderedQueue, epoch_ns: int) -> None:
        """Publish the camera frames whose publish time (capture + latency) has passed on the sample clock."""
        now_ns = epoch_ns + int((time.monotonic() - self.t0_mono) * 1e9)
        for m in frames.pop_until(now_ns):
            self.pub_camera[m.topic].publish(m.data)
            if m.topic == "camera/pose" and self.camera_markers is not None and self.camera_markers.due(m.stamp_ns):
                pose = cdr.decode("geometry_msgs/msg/PoseWithCovarianceStamped", m.data)  # only when one is due
                q = (pose["position"][0], pose["position"][1], yaw_of(pose["orientation"]))
                self.pub_markers.publish(self.camera_markers.encode(m.stamp_ns, q))

    def _wait_for_subscribers(self, deadline: float) -> list[str]:
        """Wait until the expected subscriptions are matched; returns what is still missing at the deadline."""
        ns = self.get_namespace().rstrip("/")
        while True:
            have = [("amplifier/samples", self.pub_samples.get_subscription_count(), self.wait_samples)]
            if self.pub_truth is not None:
                have.append(("ground_truth/state", self.pub_truth.get_subscription_count(), self.wait_truth))
            have += [(t, self.count_subscribers(f"{ns}/{t}"), c) for t, c in self.wait_topics]
            missing = [f"{t}: {n} of {c}" for t, n, c in have if n < c]
            if not missing or time.monotonic() >= deadline or self.stopping.is_set():
                return missing
            time.sleep(0.02)

    def _run(self) -> None:
        try:
            t_ready = time.monotonic() + self.start_delay
            missing = self._wait_for_subscribers(time.monotonic() + self.subscriber_timeout)
            if missing:  # a run without its consumers records or estimates nothing useful: say so, do not start
                self.failed = (f"expected subscribers did not appear within {self.subscriber_timeout:g} s "
                               f"({'; '.join(missing)}); not starting")  # fmt: skip
                return
            time.sleep(max(0.0, t_ready - time.monotonic()))
            fs = self.sim.adc.sample_rate
            self.t0_mono = time.monotonic()
            epoch_ns = time.time_ns()
            frames = OrderedQueue()
            ahead: deque[tuple[int, np.ndarray, list]] = deque()  # simulated, not yet published
            seq = 0
            while rclpy.ok() and not self.stopping.is_set() and (ahead or not self.sim.done):
                if not self.running.is_set():  # inactive: hold the clock, resume on the wall clock
                    held = time.monotonic()
                    self.running.wait()
                    pause = time.monotonic() - held
                    self.t0_mono += pause
                    epoch_ns += int(pause * 1e9)
                    continue
                if not ahead:  # right after the last publication: a block period to spare
                    ahead.extend(self._simulate(seq, epoch_ns))
                k_end, status, msgs = ahead.popleft()
                if status.any() and AmpStatus.STALE_COMMAND & int(np.bitwise_or.reduce(status)):
                    if AmpStatus.STALE_COMMAND not in self._logged:
                        self._logged.add(AmpStatus.STALE_COMMAND)
                        self.get_logger().warning("voltage commands stale: output ramps to 0 V (logged once)")
                due = self.t0_mono + k_end / fs
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                self.lateness.append(time.monotonic() - due)
                per = self._period
                per["blocks"] += 1
                per["status_bits"] |= int(np.bitwise_or.reduce(status))
                per["late_max_ms"] = max(per["late_max_ms"], 1e3 * self.lateness[-1])
                for rel, stamp, pub, data in msgs:
                    if rel == "amplifier/samples":
                        self.pub_samples.publish(data)
                    elif rel == "ground_truth/state" and self.pub_truth is not None:
                        self.pub_truth.publish(data)
                    elif rel in self.pub_camera:
                        frames.push(rel, stamp, pub, data)
                self._release_frames(frames, epoch_ns)
                self.published_k = k_end
                seq += 1
            while self.pub_camera and rclpy.ok() and len(frames):  # the last frames' latency
                time.sleep(0.002)
                self._release_frames(frames, epoch_ns)
            late = np.asarray(self.lateness) * 1e3
            if len(late):
                self.get_logger().info(
                    f"scene done: {seq} blocks; publish lateness vs sample clock p50 {np.percentile(late, 50):.3f} ms, "
                    f"p99 {np.percentile(late, 99):.3f} ms, max {late.max():.3f} ms"
                    + (f"; {self.command_limit.dropped} voltage commands dropped (rate limit)"
                       if self.command_limit.dropped else "")
                )  # fmt: skip
        except Exception as exc:  # surface the failure to main()
            self.failed = f"{type(exc).__name__}: {exc}"
        finally:
            self.finished.set()


def _spin_until_done(node: HardwareNode, stop: threading.Event) -> None:
    """Spin until the scene has been played or a signal stops it; a failed simulation sets the exit status."""
    spin_until_stopped(node, stop, done=node.finished.is_set)
    if stop.is_set():
        node.stopping.set()  # the pacing thread ends after its current block
        node.finished.wait(timeout=1.0)
        return
    if node.failed:
        node.get_logger().error(f"simulation failed: {node.failed}")
        node.exit_code = 1
    else:
        time.sleep(0.2)  # let the last reliable messages go out


def main(args: list[str] | None = None) -> int:
    return run_node(HardwareNode, "hardware", args, spin=_spin_until_done)


if __name__ == "__main__":
    sys.exit(main())

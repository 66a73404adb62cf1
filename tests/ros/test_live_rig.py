"""The live rig (tplat run, separate node processes) against the offline simulator; recorder kill-safety."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tplat_sensing.bag.reader import BagReader, bag_info
from tplat_sensing.calibration import Calibration
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.params import load_params
from tplat_sensing.replay import load_bag, replay_pose, run_actuator_stage
from tplat_sim.offline import simulate_to_bag
from tplat_sim.scene import load_scene

pytestmark = pytest.mark.ros
TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def test_live_run_equals_offline_sim(tmp_path, ros_env):
    live, offline = tmp_path / "live", tmp_path / "offline"
    proc = subprocess.run([*TPLAT, "run", "steps", "--duration", "2.5", "--seed", "4", "--record", str(live)],
                          capture_output=True, text=True, timeout=120, env=ros_env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    simulate_to_bag(load_scene("steps").with_duration(2.5), offline, seed=4)
    li, oi = bag_info(live), bag_info(offline)
    types = lambda info: {t: s["type"] for t, s in info["topics"].items()}  # noqa: E731
    assert types(oi).items() <= types(li).items(), proc.stderr[-4000:]  # the live bag has rig/info in addition
    assert li["topics"]["/tplat/amplifier/samples"]["lost_blocks"] == 0
    assert (
        li["topics"]["/tplat/amplifier/samples"]["count"] == oi["topics"]["/tplat/amplifier/samples"]["count"] == 1250
    )

    def blocks(bag):
        return {d["sequence"]: d for d in (m.decode() for m in BagReader(bag).messages(["/tplat/amplifier/samples"]))}

    lb, ob = blocks(live), blocks(offline)
    for seq in (0, 1, 600, 1249):
        np.testing.assert_array_equal(lb[seq]["voltage"], ob[seq]["voltage"])
        np.testing.assert_array_equal(lb[seq]["current"], ob[seq]["current"])
        assert lb[seq]["status"].tolist() == ob[seq]["status"].tolist()

    def frames(bag):
        """Camera frames keyed by capture time relative to the first sample block."""
        t0 = next(BagReader(bag).messages(["/tplat/amplifier/samples"])).decode()["header"]["stamp_ns"]
        return {d["header"]["stamp_ns"] - t0: d["pivot_distance"] for d in
                (m.decode() for m in BagReader(bag).messages(["/tplat/camera/dea_lengths"]))}  # fmt: skip

    lc, oc = frames(live), frames(offline)
    common = sorted(set(lc) & set(oc))
    assert len(common) >= 0.95 * len(oc)  # frames may be lost at start-up matching and in flight at shutdown
    for t in common:
        np.testing.assert_array_equal(lc[t], oc[t])
    assert BagReader(live).custom_data()["plant"]["plant_seed"] == 1
    # the live lengths node equals the offline replay of the blocks it received
    live_est = [m.decode() for m in BagReader(live).messages(["/tplat/dea/estimates"])]
    assert live_est
    # the sensing node loads its kernels before it subscribes and queues 2 s of blocks: it loses none, even on a
    # loaded machine (it lost ~36 right after its first block when a kernel loaded in the first callback)
    assert max(d["lost_blocks"] for d in live_est) == 0, proc.stderr[-3000:]
    lmap = Calibration.load().length_map_for(load_params("genb"))
    replayed, _ = run_actuator_stage(load_bag(live), ActuatorEstimator(lmap), chunked=False)
    by_stamp = {
        int(s): (c, ln) for s, c, ln in zip(replayed.stamp_ns, replayed.capacitance, replayed.length, strict=True)
    }
    assert len(live_est) >= 0.9 * len(by_stamp)
    for d in live_est:
        c, ln = by_stamp[d["header"]["stamp_ns"]]
        np.testing.assert_array_equal(d["capacitance"], c)
        np.testing.assert_array_equal(d["length"], ln)
    # the live sensing node's EKF equals `tplat replay` of the recorded blocks (same kernel, same state machine)
    odo = [m.decode() for m in BagReader(live).messages(["/tplat/pose/odometry"])]
    assert len(odo) >= 0.9 * len(live_est) and all(d["child_frame_id"] == "top_plate" for d in odo)
    _res, track = replay_pose(live)
    k_of = {int(t): k for k, t in enumerate(track.t_ns)}
    compared = 0
    for d in odo:
        k = k_of[d["header"]["stamp_ns"]]
        yaw = 2 * np.arctan2(d["orientation"][2], d["orientation"][3])
        assert abs(d["position"][0] - track.q[k, 0]) < 1e-9 and abs(d["position"][1] - track.q[k, 1]) < 1e-9
        assert abs(yaw - track.q[k, 2]) < 1e-9
        assert abs(d["linear"][0] - track.x[k, 2]) < 1e-9 and abs(d["angular"][2] - track.x[k, 3]) < 1e-9
        compared += 1
    assert compared >= 0.9 * len(live_est)
    # /diagnostics (diagnostic_msgs/DiagnosticArray): the hardware's and the sensing node's status each second, their
    # levels and messages those of the documented thresholds for the figures they carry (a loaded machine may lag:
    # the level says so, e.g. ERROR "latency p99 148.1 ms" when this ran beside a simulation)
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from tplat_sensing.diagnostics import pose_status

    statuses = [s for m in BagReader(live).messages(["/diagnostics"])
                for s in deserialize_message(m.data, DiagnosticArray).status]  # fmt: skip
    names = {s.name for s in statuses}
    assert {"tplat/hardware: amplifiers", "tplat/sensing: pose"} <= names, sorted(names)
    pose = [s for s in statuses if s.name == "tplat/sensing: pose"]
    assert all(s.hardware_id == "tplat" for s in statuses) and len(pose) >= 2

    def number(text):
        try:
            return float(text)
        except ValueError:
            return None if text == "None" else text

    for s in pose:
        f = {kv.key: number(kv.value) for kv in s.values}
        assert {"updates", "min_p_eigenvalue", "last_nis", "resets", "lost_blocks", "latency_p99_ms"} <= set(f)
        again = pose_status(f, name=s.name, hardware_id=s.hardware_id, period_blocks=500)
        assert (bytes([again.level]), again.message) == (s.level, s.message), (again.message, s.message)
    assert any(s.level == b"\x00" or "latency" in s.message for s in pose[1:]), [s.message for s in pose]
    _check_markers_and_layout(live, odo)


def _marker_arrays(bag):
    from tplat_sensing.markers import decode_marker_array

    return [decode_marker_array(m.data) for m in BagReader(bag).messages(["/tplat/markers"])]


def _check_markers_and_layout(live, odo):
    """The live markers: both namespaces, <= 30 Hz each, drawn at the published pose; the Foxglove layout's
    topics and first fields are in the recorded bag; the lifecycle transitions are recorded."""
    import json
    from pathlib import Path

    from tplat_sensing.bag.schemas import msg_text
    from tplat_sensing.markers import platform_markers
    from tplat_sensing.models.tplatform import dea_lengths

    arrays = _marker_arrays(live)
    by_ns = {}
    for stamp, frame, ms in arrays:
        assert frame == "base_link" and [m.id for m in ms] == [0, 1, 2, 3, 4]
        by_ns.setdefault(ms[0].ns, []).append((stamp, ms))
    assert set(by_ns) == {"estimate", "camera"}
    for ns, items in by_ns.items():
        stamps = np.array([t for t, _ in items])
        assert len(stamps) > 40 and np.min(np.diff(stamps)) >= 1e9 / 30, ns  # 2.5 s at <= 30 Hz
    pose_at = {d["header"]["stamp_ns"]: d for d in odo}
    params = Calibration.load().apply_to(load_params("genb"))
    checked = 0
    for stamp, ms in by_ns["estimate"]:
        d = pose_at.get(stamp)
        if d is None:
            continue
        q = (d["position"][0], d["position"][1], 2 * np.arctan2(d["orientation"][2], d["orientation"][3]))
        again = platform_markers(q, params)  # the yaw went through a quaternion: equal to rounding
        assert np.array([m.scale for m in ms]) == pytest.approx(np.array([m.scale for m in again]), abs=1e-12)
        assert np.array([m.position for m in ms]) == pytest.approx(np.array([m.position for m in again]), abs=1e-12)
        assert [ms[1].scale[2], ms[2].scale[2]] == pytest.approx(list(dea_lengths(q, params)), abs=1e-12)
        checked += 1
    assert checked >= 0.9 * len(by_ns["estimate"])
    info = bag_info(live)["topics"]
    from lifecycle_msgs.msg import TransitionEvent
    from rclpy.serialization import deserialize_message

    # tplat run sends the first transition once the recorder is on each transition_event (graph count): all four
    # are recorded in every run seen. The writer may match the recorder a moment after the graph shows it, so the
    # configure's two may be missed; the activation's two (seconds later) may not. Under load (CI) the recorder once
    # missed all four, before the launcher waited for it.
    full = ["configuring", "inactive", "activating", "active"]
    for node in ("sensing", "hardware"):
        events = [deserialize_message(m.data, TransitionEvent) for m in
                  BagReader(live).messages([f"/tplat/{node}/transition_event"])]  # fmt: skip
        labels = [e.goal_state.label for e in events]
        assert len(labels) >= 2 and labels == full[-len(labels) :], (node, labels)
    layout = json.loads((Path(__file__).parents[2] / "docs/foxglove/tplat_layout.json").read_text())
    for path in [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])] + [
            t for c in layout["configById"].values() for t in c.get("topics", {})] + ["/diagnostics"]:  # fmt: skip
        topic = next(t for t in info if path == t or path.startswith(t + "."))
        if path != topic:
            field = path[len(topic) + 1 :].split(".")[0].split("[")[0]
            names = [ln.split()[1] for ln in msg_text(info[topic]["type"]).splitlines()
                     if ln.strip() and not ln.lstrip().startswith("#") and "=" not in ln.split()[-1]]  # fmt: skip
            assert field in names, (path, names)


def test_recorder_survives_sigkill(tmp_path, ros_env):
    bag = tmp_path / "killed"
    hw = subprocess.Popen([sys.executable, "-m", "tplat_sim.ros.hardware_node", "--ros-args", "-r", "__ns:=/tplat",
                           "-p", "scene:=sine", "-p", "duration:=8.0", "-p", "wait_for_subscribers:=1"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ros_env)  # fmt: skip
    rec = subprocess.Popen(
        [*TPLAT, "record", str(bag)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ros_env
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait until the recorder has flushed some blocks
            time.sleep(0.5)
            try:
                if bag_info(bag)["topics"].get("/tplat/amplifier/samples", {}).get("count", 0) > 800:
                    break
            except Exception:
                pass
        time.sleep(1.0)
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        hw.send_signal(signal.SIGINT)
        try:
            hw.wait(timeout=15)
        except subprocess.TimeoutExpired:
            hw.kill()
    info = bag_info(bag)
    amp = info["topics"]["/tplat/amplifier/samples"]
    # best-effort delivery may drop a block under load; what matters here is that the killed bag reads
    assert amp["count"] > 800 and amp["lost_blocks"] <= 0.01 * amp["count"]
    from rclpy.serialization import deserialize_message

    from tplat_sensing.bag import cdr
    from tplat_sim.ros.recorder import _msg_class

    for m in BagReader(bag).messages():  # all complete messages are readable (/diagnostics: by rclpy, no flat layout)
        m.decode() if m.msgtype in cdr.TYPES else deserialize_message(m.data, _msg_class(m.msgtype))
    proc = subprocess.run([*TPLAT, "bag", "info", str(bag)], capture_output=True, text=True)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr


def test_nodes_take_yaml_parameters_and_run_reports_a_dead_node(tmp_path, ros_env):
    """The hardware node reads its parameters from the documented YAML; tplat run fails if a node dies."""
    from pathlib import Path

    cfg = Path(__file__).parents[2] / "src/tplat_sim/config/hardware.yaml"
    text = cfg.read_text().replace("duration: 0.0", "duration: 0.3")
    params = tmp_path / "hw.yaml"
    params.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "tplat_sim.ros.hardware_node", "--ros-args", "--params-file", str(params)],
                          capture_output=True, text=True, timeout=60, env=ros_env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "scene done: 150 blocks" in proc.stderr  # 0.3 s at 2 ms per block
    # expected subscribers that never come: a clear failure, not a run without its consumers
    proc = subprocess.run([sys.executable, "-m", "tplat_sim.ros.hardware_node", "--ros-args", "--params-file", str(params),
                           "-p", "wait_for_subscribers:=1", "-p", "subscriber_timeout:=1.0"],
                          capture_output=True, text=True, timeout=60, env=ros_env)  # fmt: skip
    assert proc.returncode == 1
    assert "expected subscribers did not appear within 1 s (amplifier/samples: 0 of 1); not starting" in proc.stderr
    proc = subprocess.run([*TPLAT, "run", "steps", "--duration", "2", "--calib", str(tmp_path / "missing.yaml")],
                          capture_output=True, text=True, timeout=120, env=ros_env)  # fmt: skip
    assert proc.returncode == 1
    # a failed configure (managed nodes): the reason, and no half-started chain (nothing activated, no sample)
    assert "configure failed: " in proc.stderr and "no such calibration file" in proc.stderr
    assert "node(s) sensing failed to configure" in proc.stderr
    assert "tplat run: activate" not in proc.stderr and "]: active" not in proc.stderr
    assert "scene done" not in proc.stderr


def test_split_sensing_and_camera_node_variant(tmp_path, ros_env):
    """--split-sensing (lengths + pose nodes), --camera-node (camera fed by ground truth), --estimator both."""
    bag = tmp_path / "split"
    proc = subprocess.run([*TPLAT, "run", "steps", "--duration", "1.5", "--split-sensing", "--camera-node",
                           "--estimator", "both", "--record", str(bag)], capture_output=True, text=True, timeout=120,
                          env=ros_env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("lengths", "pose", "pose_ekf3", "camera", "hardware"):
        assert f"  {name} " in proc.stdout
    info = bag_info(bag)["topics"]
    assert info["/tplat/pose/odometry"]["count"] >= 1000 and info["/tplat/dea/estimates"]["count"] >= 1000
    assert info["/tplat/camera/pose"]["count"] >= 120
    assert info["/tplat/pose_ekf3/odometry"]["count"] >= 1000  # EKF3 (sdirk) on the same length estimates
    # every node's status on /diagnostics (the recorder's own among them)
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    statuses = [
        s
        for m in BagReader(bag).messages(["/diagnostics"])
        for s in deserialize_message(m.data, DiagnosticArray).status
    ]
    names = {s.name for s in statuses}
    assert {"tplat/lengths: lengths", "tplat/pose: pose", "tplat/pose_ekf3: pose", "tplat/camera: camera",
            "tplat/recorder: bag", "tplat/hardware: amplifiers"} <= names, sorted(names)  # fmt: skip
    assert any(s.level == b"\x00" for s in statuses if s.name == "tplat/lengths: lengths")
    # markers from the pose nodes and the camera node, each its namespace
    assert {ms[0].ns for _, _, ms in _marker_arrays(bag)} == {"estimate", "estimate_ekf3", "camera"}


def test_soak_reports_the_chain_against_its_targets(ros_env):
    """tplat soak (short): the sensing node's whole-run summary arrives; exit status follows the checks."""
    import json

    proc = subprocess.run([*TPLAT, "soak", "--duration", "3", "--json"], capture_output=True, text=True, timeout=120,
                          env=ros_env)  # fmt: skip
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["run_status"] == 0, proc.stderr[-3000:]
    assert res["updates"] >= 2900 and res["lost_blocks"] == 0
    lat = res["latency_ms"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"] and res["processing_ms"]["p50"] <= lat["p50"]
    assert set(res["checks"]) == {"lost_blocks", "latency_p99_ms", "sensing_cpu_share", "updates"}
    assert proc.returncode == (0 if res["passed"] else 1)
    assert {"sensing", "hardware"} <= set(res["cpu_share_lifetime"])


def test_soak_runs_platforms_side_by_side(ros_env):
    """tplat soak --platforms 2 (short): two namespaced chains in one domain, each reports; the verdict follows them."""
    import json

    proc = subprocess.run([*TPLAT, "soak", "--platforms", "2", "--duration", "3", "--json"], capture_output=True,
                          text=True, timeout=180, env=ros_env)  # fmt: skip
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert [r["ns"] for r in res["per_platform"]] == ["tplat1", "tplat2"], proc.stderr[-3000:]
    for r in res["per_platform"]:
        assert r["run_status"] == 0 and r["updates"] >= 2900, proc.stderr[-3000:]
    assert res["lost_blocks"] == [r["lost_blocks"] for r in res["per_platform"]]
    assert {"sensing", "hardware"} <= set(res["cpu_share_per_platform"])
    assert res["passed"] == all(r["passed"] for r in res["per_platform"])
    assert proc.returncode == (0 if res["passed"] else 1)


def test_command_rate_limit_token_bucket():
    from tplat_sim.ros.hardware_node import CommandRateLimit

    lim = CommandRateLimit(1000.0, burst=10)
    assert sum(lim.admit(0.0) for _ in range(100)) == 10 and lim.dropped == 90  # a burst, then nothing
    assert sum(lim.admit(0.005 + k * 1e-5) for k in range(100)) == 5  # 5 ms refill 5 tokens
    assert sum(lim.admit(1.0 + k * 1e-3) for k in range(1000)) == 1000  # at the rate: all pass
    with pytest.raises(ValueError, match="positive"):
        CommandRateLimit(float("nan"))


def test_a_command_flood_costs_no_sample_block(tmp_path, ros_env):
    """10000 voltage commands as fast as one process can publish: the rig keeps its blocks, the run succeeds."""
    import rclpy

    from tplat_msgs.msg import VoltageCommand

    bag = tmp_path / "flood"
    run = subprocess.Popen([*TPLAT, "run", "steps", "--duration", "5", "--commands", "topic", "--record", str(bag),
                            "--no-sensing"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ros_env)  # fmt: skip
    rclpy.init()
    try:
        node = rclpy.create_node("flooder")
        pub = node.create_publisher(VoltageCommand, "/tplat/voltage_command", 10)
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.5)  # the clock has started
        msg = VoltageCommand()
        msg.voltage = [1500.0, 0.0]
        for _ in range(10000):
            pub.publish(msg)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    _out, err = run.communicate(timeout=120)
    assert run.returncode == 0, err[-3000:]
    amp = bag_info(bag)["topics"]["/tplat/amplifier/samples"]
    seq = load_bag(bag).sequence
    assert amp["count"] == 2500 and amp["lost_blocks"] == 0, f"{amp['count']} blocks, sequence {seq[:3]}..{seq[-3:]}"


def test_run_records_only_the_topics_asked_for_and_from_the_first_block(tmp_path, ros_env):
    """--record-topics: the bag holds those topics only, and the clock waited for the recorder on each of them
    (the first block and the first pose are in the bag; tplat demo --control records this way)."""
    bag = tmp_path / "some"
    proc = subprocess.run([*TPLAT, "run", "steps", "--duration", "1.5", "--record", str(bag),
                           "--record-topics", "amplifier/samples", "pose/odometry"],
                          capture_output=True, text=True, timeout=180, env=ros_env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    topics = bag_info(bag)["topics"]
    assert set(topics) == {"/tplat/amplifier/samples", "/tplat/pose/odometry"}
    assert topics["/tplat/amplifier/samples"]["count"] == 750 and topics["/tplat/amplifier/samples"]["lost_blocks"] == 0
    blocks = [m.decode() for m in BagReader(bag).messages(["/tplat/amplifier/samples"])]
    first_pose = next(BagReader(bag).messages(["/tplat/pose/odometry"])).decode()
    assert blocks[0]["sequence"] == 0
    assert first_pose["header"]["stamp_ns"] - blocks[0]["header"]["stamp_ns"] <= 2_000_000  # the first ms or two
    assert topics["/tplat/pose/odometry"]["count"] >= 1400
    bad = subprocess.run([*TPLAT, "run", "steps", "--record-topics", "pose/odometry"], capture_output=True,
                         text=True, timeout=60, env=ros_env)  # fmt: skip
    assert bad.returncode == 2 and "--record-topics needs --record" in bad.stderr

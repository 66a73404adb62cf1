"""The live closed loop: controller node, sensing node, hardware node (issue 11, part 3).

* ``tplat run track_sine --controller sensorless --record``: the recorded commands equal the offline
  loop (:class:`tplat_sensing.control.ControlLoop`) run on the EKF replay of the recorded samples.
* The sensing node killed mid-run: the controller safe-stops within 50 ms and the amplifier output
  reaches 0 V.
* NaN and stale poses into the controller node: no NaN and nothing outside 0..3 kV is published.

The controller ticks at 200 Hz and acts on the newest pose at each tick (control.CONTROL_RATE_HZ).
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest

from tplat_sensing.bag.reader import BagReader, bag_info
from tplat_sensing.calibration import Calibration
from tplat_sensing.control import (
    CONTROL_SCENES,
    DV_RATE_MAX,
    STOP_RAMP_V_PER_S,
    V_MAX,
    ControlLoop,
    Estimate,
    Reference,
    WellController,
)
from tplat_sensing.params import load_params
from tplat_sensing.replay import replay_pose
from tplat_sim.offline import DEFAULT_BLOCK_SIZE

pytestmark = pytest.mark.ros
BLOCKS_PER_S = 10_000 // DEFAULT_BLOCK_SIZE  # AmplifierBlocks per second at 10 kHz
TPLAT = [sys.executable, "-m", "tplat_sim.cli"]
NS = "/tplat"


def _messages(bag, topic):
    return [(m.log_time_ns, m.decode()) for m in BagReader(bag).messages([f"{NS}/{topic}"])]


def _count(bag, topic) -> int:
    """Messages of ``topic`` in a bag that is still being written (0 before its first chunk is readable)."""
    try:
        return int(bag_info(bag)["topics"].get(f"{NS}/{topic}", {}).get("count", 0))
    except Exception:  # a bag mid-write: its summary is not there yet
        return 0


def _driving(bag, volts: float = 1000.0) -> bool:
    """Has the loop driven lately, in a bag that is still being written: is one of its newest 100 commands (0.5 s)
    above ``volts`` on a DEA? (A loop that waits, or has stopped for a stale pose, ramps both DEAs to 0 V.)"""
    try:
        cmds = _messages(bag, "voltage_command")
    except Exception:  # a bag mid-write: a chunk not readable yet
        return False
    return any(max(d["voltage"]) > volts for _t, d in cmds[-100:])


def _chain(bag, env, scene, duration, *, record, sensing=None, controller=None):
    """Recorder (only ``record``), sensing (no dea/estimates), controller and hardware nodes, as tplat run starts
    them with --controller, but a lighter recording: everything at 1 kHz on two cores made the sensing node lag."""
    procs = {"recorder": _start("tplat_sim.ros.recorder", {}, env, str(bag), "--topics", *record)}
    procs["sensing"] = _start("tplat_sensing.ros.sensing_node",
                              {"publish_health": True, "publish_estimates": False, **(sensing or {})}, env)  # fmt: skip
    procs["controller"] = _start("tplat_sensing.ros.controller_node", {"program": scene, **(controller or {})}, env)
    waits = ["pose/odometry:1", "pose/health:1", *(f"{t}:{1 + (t == 'voltage_command')}" for t in record
                                                  if t not in ("amplifier/samples", "ground_truth/state"))]  # fmt: skip
    procs["hardware"] = _start("tplat_sim.ros.hardware_node", {
        "scene": scene, "duration": duration, "seed": 2, "command_source": "topic", "camera": True,
        "wait_for_subscribers": 1 + ("amplifier/samples" in record),
        "wait_for_truth_subscribers": int("ground_truth/state" in record),
        "wait_for_topics": "[" + ",".join(f"'{w}'" for w in waits) + "]", "subscriber_timeout": 120.0}, env)  # fmt: skip
    return procs


def _stop(procs):
    for name in ("hardware", "controller", "recorder", "sensing"):
        if procs[name].poll() is None:
            procs[name].send_signal(signal.SIGINT)
    for p in procs.values():
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


def test_tplat_run_with_a_controller_closes_the_loop(ros_env):
    """tplat run SCENE --controller starts the controller node with the chain and ends cleanly."""
    proc = subprocess.run([*TPLAT, "run", "track_sine", "--controller", "sensorless", "--duration", "2"],
                          capture_output=True, text=True, timeout=180, env=ros_env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "sensorless controller, program track_sine" in proc.stderr and "controller" in proc.stdout


def test_live_loop_commands_equal_the_offline_loop_on_the_same_samples(tmp_path, ros_env):
    bag = tmp_path / "live"
    procs = _chain(bag, ros_env, "track_sine", 4.0, record=["amplifier/samples", "voltage_command", "controller/state",
                                                             "controller/diagnostics", "camera/pose",
                                                             "camera/dea_lengths"])  # fmt: skip
    try:
        assert procs["hardware"].wait(timeout=120) == 0, procs["hardware"].stderr.read()[-3000:]
        time.sleep(0.5)
    finally:
        _stop(procs)
    cmds = [d for _t, d in _messages(bag, "voltage_command")]
    states = {int(d["header"]["stamp_ns"]): d for _t, d in _messages(bag, "controller/state")}
    assert len(cmds) >= 600 and len(states) >= 60, (len(cmds), len(states))  # 200 Hz ticks; states at 1/10
    v = np.asarray([d["voltage"] for d in cmds])
    assert np.all(np.isfinite(v)) and v.min() >= 0.0 and v.max() <= V_MAX
    assert v.max() > 500.0  # it did drive the platform
    # the offline loop, on the EKF replay of the recorded amplifier samples, called as the node was: a command
    # stamped with a pose's stamp answered that pose; any other stamp is the watchdog's (its loop time)
    _res, track = replay_pose(bag)
    k_of = {int(t): k for k, t in enumerate(track.t_ns)}
    resets = set(track.resets)
    ctrl = WellController.for_calibration(Calibration.load(), load_params("genb"))
    loop = ControlLoop(ctrl, Reference(CONTROL_SCENES["track_sine"], ctrl))
    t0 = int(cmds[0]["header"]["stamp_ns"])
    worst, on_pose, modes = 0.0, 0, 0
    for c in cmds:
        stamp = int(c["header"]["stamp_ns"])
        k = k_of.get(stamp)
        if k is None:
            out = loop.on_watchdog((stamp - t0) / 1e9)
            assert out is not None, "a watchdog command offline where the live loop sent one"
        else:
            on_pose += 1
            est = Estimate(t=(stamp - t0) / 1e9, alpha=float(track.q[k, 2]), alpha_dot=float(track.x[k, 3]),
                           alpha_var=float(track.p_diag[k, 1]), nis=float(np.nan_to_num(track.nis[k])),
                           reset=k in resets)  # fmt: skip
            out = loop.on_estimate(est)
        worst = max(worst, float(np.max(np.abs(np.asarray(out) - c["voltage"]))))
        if stamp in states:
            modes += 1
            assert loop.state_fields()["mode"] == states[stamp]["mode"], stamp
    assert worst < 1e-9, worst
    # it acts on the newest pose at each 5 ms tick (of the 1 kHz poses: a fifth on an idle machine). How many
    # ticks find a fresh pose is the chain's performance, not the loop's behaviour: a fresh-clone CI run beside
    # two study workers got 81 of 4000 (the other ticks were the watchdog's, equal offline too). Asserted here:
    # the loop did act on poses, and every recorded state matched the offline loop's.
    assert on_pose >= 20 and modes >= 0.9 * len(states), (on_pose, len(track.t_ns), modes)
    import json

    diag = [json.loads(d["data"]) for _t, d in _messages(bag, "controller/diagnostics")]
    assert any(d["sample_to_command_ms"] for d in diag)  # the latency it reports (not asserted: it is the chain's)


def _start(module: str, params: dict[str, object], env: dict[str, str], *extra: str) -> subprocess.Popen:
    args = [sys.executable, "-m", module, *extra, "--ros-args", "-r", f"__ns:={NS}"]
    for k, val in params.items():
        args += ["-p", f"{k}:={val}"]
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, text=True)


def test_sensing_node_killed_mid_run_the_controller_ramps_the_amplifier_to_zero(tmp_path, ros_env):
    bag = tmp_path / "killed"
    procs = _chain(bag, ros_env, "hold_under_push", 30.0,
                   record=["controller/state", "voltage_command", "amplifier/samples"])  # fmt: skip
    try:
        deadline, driving = time.monotonic() + 120, False
        # until the loop has run for a while (the bag is readable as it grows), while the scene lasts
        while not driving and time.monotonic() < deadline and procs["hardware"].poll() is None:
            time.sleep(0.5)
            # 2.5 s of commands, and the loop drives (it waits at 0 V until the estimate is trusted, then ramps up;
            # a kill just after the start, or just after a resume, under load, came with the output below 400 V)
            driving = _count(bag, "voltage_command") > 500 and _driving(bag)
        if not driving:  # a host too loaded for the chain's real time: the watchdog stops it at every stale pose
            modes = Counter(d["mode"] for _t, d in _messages(bag, "controller/state"))
            pytest.fail(f"the loop never drove while the scene ran: its states {dict(modes)}")
        for name in ("hardware", "controller"):
            assert procs[name].poll() is None, procs[name].stderr.read()[-3000:]
        procs["sensing"].send_signal(signal.SIGKILL)
        # until the bag holds 1 s of amplifier blocks recorded after the kill: under load the recorder lags the
        # chain by a second or more, and a fixed sleep ended the recording before the ramp's end was in it
        n_kill = _count(bag, "amplifier/samples")
        deadline = time.monotonic() + 60
        while _count(bag, "amplifier/samples") < n_kill + 1.0 * BLOCKS_PER_S and time.monotonic() < deadline:
            time.sleep(0.25)
        assert procs["hardware"].poll() is None, "the scene outlasts the test"
    finally:
        _stop(procs)
    states = _messages(bag, "controller/state")
    cmds = [d for _t, d in _messages(bag, "voltage_command")]
    blocks = [d for _t, d in _messages(bag, "amplifier/samples")]
    # on the sample clock (stamps; the recorder's receive times lag under load). The watchdog speaks only once
    # the pose is stale, and the stop is a change of mode (a state with the stop command's stamp): the command
    # before it answered the last pose, and the stop's stamp is that pose's plus the wall time since taking it
    modes = [(int(d["header"]["stamp_ns"]), d["mode"], d["stop_reason"]) for _t, d in states]
    stops = [m for m, prev in zip(modes[1:], modes, strict=False) if m[1] == "stopped" and prev[1] != "stopped"]
    assert stops and "stale" in stops[-1][2], modes[-5:]
    stop = stops[-1][0]  # the last change to stopped: the kill's
    stamps = [int(c["header"]["stamp_ns"]) for c in cmds]
    assert stop in stamps, "the stop's command is in the bag"
    i_stop = stamps.index(stop)
    t_last_pose = stamps[i_stop - 1]
    assert (stop - t_last_pose) / 1e6 <= 50.0, (stop - t_last_pose) / 1e6
    after = np.asarray([c["voltage"] for c in cmds[i_stop:]])
    assert np.all(np.isfinite(after)) and after.min() >= 0.0 and after.max() <= V_MAX
    assert np.all(np.diff(after, axis=0) <= 1e-9)  # a ramp down, nothing else
    assert after[-1].tolist() == [0.0, 0.0]

    def peak(b):  # |v| of a block: the 100 V, 1 kHz injection around the actuation voltage
        return float(np.max(np.abs(b["voltage"])))

    # the amplifier's output is the injection alone (actuation 0 V) once the ramp from the stop's voltage has run
    # at the slower of the stop's ramp and the power stage's slew (3 kV: 150 ms), plus 150 ms for the command's way
    # to the amplifier. The stop's stamp is on the controller's clock (the last pose's stamp plus wall time), which
    # runs behind the amplifier's samples by the chain's sample-to-command latency: tens of ms under load (a fixed
    # 0.2 s after the last pose failed when the stop came at 3 kV; stop + ramp + 50 ms failed once at 68 ms)
    ramp_ns = int(after[0].max() / min(STOP_RAMP_V_PER_S, DV_RATE_MAX) * 1e9)
    late = [peak(b) for b in blocks if int(b["header"]["stamp_ns"]) > stop + ramp_ns + 150_000_000]
    assert late and max(late) < 110.0, (late[-3:], after[0])
    # it was driving before the kill: in the last second (the scene's first push drops the command to about 0 V
    # for half a second; a kill that landed there failed a 200 ms window, 306 V, in a fresh-clone run)
    before = [peak(b) for b in blocks if t_last_pose - 1_000_000_000 < int(b["header"]["stamp_ns"]) < t_last_pose]
    assert before and max(before) > 400.0


def test_nan_and_stale_poses_never_leave_as_a_bad_command(ros_env):
    """Poses from this test into the controller node: good, then NaN, then none (stale)."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from tplat_msgs.msg import ControllerState, VoltageCommand
    from tplat_sensing.bag import cdr
    from tplat_sensing.estimators.pose import odometry_fields

    ctrl = _start("tplat_sensing.ros.controller_node", {"program": "constant", "alpha_reference_deg": 20.0}, ros_env)
    rclpy.init()
    node = Node("pose_source", namespace=NS)
    got: list[tuple[float, ...]] = []
    modes: list[str] = []
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(VoltageCommand, "voltage_command", lambda m: got.append(tuple(m.voltage)), qos)
    node.create_subscription(ControllerState, "controller/state", lambda m: modes.append(m.mode), qos)
    pub = node.create_publisher(Odometry, "pose/odometry", qos)
    try:
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert pub.get_subscription_count() == 1, ctrl.stderr.read()[-3000:] if ctrl.poll() is not None else ""
        x = np.array([0.0, math.radians(21.0), 0.0, 0.0])
        P = np.diag([1e-8, 1e-6, 1e-6, 1e-4])

        def send(k: int, alpha: float) -> None:
            x[1] = alpha
            msg = {"header": {"stamp_ns": time.time_ns(), "frame_id": "base_link"}, "child_frame_id": "top_plate",
                   **odometry_fields("ekf2", np.array([0.0, 0.0, alpha]), x, P)}  # fmt: skip
            pub.publish(cdr.encode("nav_msgs/msg/Odometry", msg))
            rclpy.spin_once(node, timeout_sec=0.0)
            time.sleep(0.001)

        for k in range(600):  # 0.6 s of good poses
            send(k, math.radians(21.0))
        n_good = len(got)
        for k in range(600, 700):  # 0.1 s of NaN poses
            send(k, math.nan)
        end = time.monotonic() + 1.0  # then silence: stale
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        ctrl.send_signal(signal.SIGINT)
        try:
            ctrl.wait(timeout=15)
        except subprocess.TimeoutExpired:
            ctrl.kill()
    v = np.asarray(got)
    assert n_good > 60 and len(v) > n_good  # 200 Hz ticks
    assert np.all(np.isfinite(v)) and v.min() >= 0.0 and v.max() <= V_MAX
    assert v[:n_good].max() > 0.0  # regulating before the fault
    assert "stopped" in modes and got[-1] == (0.0, 0.0)

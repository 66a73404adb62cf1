"""The managed nodes' transitions, driven as tplat run drives them (lifecycle_msgs services)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros


def _start(module: str, params: dict, env: dict) -> subprocess.Popen:
    args = [sys.executable, "-m", module, "--ros-args", "-r", "__ns:=/tplat"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_configure_activate_deactivate_cleanup_shutdown(ros_env):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from tplat_sensing.ros.lifecycle_client import LifecycleClient

    procs = {"sensing": _start("tplat_sensing.ros.sensing_node", {"autostart": False}, ros_env),
             "hardware": _start("tplat_sim.ros.hardware_node", {"autostart": False, "scene": "steps",
                                                                "duration": 30.0, "start_delay": 0.0}, ros_env)}  # fmt: skip
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("lifecycle_test", context=ctx)
    client = LifecycleClient(node, alive=lambda: all(p.poll() is None for p in procs.values()))
    poses: list[int] = []
    diag: list[dict] = []
    node.create_subscription(Odometry, "/tplat/pose/odometry", lambda m: poses.append(m.header.stamp.sec), 100)
    node.create_subscription(String, "/tplat/pose/diagnostics", lambda m: diag.append(json.loads(m.data)), 10)
    ex: SingleThreadedExecutor = client.executor
    sensing, hardware = "/tplat/sensing", "/tplat/hardware"

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)

    try:
        assert client.wait_for([sensing, hardware], 60.0) == []
        # what tplat run waits for before the first transition when it records: a subscriber on transition_event
        events = [f"{sensing}/transition_event", f"{hardware}/transition_event"]
        assert client.wait_subscribed(events, 0.3) == events
        from lifecycle_msgs.msg import TransitionEvent

        transitions: list[str] = []
        node.create_subscription(TransitionEvent, events[1], lambda m: transitions.append(m.goal_state.label), 10)
        assert client.wait_subscribed([events[1]], 30.0) == []
        assert client.state([sensing, hardware]) == {sensing: "unconfigured", hardware: "unconfigured"}
        assert node.count_publishers("/tplat/pose/odometry") == 0  # construction makes no entity
        assert client.change([sensing, hardware], "configure") == {sensing: True, hardware: True}
        spin(0.2)
        assert transitions == ["configuring", "inactive"]
        assert client.state([sensing, hardware]) == {sensing: "inactive", hardware: "inactive"}
        # the same from the command line (tplat lifecycle, for want of ros2 lifecycle)
        cli = subprocess.run([sys.executable, "-m", "tplat_sensing.cli", "lifecycle", sensing], capture_output=True,
                             text=True, timeout=60, env=ros_env)  # fmt: skip
        assert cli.returncode == 0 and cli.stdout.strip() == "/tplat/sensing: inactive", cli.stderr
        gone = subprocess.run([sys.executable, "-m", "tplat_sensing.cli", "lifecycle", "/tplat/nobody", "activate",
                               "--timeout", "1"], capture_output=True, text=True, timeout=60, env=ros_env)  # fmt: skip
        assert gone.returncode == 1 and "no managed node /tplat/nobody answers" in gone.stderr
        spin(0.5)
        assert not poses  # configured, not active: nothing published
        assert client.change([sensing], "activate")[sensing] and client.change([hardware], "activate")[hardware]
        spin(2.0)
        assert len(poses) > 500, len(poses)  # 1 kHz poses flow
        # deactivate the sensing node: it stops publishing, keeps its filter
        assert client.change([sensing], "deactivate")[sensing]
        spin(0.3)
        n_off = len(poses)
        spin(1.0)
        assert len(poses) == n_off and client.state([sensing])[sensing] == "inactive"
        before = [d for d in diag if d["state"] == "inactive"]
        assert before and before[-1]["dropped_inactive"] > 100  # the blocks of the pause were dropped, counted
        updates_before = before[-1]["updates"]
        assert client.change([sensing], "activate")[sensing]
        spin(1.5)
        assert len(poses) > n_off + 500
        after = [d for d in diag if d["state"] == "active"][-1]
        assert after["updates"] > updates_before >= n_off - 50  # the same filter's count went on
        # deactivate the hardware: the rig holds its clock, so no poses; activate resumes it
        assert client.change([hardware], "deactivate")[hardware]
        # under load the sensing node still works off the blocks queued before the pause: wait till they are done
        quiet_until = time.monotonic() + 20.0
        n_hold = -1
        while n_hold != len(poses) and time.monotonic() < quiet_until:
            n_hold = len(poses)
            spin(0.3)
        spin(0.8)
        assert len(poses) == n_hold
        assert client.change([hardware], "activate")[hardware]
        spin(1.0)
        assert len(poses) > n_hold + 300
        # cleanup releases the node's entities; shutdown finalizes it
        assert client.change([sensing], "deactivate")[sensing] and client.change([sensing], "cleanup")[sensing]
        spin(0.5)
        assert client.state([sensing])[sensing] == "unconfigured"
        assert node.count_publishers("/tplat/pose/odometry") == 0
        assert client.change([sensing], "configure")[sensing]  # and can be configured again
        assert client.change([sensing], "shutdown")[sensing] and client.state([sensing])[sensing] == "finalized"
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        errs = {k: p.communicate(timeout=20)[1] for k, p in procs.items()}
    assert all(p.returncode in (0, -signal.SIGINT) for p in procs.values()), errs
    assert "Traceback" not in errs["sensing"] + errs["hardware"], errs

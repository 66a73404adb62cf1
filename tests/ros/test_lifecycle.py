"""The managed nodes' transitions, driven as tplat run drives them (lifecycle_msgs services)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def _start(module: str, params: dict, env: dict) -> subprocess.Popen:
    args = [sys.executable, "-m", module, "--ros-args", "-r", "__ns:=/tplat"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_configure_activate_deactivate_cleanup_shutdown(ros_env):
    """Each transition's effect, checked on what a loaded host cannot stretch: conditions waited for with
    deadlines, and the pauses on the poses' stamps (the rig's sample clock), not "nothing arrived within
    a fixed wall-clock window", which a starved subscriber or a backlog of queued blocks can break."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from tplat_sensing.ros.lifecycle_client import LifecycleClient
    from tplat_sim.offline import DEFAULT_BLOCK_SIZE

    procs = {"sensing": _start("tplat_sensing.ros.sensing_node", {"autostart": False}, ros_env),
             "hardware": _start("tplat_sim.ros.hardware_node", {"autostart": False, "scene": "steps",
                                                                "duration": 60.0, "start_delay": 0.0}, ros_env)}  # fmt: skip
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("lifecycle_test", context=ctx)
    client = LifecycleClient(node, alive=lambda: all(p.poll() is None for p in procs.values()))
    stamps: list[int] = []  # each pose's header stamp [ns]: the rig's sample clock
    arrived: list[float] = []  # when it arrived here (monotonic [s])

    def on_pose(m: Odometry) -> None:
        stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
        arrived.append(time.monotonic())

    diag: list[dict] = []
    node.create_subscription(Odometry, "/tplat/pose/odometry", on_pose, 100)
    node.create_subscription(String, "/tplat/pose/diagnostics", lambda m: diag.append(json.loads(m.data)), 10)
    ex: SingleThreadedExecutor = client.executor
    sensing, hardware = "/tplat/sensing", "/tplat/hardware"
    block_s = DEFAULT_BLOCK_SIZE / 10_000.0  # the rig's 10 kHz samples, one block

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)

    def spin_until(done, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end and client.alive():
            ex.spin_once(timeout_sec=0.02)
        return bool(done())

    def spin_until_quiet(quiet: float, timeout: float = 30.0) -> bool:
        """Until no pose arrived for ``quiet`` seconds (the sensing node has worked off its queue)."""
        return spin_until(lambda: time.monotonic() - (arrived[-1] if arrived else 0.0) > quiet, timeout)

    def widest_gap(first: int) -> float:
        """The widest step between consecutive pose stamps from pose ``first`` on [s]."""
        return float(np.diff(np.asarray(stamps[first:], np.int64)).max()) / 1e9

    try:
        assert client.wait_for([sensing, hardware], 60.0) == []
        # what tplat run waits for before the first transition when it records: a subscriber on transition_event
        events = [f"{sensing}/transition_event", f"{hardware}/transition_event"]
        assert client.wait_subscribed(events, 0.3) == events
        from lifecycle_msgs.msg import TransitionEvent

        transitions: list[str] = []
        node.create_subscription(TransitionEvent, events[1], lambda m: transitions.append(m.goal_state.label), 10)
        assert client.wait_subscribed([events[1]], 30.0) == []
        assert spin_until(lambda: node.count_publishers(events[1]) >= 1)  # the hardware's end discovered too
        assert client.state([sensing, hardware]) == {sensing: "unconfigured", hardware: "unconfigured"}
        assert node.count_publishers("/tplat/pose/odometry") == 0  # construction makes no entity
        assert client.change([sensing, hardware], "configure") == {sensing: True, hardware: True}
        assert spin_until(lambda: len(transitions) >= 2, 10.0), transitions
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
        assert not stamps  # configured, not active: nothing is published at all
        assert client.change([sensing], "activate")[sensing] and client.change([hardware], "activate")[hardware]
        assert spin_until(lambda: len(stamps) > 500), len(stamps)  # 1 kHz poses flow

        # deactivate the sensing node: it drops the rig's blocks (counted), publishes nothing, keeps its filter
        n_diag = len(diag)
        assert client.change([sensing], "deactivate")[sensing]
        paused = lambda: [d for d in diag[n_diag:] if d["state"] == "inactive" and d["dropped_inactive"] > 250]  # noqa: E731
        assert spin_until(paused), diag[n_diag:]  # half a second of the rig's blocks dropped
        assert client.state([sensing])[sensing] == "inactive"
        before = paused()[-1]
        n_off = len(stamps)
        assert before["updates"] >= n_off  # every pose that arrived came from this filter's updates
        assert client.change([sensing], "activate")[sensing]
        assert spin_until(lambda: len(stamps) > n_off + 500), (len(stamps), n_off)
        # while inactive, no pose: the stamps skip at least the blocks the node dropped (the rig ran on)
        assert widest_gap(0) >= (before["dropped_inactive"] - 2) * block_s, (widest_gap(0), before)
        n_diag = len(diag)
        assert spin_until(lambda: [d for d in diag[n_diag:] if d["state"] == "active"])
        after = [d for d in diag[n_diag:] if d["state"] == "active"][-1]
        assert after["updates"] > before["updates"]  # the same filter's count went on, not a new one

        # deactivate the hardware: the rig holds its sample clock (no samples, so no poses) and resumes it on
        # the wall clock, so the stamps after the pause skip about as long as the pause lasted
        n_on = len(stamps)
        assert client.change([hardware], "deactivate")[hardware]
        held = time.monotonic()
        # the pose flow stops: the sensing node works off the blocks queued before the pause, then is quiet
        assert spin_until_quiet(1.0), (len(stamps) - n_on, time.monotonic() - held)
        spin(max(0.0, held + 2.0 - time.monotonic()))
        pause = time.monotonic() - held
        n_hold = len(stamps)
        assert client.change([hardware], "activate")[hardware]
        assert spin_until(lambda: len(stamps) > n_hold + 300), (len(stamps), n_hold)
        assert widest_gap(n_on) >= 0.8 * pause, (widest_gap(n_on), pause)

        # cleanup releases the node's entities; shutdown finalizes it
        assert client.change([sensing], "deactivate")[sensing] and client.change([sensing], "cleanup")[sensing]
        assert client.state([sensing])[sensing] == "unconfigured"
        assert spin_until(lambda: node.count_publishers("/tplat/pose/odometry") == 0, 10.0)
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

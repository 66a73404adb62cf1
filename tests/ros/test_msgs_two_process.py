"""Two real OS processes exchange every tplat_msgs message over rclpy / Fast DDS.

AmplifierBlock, VoltageCommand, TrackedLengths, PlantState, DeaEstimate, EstimatorHealth and
ControllerState.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

PEER = Path(__file__).with_name("msg_peer.py")
pytestmark = pytest.mark.ros


def test_each_message_crosses_processes():
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(50, 99)), ROS_LOCALHOST_ONLY="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")  # fmt: skip
    sub = subprocess.Popen(
        [sys.executable, str(PEER), "sub"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    pub = subprocess.Popen(
        [sys.executable, str(PEER), "pub"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
    )
    try:
        out, err = sub.communicate(timeout=40)
    finally:
        pub.terminate()
        try:
            pub.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pub.kill()
    assert sub.returncode == 0, f"subscriber got too little: {out}\n{err}"
    got = json.loads(out.strip().splitlines()[-1])
    b = got["block"]
    assert b["stamp"] == [12, 345] and b["frame_id"] == "tplat"
    assert b["sequence"] == 2**40 + 7
    assert b["sample_rate"] == 10000.0 and b["num_channels"] == 2 and b["samples_per_channel"] == 3
    assert b["voltage"] == pytest.approx([1.0, 2.0, 3.0, 4.0, 5.0, 6.5])
    assert b["current"] == pytest.approx([1e-4, -2e-4, 3e-4, 0.0, 5e-6, -6e-6], rel=1e-6)
    assert b["status"] == [1, 8 | 16]
    assert got["command"] == {"stamp": 99, "voltage": [2500.0, 0.0]}
    assert got["lengths"] == {"stamp": 7, "pivot_distance": [0.0433, 0.0451], "stddev": 2.8e-5}
    assert got["state"]["stamp"] == 8 and got["state"]["q"] == [0.001, -0.002, 0.3]
    assert got["state"]["capacitance"] == [1.7e-9, 1.76e-9] and got["state"]["external_force"] == [0.1, 0.0, 0.0]
    e = got["estimate"]
    assert e["stamp"] == 9 and e["health"] == [1, 0] and e["skipped_samples"] == 3 and e["lost_blocks"] == 2**35
    assert e["resistance"] == [2000.0, 2001.0] and e["covariance_trace"] == [1e9, 2e9]
    assert got["health"] == {"stamp": 10, "nis": 2.5, "resets": 1, "updates": 2**31 + 5}
    c = got["controller"]
    assert c["stamp"] == 11 and c["mode"] == "capture" and c["well"] == -1 and c["target_well"] == 1
    assert c["saturated"] is True and c["switch_impossible"] is False and c["attempts"] == 2 and c["delta_v"] == -2999.0


def test_every_message_of_the_package_is_exchanged():
    """A new .msg in tplat_msgs must be added to msg_peer.py (and to the CDR codec if it is recorded)."""
    msgs = {p.stem for p in (Path(__file__).parents[2] / "src/tplat_msgs/msg").glob("*.msg")}
    assert msgs == {"AmplifierBlock", "VoltageCommand", "TrackedLengths", "PlantState", "DeaEstimate", "EstimatorHealth",
                    "ControllerState"}  # fmt: skip

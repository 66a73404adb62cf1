"""SROS2 with these wheels: their Fast DDS has no security libraries, and a node asked for security must not start.

The check that matters is the second half: ROS_SECURITY_ENABLE=true with Enforce must never
give a node that runs unencrypted. The certificates here are garbage on purpose: a Fast DDS
built with -DSECURITY=ON would reject them too, so the test holds on either build, and the
message says which case this is.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

PROBE = """
import rclpy
rclpy.init()
try:
    rclpy.create_node("security_probe")
except Exception as exc:
    print("REFUSED", exc)
else:
    print("STARTED")
rclpy.shutdown()
"""


def test_a_node_asked_for_security_does_not_start_without_it(tmp_path):
    enclave = tmp_path / "keystore" / "enclaves" / "tplat"
    enclave.mkdir(parents=True)
    for name in ("identity_ca.cert.pem", "cert.pem", "key.pem", "governance.p7s", "permissions.p7s",
                 "permissions_ca.cert.pem"):  # fmt: skip
        (enclave / name).write_text("not a certificate\n")
    env = dict(os.environ, ROS_SECURITY_ENABLE="true", ROS_SECURITY_STRATEGY="Enforce",
               ROS_SECURITY_KEYSTORE=str(tmp_path / "keystore"), ROS_SECURITY_ENCLAVE_OVERRIDE="/tplat",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=120).stdout
    assert out.startswith("REFUSED"), out
    assert "doesn't have the security libraries" in out  # these wheels: SROS2 cannot be had, see README

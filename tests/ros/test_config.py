"""config/*.yaml are what the nodes load, and they say what the nodes declare."""

from __future__ import annotations

import array
import importlib
import subprocess
import sys

import pytest
import yaml

pytestmark = pytest.mark.ros

#: parameters every rclpy node declares itself
ROS_OWN = {"use_sim_time", "start_type_description_service"}

NODES = {"hardware": "tplat_sim.ros.hardware_node:HardwareNode", "camera": "tplat_sim.ros.camera_node:CameraNode",
         "sensing": "tplat_sensing.ros.sensing_node:SensingNode", "lengths": "tplat_sensing.ros.lengths_node:LengthsNode",
         "pose": "tplat_sensing.ros.pose_node:PoseNode",
         "controller": "tplat_sensing.ros.controller_node:ControllerNode"}  # fmt: skip


def _plain(v):
    return list(v) if isinstance(v, (list, tuple, array.array)) else v


def test_every_node_yaml_matches_its_declared_defaults(ros_env):
    """Each node is built with no parameters given; what it declares equals its config YAML, key for key."""
    import rclpy

    from tplat_sim.ros.launch import config_file

    rclpy.init()
    try:
        for name, target in NODES.items():
            module, cls = target.split(":")
            node = getattr(importlib.import_module(module), cls)()
            try:
                declared = {k: _plain(p.value) for k, p in node._parameters.items() if k not in ROS_OWN}
            finally:
                node.destroy_node()
            doc = yaml.safe_load(config_file(name).read_text())
            assert list(doc) == [f"/**/{name}"], f"{name}: keyed by the node name in any namespace"
            in_yaml = {k: _plain(v) for k, v in doc[f"/**/{name}"]["ros__parameters"].items()}
            assert set(in_yaml) == set(declared), f"{name}: yaml-only {set(in_yaml) - set(declared)}, " \
                                                  f"undocumented {set(declared) - set(in_yaml)}"  # fmt: skip
            for k, v in declared.items():
                assert in_yaml[k] == v and type(in_yaml[k]) is type(v), (
                    f"{name}.{k}: yaml {in_yaml[k]!r}, declared {v!r}"
                )
    finally:
        rclpy.shutdown()


def test_a_namespaced_node_loads_its_yaml(tmp_path, ros_env):
    """The packaged file's keys reach a node under a namespace (a bare key would match only the root one)."""
    from tplat_sim.ros.launch import config_file

    text = config_file("hardware").read_text().replace("duration: 0.0", "duration: 0.1")
    params = tmp_path / "hw.yaml"
    params.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "tplat_sim.ros.hardware_node", "--ros-args", "-r", "__ns:=/tplat",
                           "--params-file", str(params)], capture_output=True, text=True, timeout=60, env=ros_env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "scene done: 50 blocks" in proc.stderr  # 0.1 s at 2 ms per block: the file's duration was used

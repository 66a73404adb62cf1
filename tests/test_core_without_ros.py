"""The core (models, analyses, simulator) imports and runs without ROS."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import sys
import tplat_sensing.params, tplat_sensing.models.rdea, tplat_sensing.models.tplatform
import tplat_sensing.models.kernels, tplat_sensing.models.equilibria
import tplat_sim.mechanics, tplat_sim.analysis.bistability, tplat_sim.analysis.dynamics, tplat_sim.cli
bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'tplat_msgs', 'rosidl_runtime_py'))
print(','.join(bad))
"""


def test_core_imports_no_ros():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"ROS modules imported by the core: {out}"

"""What the bootstrap installs for the user: the tplat command on the venv's PATH."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def test_tplat_command_in_venv_bin():
    cmd = Path(sys.prefix) / "bin" / "tplat"
    assert cmd.is_file() and os.access(cmd, os.X_OK), f"{cmd} missing: scripts/bootstrap.sh writes it"
    proc = subprocess.run([str(cmd), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "replay" in proc.stdout and "demo" in proc.stdout


def test_tplat_sensing_alone_replays_a_bag(tmp_path):
    """A venv with tplat_sensing (and tplat_msgs) but not tplat_sim: `tplat` has the sensing verbs and replays a bag.

    The venv takes the pinned third-party packages from this one (links, no download) and
    pip-installs tplat_sensing from its source, as a lab would on a machine without the simulator.
    Editable: the compiled numba kernels are cached beside the source, and a copy would compile
    them all again (about 35 s of this machine's time, the first run of a fresh install).
    """
    root = Path(__file__).resolve().parents[1]
    fresh = tmp_path / "venv"
    subprocess.run([sys._base_executable, "-m", "venv", "--without-pip", str(fresh)], check=True, timeout=120)
    ours = Path(sys.prefix) / "lib" / "python3.11" / "site-packages"
    site = fresh / "lib" / "python3.11" / "site-packages"
    for entry in ours.iterdir():  # everything but the editable tplat_sensing / tplat_sim and their path files
        name = entry.name.lower()
        if name.startswith(
            ("tplat_sensing", "tplat-sensing", "tplat_sim", "tplat-sim", "easy-install", "__editable__")
        ):
            continue
        (site / entry.name).symlink_to(entry)
    py = fresh / "bin" / "python"
    pip = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--no-index", "--no-compile",
                          "--editable", str(root / "src" / "tplat_sensing")], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert pip.returncode == 0, pip.stderr[-2000:]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    probe = subprocess.run([str(py), "-c", "import importlib.util as u; print(u.find_spec('tplat_sim') is None)"],
                           capture_output=True, text=True, env=env, cwd=tmp_path)  # fmt: skip
    assert probe.stdout.strip() == "True", "tplat_sim is importable in the sensing-only venv"
    tplat = fresh / "lib" / "tplat_sensing" / "tplat"  # ament_python's script_dir (setup.cfg), as colcon installs it
    assert tplat.is_file(), sorted(p.name for p in fresh.rglob("tplat*"))
    helptext = subprocess.run([str(tplat), "--help"], capture_output=True, text=True, env=env,
                              cwd=tmp_path, timeout=120)  # fmt: skip
    assert helptext.returncode == 0, helptext.stderr
    assert "replay" in helptext.stdout and "calibrate" in helptext.stdout and "demo" not in helptext.stdout
    assert "only tplat_sensing's verbs are installed" in helptext.stdout
    proc = subprocess.run([str(tplat), "replay", str(root / "bags" / "stairs"), "--json"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    res = json.loads(proc.stdout)
    assert res["estimator"] == "ekf2" and res["calibration"] == "calibration_reference.yaml" and not res["diverged"]
    assert res["rms"]["alpha_deg"] < 1.0

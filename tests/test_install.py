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

"""Rewrite the ROS 2 wheels' CMake files to point at this interpreter.

The Kilted wheels on PyPI export CMake config files that name the wheel
builder's Python (``/opt/python/cp311-cp311/...``). colcon then fails to find
Python.h and numpy's headers. This rewrites those two prefixes in the venv's
``share/**/*.cmake`` to the running interpreter's include dir and numpy's
include dir. Idempotent: a file is only rewritten when it still contains an
old prefix. See ../shared/ros2-pip.md.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

OLD_PY_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
OLD_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def main() -> int:
    site = Path(sysconfig.get_paths()["purelib"])
    new_py = sysconfig.get_paths()["include"]
    new_np = numpy.get_include()
    changed = 0
    for root in {site, Path(sys.prefix) / "share"}:
        if not root.is_dir():
            continue
        for path in root.rglob("*.cmake"):
            try:
                text = path.read_text()
            except (OSError, UnicodeDecodeError):
                continue
            if OLD_NUMPY_INCLUDE not in text and OLD_PY_INCLUDE not in text:
                continue
            text = text.replace(OLD_NUMPY_INCLUDE, new_np).replace(OLD_PY_INCLUDE, new_py)
            path.write_text(text)
            changed += 1
    print(f"fix_ros_cmake_prefixes: rewrote {changed} CMake file(s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

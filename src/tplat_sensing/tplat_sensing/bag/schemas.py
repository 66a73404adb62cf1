"""ros2msg schema texts (message definition plus dependencies) as rosbag2 writes them in MCAP.

A schema is the type's .msg text followed, for each dependency, by a line of 80
``=``, a line ``MSG: pkg/Type`` and that type's text. The standard types' texts
are vendored in ``msgdefs/`` (copied from the ROS 2 Kilted packages). tplat_msgs
texts are read from the source package (one source of truth): the checkout's
``src/tplat_msgs/msg`` or the installed share directory found on AMENT_PREFIX_PATH.
"""

from __future__ import annotations

import os
import re
from functools import cache
from importlib import resources
from pathlib import Path

__all__ = ["schema_text", "msg_text"]

_SEP = "=" * 80
_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring",
}  # fmt: skip


def _tplat_msgs_dirs() -> list[Path]:
    dirs = [Path(__file__).resolve().parents[3] / "tplat_msgs" / "msg"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / "tplat_msgs" / "msg")
    return dirs


@cache
def msg_text(full_type: str) -> str:
    """The .msg text of ``pkg/msg/Type`` or ``pkg/Type``."""
    pkg, _, name = full_type.replace("/msg/", "/").partition("/")
    if pkg == "tplat_msgs":
        for d in _tplat_msgs_dirs():
            f = d / f"{name}.msg"
            if f.is_file():
                return f.read_text()
        raise FileNotFoundError(f"{full_type}: .msg not found in {', '.join(map(str, _tplat_msgs_dirs()))}")
    return resources.files("tplat_sensing.bag").joinpath("msgdefs", pkg, f"{name}.msg").read_text()


def _deps(pkg: str, text: str) -> list[str]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line.split()[0]:
            continue
        ftype = re.sub(r"\[.*\]$", "", line.split()[0])
        ftype = re.sub(r"<=\d+$", "", ftype)
        if ftype in _PRIMITIVES or (len(line.split()) > 2 and line.split()[2].startswith("=")):
            continue
        if "/" not in ftype:
            ftype = f"{pkg}/{ftype}" if ftype != "Header" else "std_msgs/Header"
        out.append(ftype)
    return out


@cache
def schema_text(full_type: str) -> str:
    """Complete ros2msg schema of ``pkg/msg/Type`` with all dependencies (depth first, once each)."""
    pkg = full_type.split("/")[0]
    root = msg_text(full_type)
    seen: list[str] = []

    def visit(t: str, text: str) -> None:
        for dep in _deps(t.split("/")[0], text):
            if dep not in seen:
                seen.append(dep)
                visit(dep, msg_text(dep))

    visit(pkg, root)
    parts = [root.rstrip("\n")]
    for dep in seen:
        parts.append(f"{_SEP}\nMSG: {dep}\n{msg_text(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"

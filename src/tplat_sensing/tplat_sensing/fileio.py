"""Writes that a killed process cannot leave half done (a temporary file beside the target, then a rename); YAML reads."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import yaml

#: libyaml's safe loader where PyYAML was built with it (the wheels are), else the pure-Python one
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_yaml(text: str) -> Any:
    """``yaml.safe_load`` through libyaml: the same documents, about 10x faster (a 1000-line calibration file
    took 0.06 s in pure Python, a quarter of a replay's start-up). Raises ``yaml.YAMLError`` as safe_load does."""
    return yaml.load(text, Loader=_SAFE_LOADER)


def _tmp_beside(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial" + path.suffix, dir=path.parent)
    os.close(fd)
    return Path(tmp)


def atomic_write_text(path: str | Path, text: str) -> Path:
    path = Path(path)
    tmp = _tmp_beside(path)
    try:
        tmp.write_text(text)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig`` to a temporary file (same format as ``path``), then rename it onto ``path``."""
    path = Path(path)
    tmp = _tmp_beside(path)
    try:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kwargs)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path

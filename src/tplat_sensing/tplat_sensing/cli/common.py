"""What every ``tplat`` verb group shares: argument types, output checks, JSON, errors and exit statuses.

Exit statuses (README, "Bad input"): 2 for usage (a bad option, number, name or path, an
output that exists without ``--force``, a scene or calibration value out of range), 1 for
damaged data (a bag that is cut off or fails its checks) and for a calibration the data do
not support. :func:`exit_status` maps an exception to its status; an exception class of
another package takes part by having an ``exit_status`` attribute.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

from tplat_sensing.bag.cdr import CdrError
from tplat_sensing.bag.reader import BagError
from tplat_sensing.bag.writer import BagWriteError
from tplat_sensing.calibration import CalibrationError
from tplat_sensing.params import ParameterError

__all__ = ["PROCESS_STARTED", "DEFAULT_OUT", "DURATION", "SEED", "BLOCK_SIZE", "MAX_EVALS", "MAX_DURATION_S",
           "exit_status", "ParameterError"]  # fmt: skip


def _process_started() -> float:
    """``time.perf_counter()`` at the start of this process (Linux /proc), else at the import of this module.

    ``replay``'s real_time_factor counts from here: interpreter start-up and imports included.
    """
    try:
        ticks = os.sysconf("SC_CLK_TCK")
        with open("/proc/self/stat") as fh:
            start = int(fh.read().rsplit(")", 1)[1].split()[19]) / ticks
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return time.perf_counter() - max(0.0, uptime - start)
    except (OSError, ValueError, IndexError):
        return time.perf_counter()


PROCESS_STARTED = _process_started()


def _plain_json(o: Any) -> Any:
    """numpy values as Python ones, and NaN/Inf as null: the JSON we print is always valid JSON."""
    if isinstance(o, dict):
        return {k: _plain_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain_json(v) for v in o]
    if hasattr(o, "tolist"):
        return _plain_json(o.tolist())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _dumps(o: Any) -> str:
    return json.dumps(_plain_json(o), allow_nan=False)


def _one_line(exc: BaseException) -> str:
    """An error message on one line, whatever the user's input put into it."""
    return " ".join(str(exc).split("\n"))


def _number(lo: float, hi: float, *, integer: bool = False, unit: str = "") -> Any:
    """An argparse type: a finite number in [lo, hi] (one-line usage error otherwise, exit status 2)."""

    def parse(text: str) -> float | int:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if integer and (not v.is_integer() or "." in text or "e" in text.lower()):
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
        if not math.isfinite(v) or not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text} is outside {lo:g} .. {hi:g}{unit}")
        return int(v) if integer else v

    return parse


#: longest scene a command simulates or runs (a day; a 1e9 s request would be about 240 TB of bag)
MAX_DURATION_S = 86400.0


DURATION = _number(0.01, MAX_DURATION_S, unit=" s")


SEED = _number(0, 2**32 - 1, integer=True)


BLOCK_SIZE = _number(1, 10000, integer=True)


MAX_EVALS = _number(1, 100000, integer=True)


def _check_outputs(args: argparse.Namespace, *paths: str | None) -> None:
    """Before any work: an output that exists is replaced only with --force (one-line error otherwise)."""
    for p in paths:
        if p is None:
            continue
        if Path(p).is_dir() and not Path(p, "metadata.yaml").is_file():
            raise ParameterError(f"{p}: is a directory")
        if Path(p).exists() and not args.force:
            raise ParameterError(f"{p} exists; --force replaces it")


def _check_report_dir(args: argparse.Namespace, default: Path) -> None:
    """Before any work: a named --out directory that already holds files is written into only with --force.

    The default directories under out/ are the tools' own scratch space and are refreshed
    (``make demo`` stays idempotent); every file is written to a temporary name and renamed.
    """
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{out}: is not a directory")
    if out.resolve() == default.resolve():
        return
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise ParameterError(f"{out} is not empty; --force writes into it (replacing this command's files)")


def _add_truncation_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--allow-truncated", action="store_true",
                   help="use what a truncated or damaged bag holds before the damage (a loud warning; JSON "
                        "'truncated': true) instead of refusing it")  # fmt: skip


def _load_bag(args: argparse.Namespace, progress: Any = None) -> Any:
    """The bag of ``args.bag``, read once; a truncated one only with --allow-truncated, and then loudly."""
    from tplat_sensing.bag.data import load_bag

    data = load_bag(args.bag, progress=progress, allow_truncated=args.allow_truncated)
    if data.truncated:
        print(f"tplat: WARNING: {args.bag} is truncated or damaged ({data.problem}); using the "
              f"{data.duration:.1f} s of samples before it", file=sys.stderr)  # fmt: skip
    return data


def _namespace(text: str) -> str:
    """A ROS 2 namespace: tokens of letters, digits and '_', not starting with a digit, separated by '/'."""
    tokens = text.strip("/").split("/")
    if not text.strip("/") or not all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", t) for t in tokens) or "__" in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not a valid ROS namespace (e.g. tplat, tplat1, lab/tplat2)")
    return text.strip("/")


class _ProgressBar:
    """One status line on stderr (a TTY): stage and percentage, shown after 2 s, redrawn at most 5 times a second."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.last = 0.0
        self.shown = False

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.monotonic()
        if now - self.t0 < 2.0 or now - self.last < 0.2:
            return
        self.last, self.shown = now, True
        n = int(30 * fraction)
        print(f"\r  [{'#' * n}{'.' * (30 - n)}] {100 * fraction:3.0f} %  {stage:40s}", end="", file=sys.stderr,
              flush=True)  # fmt: skip

    def close(self) -> None:
        if self.shown:
            print("\r" + " " * 80 + "\r", end="", file=sys.stderr, flush=True)


#: the tools' own scratch directory (refreshed by default runs)
DEFAULT_OUT = Path("out")


def exit_status(exc: BaseException) -> int | None:
    """The exit status of an error that the CLI reports in one line; None for one it does not know (a bug)."""
    if isinstance(exc, (BagError, CalibrationError)):
        return int(exc.exit_status)
    if isinstance(exc, (ParameterError, BagWriteError, CdrError)):
        return 2
    status = getattr(exc, "exit_status", None)  # e.g. tplat_sim's SceneError (2), TensileDataError (1 or 2)
    return int(status) if isinstance(status, int) and isinstance(exc, ValueError) else None


def report(exc: BaseException) -> None:
    print(f"tplat: error: {_one_line(exc)}", file=sys.stderr)


def _domain_id(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= v <= 232:
        raise argparse.ArgumentTypeError(f"{v} is outside the ROS domain ids 0..232")
    return v


def _add_network_args(p: argparse.ArgumentParser) -> None:
    """The options of every command that talks to nodes: on this host only unless the environment opens it."""
    p.add_argument("--domain-id", type=_domain_id, metavar="N",
                   help="ROS_DOMAIN_ID of the nodes (default: the environment's, else 0); discovery stays on "
                        "localhost unless ROS_AUTOMATIC_DISCOVERY_RANGE is set (README, Network)")  # fmt: skip

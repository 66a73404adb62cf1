"""The ``tplat`` command: one verb group per package, as ros2cli does it.

tplat_sensing owns ``replay``, ``calibrate``, ``tune`` and ``bag`` (info, import, export, view), one
module per verb group, each with its parser: :mod:`~tplat_sensing.cli.bag`,
:mod:`~tplat_sensing.cli.calibrate` (calibrate and tune), :mod:`~tplat_sensing.cli.replay`. That is all a lab with a real rig needs, and it works with
tplat_sensing (and tplat_msgs) installed alone. Other packages add their verbs through the
entry-point group :data:`COMMAND_GROUP` (``tplat.commands``): each entry point is a
``register(subparsers, groups)`` function. tplat_sim's (``sim = tplat_sim.cli:register``) adds
analyze, sim, run, soak, record, demo, control, study, stress, bench, identify and ``bag plot``.
Shared options, types and error handling live in :mod:`tplat_sensing.cli.common`.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points
from typing import Any

from tplat_sensing.cli import bag, calibrate, lifecycle, replay
from tplat_sensing.cli.common import exit_status, report

__all__ = ["COMMAND_GROUP", "build_parser", "main"]

COMMAND_GROUP = "tplat.commands"

#: tplat_sensing's verbs that no other package's verb group extends (only ``bag`` is shared, through
#: ``groups``): their command lines are parsed without the entry-point scan and the plugins' imports
#: (60-100 ms of every such command; a test holds the set to the parser's)
SELF_CONTAINED_VERBS = frozenset({"replay", "calibrate", "tune", "lifecycle"})

Register = Callable[[Any, dict[str, Any]], None]


def _plugins(extra: Sequence[Register]) -> tuple[list[Register], list[str]]:
    """``extra``, then the registered verb groups of the installed packages; and those that failed to load."""
    found: list[Register] = list(extra)
    broken: list[str] = []
    for ep in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        try:
            fn = ep.load()
        except Exception as exc:  # an installed package whose verbs cannot load: say so in --help, run the rest
            broken.append(f"{ep.name} ({ep.value}): {type(exc).__name__}: {exc}")
            continue
        if fn not in found:
            found.append(fn)
    return found, broken


def build_parser(extra: Sequence[Register] = (), *, load_plugins: bool = True) -> argparse.ArgumentParser:
    """tplat_sensing's verbs, then every group of ``extra`` and (``load_plugins``) of the ``tplat.commands`` entry points."""
    plugins, broken = _plugins(extra) if load_plugins else (list(extra), [])
    epilog = None
    if not plugins:
        epilog = "only tplat_sensing's verbs are installed (tplat_sim adds sim, run, analyze, ...)"
    if broken:
        epilog = "verb groups that failed to load: " + "; ".join(broken)
    ap = argparse.ArgumentParser(prog="tplat", description="tplat: self-sensing T-Platform tools", epilog=epilog)
    sub = ap.add_subparsers(dest="command", required=True)
    groups: dict[str, Any] = {}
    for group in (bag, calibrate, replay, lifecycle):  # tplat_sensing's own verb groups
        group.register(sub, groups)
    for register in plugins:
        register(sub, groups)
    return ap


def main(argv: list[str] | None = None, extra: Sequence[Register] = ()) -> int:
    """The ``tplat`` console script: parse, run the verb, report a known error in one line with its exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    own = bool(argv) and argv[0] in SELF_CONTAINED_VERBS  # (``tplat replay ...``: no other package's verbs needed)
    args = build_parser(extra, load_plugins=not own).parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("tplat: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our stdout went away (``tplat ... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # as a shell reports a process killed by SIGPIPE
    except Exception as exc:
        status = exit_status(exc)
        if status is None:
            raise
        report(exc)
        return status


if __name__ == "__main__":
    sys.exit(main())

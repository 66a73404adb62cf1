"""``tplat bag info|import|export|view``: what a bag holds, real recordings in and out, its 3D view as a PNG."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.cli.common import (
    DEFAULT_OUT,
    _check_outputs,
    _dumps,
)
from tplat_sensing.params import ParameterError


def cmd_bag_info(args: argparse.Namespace) -> int:
    from tplat_sensing.bag.reader import bag_info, format_info

    info = bag_info(args.bag)
    print(_dumps(info) if args.json else format_info(info))
    return 0


def _pairs(text: str | None, what: str, number: bool) -> dict[str, Any]:
    """``a=b,c=d`` of --columns / --scale / --clip."""
    out: dict[str, Any] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(f"--{what}: {item!r} is not NAME=VALUE")
        try:
            out[key.strip()] = float(value) if number else value.strip()
        except ValueError:
            raise ParameterError(f"--{what}: {value!r} is not a number") from None
    return out


def cmd_bag_import(args: argparse.Namespace) -> int:
    from tplat_sensing.bag.importer import ColumnMapping, LogImportError, import_log

    source = args.csv or args.mat
    try:
        mapping = ColumnMapping.load(args.mapping, columns=_pairs(args.columns, "columns", False),
                                     scale=_pairs(args.scale, "scale", True), clip=_pairs(args.clip, "clip", True),
                                     **({"matrix": args.matrix} if args.matrix else {}))  # fmt: skip
        if args.mat and not str(args.mat).lower().endswith(".mat"):
            raise LogImportError(f"--mat {args.mat}: expected a .mat file")
        res = import_log(source, args.out, mapping, allow_gaps=args.allow_gaps, allow_nan=args.allow_nan,
                         start_ns=args.start_ns, overwrite=args.force)  # fmt: skip
    except LogImportError as exc:
        raise ParameterError(str(exc)) from None
    if args.json:
        print(_dumps(res))
    else:
        print(f"wrote {res['bag']}: {res['seconds']:.2f} s, {res['blocks']} blocks ({res['lost_blocks']} lost), "
              f"{res['camera_frames']} camera frames, {res['saturated_samples']} saturated and {res['nan_samples']} "
              f"NaN samples")  # fmt: skip
    return 0


def cmd_bag_export(args: argparse.Namespace) -> int:
    from tplat_sensing.bag.importer import export_log

    if Path(args.csv).exists() and not args.force:
        raise ParameterError(f"{args.csv} exists; not overwriting (--force replaces it)")
    res = export_log(args.bag, args.csv)
    print(
        _dumps(res)
        if args.json
        else f"wrote {res['csv']}: {res['samples']} samples, {res['camera_frames']} camera frames"
    )
    return 0


def cmd_bag_view(args: argparse.Namespace) -> int:
    """``tplat bag view BAG``: the platform markers of a bag at a few instants, as a PNG (what a 3D panel shows)."""
    from tplat_sensing.bag.reader import BagReader
    from tplat_sensing.markers import decode_marker_array
    from tplat_sensing.plotting import plot_platform_view

    if Path(args.output).resolve() != (DEFAULT_OUT / "bag_view.png").resolve():  # out/ is the tools' scratch
        _check_outputs(args, args.output)
    reader = BagReader(args.bag)
    arrays: list[tuple[int, list]] = []  # (log time, markers) of every MarkerArray, in order
    for b in reader.batches([args.topic]):
        for i in range(len(b)):
            try:
                arrays.append((int(b.log_time_ns[i]), decode_marker_array(b.payload(i))[2]))
            except ValueError as exc:
                raise ParameterError(f"{args.bag}: {args.topic} message {len(arrays)}: {exc}") from None
    if reader.truncated:  # a viewer shows what there is, and says so
        print(f"tplat: WARNING: {args.bag} is truncated or damaged; showing the markers before the damage",
              file=sys.stderr)  # fmt: skip
    if not arrays:
        raise ParameterError(f"{args.bag}: no {args.topic} messages (bags of tplat run, or of tplat replay --out, "
                             "have them)")  # fmt: skip
    arrays.sort(key=lambda a: a[0])
    t0, t1 = arrays[0][0], arrays[-1][0]
    at = args.at if args.at else list(np.linspace(0.0, (t1 - t0) / 1e9, 4))
    frames = []
    for t in at:
        if not 0.0 <= t <= (t1 - t0) / 1e9 + 1e-9:
            raise ParameterError(f"--at {t:g}: outside the markers' 0..{(t1 - t0) / 1e9:.2f} s")
        newest: dict[str, list] = {}  # per namespace, the newest array at or before t
        for stamp, markers in arrays:
            if stamp > t0 + t * 1e9:
                break
            for m in markers:
                newest.setdefault(m.ns, {})[m.id] = m
        frames.append((float(t), [m for ms in newest.values() for m in ms.values()]))
    png = plot_platform_view(frames, args.output, f"{args.bag}: {args.topic} (estimate solid, camera green)")
    print(f"wrote {png}: {len(frames)} instants of {len(arrays)} marker arrays")
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (and ``groups["bag"]``: the bag verb's subparsers, for other packages' bag tools)."""
    bag = sub.add_parser("bag", help="bag tools")
    bag_sub = bag.add_subparsers(dest="bag_command", required=True)
    info = bag_sub.add_parser("info", help="messages per topic, rates, duration, sequence gaps")
    info.add_argument("bag", help="bag directory or .mcap file")
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=cmd_bag_info)
    imp = bag_sub.add_parser("import", help="a CSV or MATLAB log of the amplifier signals as a bag that replay and "
                                            "calibrate read (tplat_sensing/bag/importer.py)")  # fmt: skip
    src = imp.add_mutually_exclusive_group(required=True)
    src.add_argument("--csv", help="CSV file (header line, one row per sample) or a directory of them")
    src.add_argument("--mat", help="MATLAB .mat file (v7; one vector per column, or --matrix)")
    imp.add_argument("--out", required=True, help="bag directory to write")
    imp.add_argument("--mapping", help="YAML with columns, scale, clip, matrix (see the module docstring)")
    imp.add_argument("--columns", help="e.g. time=t,v_1=V1,i_1=I1 (defaults: time, v_1, v_2, i_1, i_2; camera: "
                                       "q_x, q_y, alpha, pivot_1, pivot_2)")  # fmt: skip
    imp.add_argument("--scale", help="factors to SI, e.g. time=1e-3,v=1000,i=1e-3 (time, v, i, q, alpha, pivot)")
    imp.add_argument("--clip", help="amplifier full scale in SI, e.g. v=3100,i=0.005 (the default)")
    imp.add_argument("--matrix", help="MATLAB: the variable holding all signals; columns are then its indices")
    imp.add_argument("--allow-gaps", action="store_true", help="import across gaps in time (blocks there lost)")
    imp.add_argument("--allow-nan", action="store_true", help="import NaN samples (the RLS skips them)")
    imp.add_argument("--start-ns", type=int, default=1_767_225_600_000_000_000,
                     help="stamp of the first sample [ns since the epoch] (default 2026-01-01)")  # fmt: skip
    imp.add_argument("--force", action="store_true", help="overwrite an existing bag")
    imp.add_argument("--json", action="store_true")
    imp.set_defaults(func=cmd_bag_import)
    exp = bag_sub.add_parser("export", help="a bag's samples and camera frames as a CSV that bag import reads")
    exp.add_argument("bag")
    exp.add_argument("--csv", required=True, help="CSV file to write")
    exp.add_argument("--force", action="store_true")
    exp.add_argument("--json", action="store_true")
    exp.set_defaults(func=cmd_bag_export)
    view = bag_sub.add_parser("view", help="the platform markers (visualization_msgs/MarkerArray) at a few instants "
                                           "as a PNG: the 3D view without a viewer")  # fmt: skip
    view.add_argument("bag")
    view.add_argument("-o", "--output", default="out/bag_view.png", help="PNG to write (default out/bag_view.png)")
    view.add_argument("--at", type=float, nargs="+", metavar="T", help="seconds from the first marker (default: 4 "
                                                                        "instants across the bag)")  # fmt: skip
    view.add_argument("--topic", default="/tplat/markers")
    view.add_argument("--force", action="store_true")
    view.set_defaults(func=cmd_bag_view)
    groups["bag"] = bag_sub

"""``tplat bag plot``: voltages, currents, DEA lengths and pose of a bag as a PNG."""

from __future__ import annotations

import argparse
from typing import Any

from tplat_sensing.cli.common import (
    _namespace,
)


def cmd_bag_plot(args: argparse.Namespace) -> int:
    from tplat_sim.analysis.bagplot import plot_bag

    print(f"wrote {plot_bag(args.bag, args.output, ns=args.ns)}")
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    bag_sub = groups["bag"]
    plot = bag_sub.add_parser("plot", help="PNG of voltages, currents, DEA lengths and pose over time")
    plot.add_argument("bag")
    plot.add_argument("-o", "--output", required=True, help="PNG file to write")
    plot.add_argument("--ns", type=_namespace, default="tplat")
    plot.set_defaults(func=cmd_bag_plot)

"""``tplat identify hysteresis``: Table 3.7, the SU hysteresis configurations fitted on tensile tests."""

from __future__ import annotations

import argparse
from typing import Any

from tplat_sensing.cli.common import (
    _check_outputs,
    _dumps,
)


def cmd_identify_hysteresis(args: argparse.Namespace) -> int:
    """``tplat identify hysteresis``: the five configurations of Table 3.7 on tensile tests."""
    from tplat_sensing.hysteresis_id import format_table, identify, load_tests, plot_fit

    _check_outputs(args, args.plot)
    loaded = load_tests(args.data)  # read once: the fits and the plot use it
    res = identify(args.data, loaded)
    if args.plot:
        plot_fit(res, loaded, args.plot)
    print(_dumps(res) if args.json else format_table(res))
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    ident = sub.add_parser("identify", help="identify material models from test data")
    ident_sub = ident.add_subparsers(dest="identify", required=True)
    hy = ident_sub.add_parser("hysteresis", help="Table 3.7: five SU hysteresis configurations fitted on tensile tests")
    hy.add_argument("data", help="directory with tensile.csv (and specimen.yaml), or a CSV file (see README)")
    hy.add_argument("--json", action="store_true")
    hy.add_argument("--plot", metavar="PNG", help="stress over stretch, last cycle of each test (Fig. 3.21/3.22)")
    hy.add_argument("--force", action="store_true", help="replace an existing --plot file")
    hy.set_defaults(func=cmd_identify_hysteresis)

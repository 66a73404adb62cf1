"""``tplat bench estimators``: run time against error per estimator, integrator and rate (Fig. 5.10)."""

from __future__ import annotations

import argparse
import time
from typing import Any

from tplat_sensing.cli.common import (
    DEFAULT_OUT,
    _check_report_dir,
)


def cmd_bench_estimators(args: argparse.Namespace) -> int:
    from tplat_sim.analysis.estimator_bench import bench_estimators

    _check_report_dir(args, DEFAULT_OUT / "bench")
    t0 = time.perf_counter()
    print(f"tplat bench estimators ({'quick' if args.quick else 'full'}) on {args.bag}")
    bench_estimators(args.bag, args.out, quick=args.quick, tune=not args.no_tune)
    print(f"wrote {args.out}/bench_estimators.csv, .json, .png in {time.perf_counter() - t0:.0f} s")
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    be = bench_sub.add_parser("estimators", help="run time vs error of EKF2/EKF3 per integrator and rate (Fig. 5.10)")
    be.add_argument("--quick", action="store_true", help="3 rates on the first 12 s (under 3 minutes)")
    be.add_argument("--bag", default="bags/sine", help="reference bag (default bags/sine)")
    be.add_argument("--no-tune", action="store_true", help="skip the per-configuration S_f/S_h tuning")
    be.add_argument("--out", default=str(DEFAULT_OUT / "bench"), help="output directory")
    be.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    be.set_defaults(func=cmd_bench_estimators)

"""``tplat analyze``: bistability (sec. 4.2), dynamics (5.11), rdea (Fig. 3.5-3.7), population, backbone, rig-tables, overview."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from tplat_sensing.cli.common import (
    DEFAULT_OUT,
    MAX_EVALS,
    _check_report_dir,
    _dumps,
    _number,
    _plain_json,
)
from tplat_sensing.fileio import atomic_write_text
from tplat_sensing.params import ParameterError, load_params
from tplat_sim.cli.common import (
    _add_param_args,
    _checked_augment,
    _params_from_args,
)
from tplat_sim.rig_config import BACKBONES


def cmd_analyze_bistability(args: argparse.Namespace) -> int:
    from tplat_sim.analysis import bistability as bi

    params = _params_from_args(args)
    if not args.no_plots:
        _check_report_dir(args, DEFAULT_OUT)
    report = bi.bistability_report(params)
    if not args.no_plots:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        tag = params.name.replace("/", "_").replace(",", "_").replace("=", "-")[:60]
        plots = [
            bi.plot_landscape(params, out / f"landscape_{tag}.png"),
            bi.plot_equilibrium_map(params, out / f"equilibrium_map_{tag}.png"),
            bi.plot_hessian_maps(params, out / f"hessian_criterion_{tag}.png", n=args.hessian_grid),
        ]
        report["plots"] = [str(p) for p in plots]
    if args.json:
        print(_dumps({"params": params.name, **{k: v for k, v in report.items() if k != "params"}}))
    else:
        print(bi.format_table(report))
        for p in report.get("plots", []):
            print(f"wrote {p}")
    return 0


def cmd_analyze_dynamics(args: argparse.Namespace) -> int:
    from tplat_sim.analysis.dynamics import stiffness_ratios, switching_time

    params = _params_from_args(args)
    res = {"switching": switching_time(params, step_voltage=args.step_kv * 1e3), "stiffness": stiffness_ratios(params)}
    if args.json:
        print(_dumps(res))
        return 0
    print(f"parameter set: {params.name}; full model (4.19) with Radau IIA, exact Jacobian")
    for r in res["switching"]["responses"]:
        tz = "n/a" if r["t_zero_crossing_s"] is None else f"{r['t_zero_crossing_s']:.3f} s"
        t9 = "n/a" if r["t_90_percent_s"] is None else f"{r['t_90_percent_s']:.3f} s"
        print(f"  {args.step_kv:.1f} kV step on DEA {r['dea_stepped']}: alpha {r['start_alpha_deg']:+.2f} -> "
              f"{r['final_alpha_deg']:+.2f} deg, zero crossing after {tz}, 90 % after {t9}")  # fmt: skip
    s = res["stiffness"]
    print(f"  stiffness ratio (5.11) along {s['trajectory']}:")
    print(f"    EKF3 (full):    mean {s['ekf3_full_mean']:.0f}, median {s['ekf3_full_median']:.0f}   (thesis ~10600)")
    print(
        f"    EKF2 (reduced): mean {s['ekf2_reduced_mean']:.0f}, median {s['ekf2_reduced_median']:.0f}   (thesis ~70)"
    )
    return 0


def cmd_analyze_population(args: argparse.Namespace) -> int:
    """``tplat analyze population``: acceptance rate, adjustments, wells and switching voltages, raw and built."""
    from tplat_sim.analysis.population import format_report, population

    res = population(int(args.robots), workers=int(args.workers))
    print(_dumps(res) if args.json else format_report(res))
    return 0


def cmd_analyze_rig_tables(args: argparse.Namespace) -> int:
    """``tplat analyze rig-tables``: what today's estimators do on the realistic rig (Table 5.1 layout)."""
    from tplat_sim.analysis.rig_tables import format_tables, rig_tables

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise ParameterError(f"{args.out}: is not a directory")
    log = (lambda _m: None) if args.json else (lambda m: print(m, file=sys.stderr, flush=True))
    augment = _checked_augment(args)
    try:
        res = rig_tables(args.out, max_evals=int(args.max_evals), force=args.force, backbone=args.backbone,
                         augment=augment, log=log)  # fmt: skip
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    print(_dumps(res) if args.json else format_tables(res))
    return 0


def cmd_analyze_backbone(args: argparse.Namespace) -> int:
    """``tplat analyze backbone``: BCM against elastica equilibria at 0, +-2.5, +-3 kV, convergence in N."""
    from tplat_sim.analysis.backbone import backbone_report, format_report

    if args.fit:
        from tplat_sim.elastica_plant import fit_backbone

        fit = fit_backbone(_params_from_args(args))
        print(_dumps(fit) if args.json else
              f"elastica plant fit: EI x {fit['ei_scale']:.3f}, l_cr shifts {fit['d_l_cr1_mm']:+.3f} / "
              f"{fit['d_l_cr2_mm']:+.3f} mm; misses: wells {fit['alpha_error_deg'][0]:+.2f} / "
              f"{fit['alpha_error_deg'][1]:+.2f} deg, switching {fit['switch_error_v'][0]:+.0f} / "
              f"{fit['switch_error_v'][1]:+.0f} V")  # fmt: skip
        return 0
    res = backbone_report(_params_from_args(args), n=int(args.segments))
    print(_dumps(res) if args.json else format_report(res))
    return 0 if res["all_converged"] else 1


def cmd_analyze_rdea(args: argparse.Namespace) -> int:
    from tplat_sim.analysis.rdea_compare import plot_comparison, rdea_comparison, summary

    if not args.no_plots:
        _check_report_dir(args, DEFAULT_OUT)
    data = rdea_comparison()
    rows = summary(data)
    paths: list[Path] = []
    if not args.no_plots:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        paths = plot_comparison(data, out)
    if args.json:
        print(_dumps({"comparison": rows, "plots": [str(p) for p in paths]}))
        return 0
    print("RDEA models vs 3R reference, lambda_1 in [1, 1.75] (thesis sec. 3.1.5):")
    print(
        f"  {'geometry':8s} {'v [kV]':>6s} {'max|SU-3R| [MPa]':>17s} {'max|1R-3R| [MPa]':>17s} {'3R range [MPa]':>15s}"
    )
    for r in rows:
        print(f"  {r['geometry']:8s} {r['voltage_kv']:6.1f} {r['max_abs_err_su_mpa']:17.4f} {r['max_abs_err_1r_mpa']:17.4f} "
              f"{r['sigma_3r_range_mpa']:15.3f}")  # fmt: skip
    for p in paths:
        print(f"wrote {p}")
    return 0


def cmd_overview(args: argparse.Namespace) -> int:
    """Gen. B physics overview: variants of Table B.2, dynamics, RDEA comparison, plots."""
    from tplat_sim.analysis import bistability as bi

    _check_report_dir(args, DEFAULT_OUT / "overview")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    base = load_params("genb")
    variants = [
        ("(a) Table B.2 as printed", base),
        ("(b) both sides = left values", base.symmetric(0)),
        ("(c) both sides = right values", base.symmetric(1)),
        ("(d) l_cr1 + 25 % (Fig. 4.3)", base.replace(l_cr1=base.l_cr1 * 1.25, name="genb-lcr1+25%")),
    ]
    print("tplat demo: T-Platform Gen. B physics (thesis ch. 3-4)\n")
    summary = []
    for title, params in variants:
        print(f"== {title}")
        rep = bi.bistability_report(params)
        print(bi.format_table(rep))
        print()
        summary.append((title, rep))
    print("== thesis (Fig. 4.2-4.3, symmetric system): 0 V: stable +-20 deg, unstable origin; "
          "one DEA at high voltage: single minimum near -23 / +22 deg; l_cr1 + 25 %: monostable, about +-11 deg\n")  # fmt: skip
    print("== dynamics")
    cmd_analyze_dynamics(argparse.Namespace(params="genb", set=None, symmetric=None, step_kv=3.0, json=False))
    print("\n== RDEA models")
    cmd_analyze_rdea(argparse.Namespace(json=False, no_plots=False, out=str(out), force=True))
    print("\n== plots (Gen. B as printed)")
    for path in (
        bi.plot_landscape(base, out / "landscape_genb.png"),
        bi.plot_landscape(variants[3][1], out / "landscape_genb_lcr1+25.png"),
        bi.plot_equilibrium_map(base, out / "equilibrium_map_genb.png"),
        bi.plot_hessian_maps(base, out / "hessian_criterion_genb.png"),
    ):
        print(f"wrote {path}")
    atomic_write_text(out / "bistability_genb.json",
                      json.dumps(_plain_json({t: r for t, r in summary}), indent=1, allow_nan=False))  # fmt: skip
    print(f"wrote {out / 'bistability_genb.json'}")
    print(f"\ndone in {time.perf_counter() - t0:.1f} s; plots and JSON are in {out.resolve()}")
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    an = sub.add_parser("analyze", help="analyses of the physics models")
    an_sub = an.add_subparsers(dest="analysis", required=True)
    b = an_sub.add_parser("bistability", help="equilibria, stability, switching voltages (sec. 4.2)")
    _add_param_args(b)
    b.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    b.add_argument("--out", default=str(DEFAULT_OUT), help="directory for the PNG plots (default: out/)")
    b.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    b.add_argument("--no-plots", action="store_true", help="skip the plots (faster)")
    b.add_argument(
        "--hessian-grid",
        type=_number(3, 401, integer=True),
        default=21,
        help="grid points per axis of the Fig. 4.6 maps",
    )
    b.set_defaults(func=cmd_analyze_bistability)
    d = an_sub.add_parser("dynamics", help="well-switching time and stiffness ratio (5.11)")
    _add_param_args(d)
    d.add_argument(
        "--step-kv",
        type=_number(0.01, 3.0, unit=" kV (the amplifier range)"),
        default=3.0,
        help="voltage step [kV] (default 3)",
    )
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=cmd_analyze_dynamics)
    r = an_sub.add_parser("rdea", help="3R / 1R / SU comparison (Fig. 3.5-3.7)")
    r.add_argument("--json", action="store_true")
    r.add_argument("--out", default=str(DEFAULT_OUT))
    r.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    r.add_argument("--no-plots", action="store_true")
    r.set_defaults(func=cmd_analyze_rdea)
    po = an_sub.add_parser("population", help="realistic rig: robots as drawn and as built (assembly, acceptance)")
    po.add_argument("--robots", type=_number(1, 1000, integer=True), default=24, help="plant seeds 1..N (default 24)")
    po.add_argument("--workers", type=_number(1, 64, integer=True), default=2, help="processes (default 2)")
    po.add_argument("--json", action="store_true")
    po.set_defaults(func=cmd_analyze_population)
    bb = an_sub.add_parser("backbone", help="static equilibria on the BCM (4.12) against an elastica strip")
    _add_param_args(bb)
    bb.add_argument("--segments", type=_number(4, 400, integer=True), default=20,
                    help="N: the elastica is solved with N, 2N and 4N segments (default 20)")  # fmt: skip
    bb.add_argument("--fit", action="store_true",
                    help="fit the elastica plant's EI scale and l_cr shifts to the BCM's wells and switching voltages "
                         "(about 2 min; the source of rig_config.ELASTICA_EI_SCALE)")  # fmt: skip
    bb.add_argument("--json", action="store_true")
    bb.set_defaults(func=cmd_analyze_backbone)
    rt = an_sub.add_parser("rig-tables", help="Table 5.1 on the ideal and the realistic rig, beside the thesis")
    rt.add_argument("--out", default="out/rig_tables", help="realistic bags and calibration (default out/rig_tables)")
    rt.add_argument("--force", action="store_true", help="simulate and calibrate again even if --out has them")
    rt.add_argument("--max-evals", type=MAX_EVALS, default=150, help="noise tuning evaluations (default 150)")
    rt.add_argument("--backbone", choices=BACKBONES,
                    help="the realistic rig's backbone (default: the level's, elastica); another one's bags and "
                         "calibration go to --out/BACKBONE")  # fmt: skip
    rt.add_argument(
        "--augment",
        metavar="STATES",
        help="also EKF2 with these optional states (e.g. moment), tuned by the realistic calibration",
    )
    rt.add_argument("--json", action="store_true")
    rt.set_defaults(func=cmd_analyze_rig_tables)
    ov = an_sub.add_parser("overview", help="Gen. B physics overview: Table B.2 variants, dynamics, RDEA, plots")
    ov.add_argument("--out", default=str(DEFAULT_OUT / "overview"))
    ov.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    ov.set_defaults(func=cmd_overview)

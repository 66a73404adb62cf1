"""``tplat control sim|study``: closed-loop control on the estimated pose, offline."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from tplat_sensing.cli.common import (
    SEED,
    _check_outputs,
    _dumps,
    _number,
)
from tplat_sensing.fileio import atomic_write_text
from tplat_sim.cli.common import _add_backbone_arg, _checked_augment, _fidelity_spec


def cmd_control_sim(args: argparse.Namespace) -> int:
    """``tplat control sim``: a closed-loop scene offline (plant, RLS, EKF, controller)."""
    from tplat_sim.closed_loop import control_sim

    _check_outputs(args, args.plot)
    augment = _checked_augment(args, calibrated=True)
    fidelity = _fidelity_spec(args)
    m, tr = control_sim(args.scene, controller=args.controller, estimator=args.estimator, plant_seed=args.plant_seed,
                        seed=args.seed, fidelity=fidelity, calib=args.calib, bag_out=args.out,
                        overwrite=args.force, augment=augment)  # fmt: skip
    if args.plot:
        from tplat_sim.closed_loop import plot_traces

        plot_traces(tr, m, args.plot)
    if args.json:
        print(_dumps({k: v for k, v in m.items() if k != "events"}))
        return 0
    sw = m["switches"]
    print(f"control sim {args.scene}: {args.controller} ({args.estimator}), plant seed {args.plant_seed}, "
          f"{m['fidelity']} rig, {m['wall_s']:.0f} s wall (real-time factor {m['real_time_factor']:.2f})")  # fmt: skip
    print(f"  alpha vs reference: RMS {m['tracking_rms']['alpha_deg']:.3f} deg (0.5 s after steps and switches left "
          f"out), steady {m['steady_rms_alpha_deg']:.3f} deg; estimate RMS {m['estimate_rms']['alpha_deg']:.3f} deg")  # fmt: skip
    print(f"  switches {sw['achieved']}/{sw['commanded']} (uncommanded {sw['uncommanded']}); safe stops "
          f"{m['safe_stops']}; max {m['max_voltage_v']:.0f} V")  # fmt: skip
    if m["switch_impossible"]:
        print("  this robot has one 0-V well: switching is impossible; alpha is regulated within it")
    return 0


def cmd_control_study(args: argparse.Namespace) -> int:
    """``tplat control study``: tplat_sim/analysis/control_study.py."""
    from tplat_sim.analysis.control_study import control_study

    _check_outputs(args, args.out)
    augment = _checked_augment(args, calibrated=True)
    fidelity = _fidelity_spec(args)
    res = control_study(args.robots, first_seed=args.first_seed, workers=args.workers,
                        **({"fidelity": fidelity} if fidelity else {}), augment=augment,
                        progress=lambda m: print(m, file=sys.stderr, flush=True))  # fmt: skip
    if args.out:
        atomic_write_text(args.out, _dumps(res))
    if args.json:
        print(_dumps(res["summary"] | {"wall_s": res["wall_s"]}))
        return 0
    sm = res["summary"]
    print(f"control study: {sm['calibrated']} of {sm['robots']} accepted robots calibrated, {res['wall_s']:.0f} s")
    for name, q in sm.items():
        if isinstance(q, dict) and name not in ("failing", "not_measured"):
            f = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
            print(f"  {name:32s} " + "  ".join(f"{k} {f(v)}" for k, v in q.items()))
    print(f"  switches missed {sm['switches_missed']}, uncommanded {sm['uncommanded_switches']}, "
          f"safe stops {sm['safe_stops']}, max voltage {sm['max_voltage_v']}")  # fmt: skip
    print(
        f"  not back in the commanded well after the flip by the scene's end: robots {sm['not_back_after_flip'] or 'none'}"
    )
    print(
        f"  issue 11's targets: {len(sm['meet_every_target'])} of {sm['calibrated']} robots meet every one; missed by:"
    )
    for target, seeds in sm["failing"].items():
        unmeasured = sm["not_measured"].get(target)
        print(f"    {target:40s} {', '.join(map(str, seeds)) or 'none'}"
              + (f" (not measured: {', '.join(map(str, unmeasured))})" if unmeasured else ""))  # fmt: skip
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    ctl = sub.add_parser("control", help="closed-loop control on the estimated pose")
    ctl_sub = ctl.add_subparsers(dest="control", required=True)
    cs = ctl_sub.add_parser("sim", help="a closed-loop scene offline: plant, self-sensing and controller")
    cs.add_argument("scene", choices=("track_steps", "track_sine", "hold_under_push"))
    cs.add_argument("--controller", choices=("sensorless", "camera", "openloop"), default="sensorless")
    cs.add_argument("--estimator", choices=("ekf2", "ekf3"), default="ekf2")
    cs.add_argument("--plant-seed", type=SEED, default=1)
    cs.add_argument("--seed", type=SEED, default=0)
    cs.add_argument(
        "--fidelity",
        choices=("ideal", "realistic"),
        help="the plant rig (default realistic); the controller takes that rig's reference calibration",
    )
    _add_backbone_arg(cs)
    cs.add_argument("--augment", metavar="STATES",
                    help="EKF2's optional random-walk states (force, moment, bias, or none; docs/design-notes.md "
                         "sec. 14), their noise from --calib's entry for that filter (default: the calibration's "
                         "noise.ekf2_states)")  # fmt: skip
    cs.add_argument("--calib", help="calibration YAML (default: the committed reference-robot calibration)")
    cs.add_argument("--plot", metavar="PNG", help="reference, truth, estimate and voltages")
    cs.add_argument(
        "--out", metavar="BAG", help="also write the run as a bag (plant topics, pose, commands, controller state)"
    )
    cs.add_argument("--force", action="store_true", help="replace an existing --plot file or --out bag")
    cs.add_argument("--json", action="store_true")
    cs.set_defaults(func=cmd_control_sim)
    cst = ctl_sub.add_parser("study", help="the closed loop on drawn robots, each calibrated on its own sine bag")
    cst.add_argument("--robots", type=_number(1, 1000, integer=True), default=20, help="accepted robots (default 20)")
    cst.add_argument("--first-seed", type=SEED, default=2, help="first plant seed drawn (default 2)")
    cst.add_argument("--workers", type=_number(1, 64, integer=True), default=2, help="processes (default 2)")
    cst.add_argument("--fidelity", choices=("ideal", "realistic"), help="the robots' rig (default realistic)")
    _add_backbone_arg(cst)
    cst.add_argument("--augment", metavar="STATES",
                     help="the loops' EKF2 with these optional states (or none), their noise tuned by each robot's "
                          "calibration (default: the states each robot's calibration chooses of none and moment)")  # fmt: skip
    cst.add_argument("--out", metavar="JSON", help="also write the rows and the summary here")
    cst.add_argument("--force", action="store_true", help="replace an existing --out file")
    cst.add_argument("--json", action="store_true")
    cst.set_defaults(func=cmd_control_study)

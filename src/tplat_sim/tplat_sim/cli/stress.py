"""``tplat stress estimators|long-haul``: numerical stress tests of the estimators."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from tplat_sensing.calibration import Calibration, calibration_for_bag, reference_path
from tplat_sensing.cli.common import (
    SEED,
    _dumps,
    _number,
)
from tplat_sensing.params import ParameterError, load_params


def _stress_config(text: str) -> tuple[str, str]:
    """``EST/INTEG`` of ``stress estimators --config``, e.g. ``ekf3/rk45``."""
    from tplat_sensing.stress import CONFIGS_FULL

    est, _, integ = text.lower().partition("/")
    if (est, integ) not in CONFIGS_FULL:
        choices = ", ".join(f"{e}/{i}" for e, i in CONFIGS_FULL)
        raise argparse.ArgumentTypeError(f"{text!r} is not one of {choices}")
    return est, integ


def cmd_stress_estimators(args: argparse.Namespace) -> int:
    """``tplat stress estimators``: the streaming EKFs under bad starts, bad noise, rates and input faults."""
    import tempfile

    from tplat_sensing.bag.data import load_bag
    from tplat_sensing.stress import format_table, stress_estimators
    from tplat_sim.offline import simulate_to_bag
    from tplat_sim.scene import load_scene, scene_from_mapping

    t0 = time.perf_counter()
    nominal = load_params("genb")
    data = load_bag(args.bag)
    calib = calibration_for_bag(args.calib, data.custom)
    if not len(data.truth_stamp):
        raise ParameterError(f"{args.bag}: needs ground truth (a simulator bag)")
    if args.quick:  # the first 8 s: the settled filter, faults at 3 s, re-acquisition
        data = data.first_seconds(8.0)
    clamp_s = 5.0 if args.quick else 120.0
    base = load_scene("steps").raw
    clamp_scene = scene_from_mapping({**base, "name": "clamp", "duration": clamp_s,
                                      "program": {"dea1": {"type": "constant", "value": 3000.0}}})  # fmt: skip
    log = (lambda _m: None) if args.json else (lambda m: print("  " + m, flush=True))
    with tempfile.TemporaryDirectory() as tmp:
        simulate_to_bag(clamp_scene, Path(tmp) / "clamp", seed=11)
        clamp = load_bag(Path(tmp) / "clamp")
    res = stress_estimators(
        data,
        calib,
        nominal,
        quick=args.quick,
        clamp_data=clamp,
        progress=log,
        configs=tuple(args.config) if args.config else None,
        augment=args.augment,
    )
    res["seconds"] = time.perf_counter() - t0
    if args.json:
        print(_dumps(res))
    else:
        print(format_table(res))
        print(f"{'all invariants held' if res['all_ok'] else 'INVARIANTS VIOLATED'} "
              f"({len(res['runs'])} runs, {res['seconds']:.0f} s)")  # fmt: skip
    return 0 if res["all_ok"] else 1


def cmd_stress_long_haul(args: argparse.Namespace) -> int:
    """``tplat stress long-haul``: no divergence, no non-SPD P, no NaN over hours of a scene."""
    from tplat_sensing.estimators.pose import EkfConfig
    from tplat_sim.analysis.long_haul import format_report, long_haul
    from tplat_sim.scene import load_scene

    scene = load_scene(args.scene)
    if args.fidelity:
        scene = scene.with_fidelity(args.fidelity)
    calib = Calibration.load(args.calib or reference_path(scene.fidelity.level))
    log = (lambda _m: None) if args.json else (lambda m: print("  " + m, flush=True))
    cfg = EkfConfig(
        estimator=args.estimator, integrator=args.integrator, augment=calib.states_for(args.estimator, None)
    )  # EKF2: the calibration's choice of states
    res = long_haul(scene, args.hours, calib, cfg, seed=args.seed,
                    plant_seed=args.plant_seed, window_s=args.window, progress=log)  # fmt: skip
    print(_dumps(res) if args.json else format_report(res))
    return 0 if res["ok"] else 1


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    st = sub.add_parser("stress", help="numerical stress tests")
    st_sub = st.add_subparsers(dest="stress", required=True)
    se = st_sub.add_parser("estimators", help="EKF2/EKF3 per integrator under bad starts, noise, rates, input faults")
    se.add_argument("--quick", action="store_true", help="EKF2 rk4 and EKF3 sdirk on the first 8 s (about a minute)")
    se.add_argument("--bag", default="bags/steps", help="simulator bag with ground truth (default bags/steps)")
    se.add_argument("--augment", metavar="STATES",
                    help="EKF2's optional states (none: plain EKF2; default: the calibration's choice, as the nodes run)")  # fmt: skip
    se.add_argument("--calib", help="calibration YAML (default: the committed reference-robot calibration)")
    se.add_argument(
        "--config",
        action="append",
        metavar="EST/INTEG",
        type=_stress_config,
        help="only this estimator/integrator, e.g. ekf3/rk45 (repeatable; overrides --quick's choice)",
    )
    se.add_argument("--json", action="store_true")
    se.set_defaults(func=cmd_stress_estimators)
    lh = st_sub.add_parser(
        "long-haul", help="hours of a simulated scene through the streaming estimators (bounded memory)"
    )
    lh.add_argument("--hours", type=_number(1e-3, 24.0, unit=" h"), default=8.0, help="simulated hours (default 8)")
    lh.add_argument("--scene", default="sine", help="scene whose program repeats (default sine)")
    lh.add_argument("--estimator", choices=("ekf2", "ekf3"), default="ekf2")
    lh.add_argument("--integrator", choices=("euler", "rk4", "rk45", "sdirk"), default="rk4")
    lh.add_argument(
        "--window", type=_number(1.0, 86400.0, unit=" s"), default=600.0, help="report window [s] (default 600)"
    )
    lh.add_argument("--seed", type=SEED, default=0)
    lh.add_argument("--plant-seed", type=SEED, default=1)
    lh.add_argument("--calib", help="calibration YAML (default: the committed reference calibration of the rig)")
    lh.add_argument("--fidelity", choices=("ideal", "realistic"), help="the rig (default: the scene's, realistic)")
    lh.add_argument("--json", action="store_true")
    lh.set_defaults(func=cmd_stress_long_haul)

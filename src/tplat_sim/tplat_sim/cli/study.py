"""``tplat study robots``: each drawn robot calibrated on its own calibration bag, every scene replayed."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from tplat_sensing.calibration import DEFAULT_CONFIGS
from tplat_sensing.cli.calibrate import _parse_configs
from tplat_sensing.cli.common import (
    DEFAULT_OUT,
    DURATION,
    MAX_EVALS,
    SEED,
    _dumps,
    _number,
)
from tplat_sensing.estimators.length_map import DEFAULT_FORM, FORMS
from tplat_sensing.params import ParameterError
from tplat_sim.analysis.robot_study import CALIBRATION_SCENE, ESTIMATORS
from tplat_sim.cli.common import _add_backbone_arg, _checked_augment, _fidelity_spec


def _robot_study_scenes() -> tuple[str, ...]:
    from tplat_sim.analysis.robot_study import SCENES

    return SCENES


def cmd_study_robots(args: argparse.Namespace) -> int:
    """``tplat study robots``: tplat_sim/analysis/robot_study.py."""
    from tplat_sim.analysis.robot_study import format_summary, progress_bar, study_robots, write_outputs
    from tplat_sim.rig_config import DEFAULT_FIDELITY
    from tplat_sim.scene import builtin_scenes

    scenes = tuple(s for s in args.scenes.split(",") if s)
    unknown = [s for s in scenes if s not in builtin_scenes()]
    if not scenes or unknown:
        raise ParameterError(f"--scenes: unknown scene(s) {', '.join(unknown) or '(none given)'}")
    if args.calibration_scene not in builtin_scenes():
        raise ParameterError(f"--calibration-scene: unknown scene {args.calibration_scene!r}")
    configs = args.configs
    estimators = ESTIMATORS
    augment = _checked_augment(args)
    if augment:  # a column with these states forced (ekf2+none, plain EKF2, is one of the defaults)
        variant = "+".join(("ekf2", *augment))  # e.g. ekf2+moment, as EkfConfig.label names it
        if f"{variant}:" not in configs:
            configs += f",{variant}:rk4:1000"  # its noise tuned with the others
        estimators = (*ESTIMATORS, (variant, "rk4"))
    _parse_configs(configs)  # a clear error before any worker starts
    fidelity = _fidelity_spec(args, DEFAULT_FIDELITY)
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.force and args.out != str(DEFAULT_OUT / "study_robots"):
        raise ParameterError(f"{out}: exists and holds files (use --force)")
    res = study_robots(args.robots, first_seed=args.first_seed, seed=args.seed, scenes=scenes,
                       fidelity=fidelity, workers=args.workers, scheduler=args.scheduler,
                       duration=args.duration, max_evals=int(args.max_evals), configs=configs, estimators=estimators,
                       all_draws=args.all_draws, calibration_scene=args.calibration_scene,
                       length_map_form=args.length_map_form, progress=progress_bar)  # fmt: skip
    res["outputs"] = write_outputs(res, out)
    print(_dumps(res["summary"] | {"wall_s": res["wall_s"], "outputs": res["outputs"]}) if args.json
          else format_summary(res) + f"\nwrote {', '.join(res['outputs'].values())}")  # fmt: skip
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    sty = sub.add_parser("study", help="studies across drawn robots")
    sty_sub = sty.add_subparsers(dest="study", required=True)
    sr = sty_sub.add_parser("robots", help="each drawn robot calibrated on its own calibration bag, every scene replayed "
                                           "(EKF2, EKF3, model), on Dask")  # fmt: skip
    sr.add_argument(
        "--robots",
        type=_number(1, 10000, integer=True),
        default=20,
        help="accepted robots (default 20; the draws in between that are not accepted are skipped)",
    )
    sr.add_argument(
        "--all-draws",
        action="store_true",
        help="run the ROBOTS draws from --first-seed, accepted or not (raw draws: monostable ones too)",
    )
    sr.add_argument("--first-seed", type=SEED, default=2, help="first plant seed (default 2; seeds run upwards)")
    sr.add_argument("--seed", type=SEED, default=0, help="noise seed of the scenes (calibration bag: seed + 100)")
    sr.add_argument("--scenes", default=",".join(_robot_study_scenes()),
                    help="comma-separated scenes replayed (default: the five of Table 5.1)")  # fmt: skip
    sr.add_argument("--fidelity", choices=("ideal", "realistic"), help="the robots' rig (default realistic)")
    _add_backbone_arg(sr)
    sr.add_argument("--augment", metavar="STATES",
                    help="also replay EKF2 with these optional states forced (e.g. moment; none: plain EKF2, a "
                         "default column), their noise tuned by each robot's calibration (docs/design-notes.md "
                         "sec. 14)")  # fmt: skip
    sr.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786 "
                                                           "(default: a LocalCluster here)")  # fmt: skip
    sr.add_argument("--workers", type=_number(1, 256, integer=True), default=os.cpu_count() or 1,
                    help="LocalCluster worker processes (default: one per core)")  # fmt: skip
    sr.add_argument("--duration", type=DURATION, help="cap every scene at this many seconds (short studies)")
    sr.add_argument("--max-evals", type=MAX_EVALS, default=150, help="noise tuning evaluations per configuration")
    sr.add_argument(
        "--calibration-scene",
        default=CALIBRATION_SCENE,
        help=f"the scene each robot is calibrated on (default {CALIBRATION_SCENE}; 'calibration': the richer "
        "experiment, better on the ideal rig, docs/design-notes.md sec. 17)",
    )
    sr.add_argument("--length-map-form", choices=FORMS, default=DEFAULT_FORM, help="calibrate all's length map fit")
    sr.add_argument("--configs", default=DEFAULT_CONFIGS,
                    help=f"configurations calibrate all tunes (default {DEFAULT_CONFIGS}, as calibrate all's); the "
                         "ekf2 column is the EKF2 the calibration chooses, ekf2+none plain EKF2")  # fmt: skip
    sr.add_argument("--out", default=str(DEFAULT_OUT / "study_robots"), help="rows.csv, study.json, boxplots.png")
    sr.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    sr.add_argument("--json", action="store_true", help="print the summary as JSON")
    sr.set_defaults(func=cmd_study_robots)

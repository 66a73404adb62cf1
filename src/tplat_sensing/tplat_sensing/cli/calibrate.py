"""``tplat calibrate lengths|kinematics|dynamics|statics|all`` and ``tplat tune``: calibration on a sine bag (sec. 4.3.3, 5.2.3-5.2.4)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from tplat_sensing.calibration import (
    DEFAULT_CONFIGS,
    Calibration,
    CalibrationError,
    CalibrationFailed,
    calibration_for_bag,
)
from tplat_sensing.cli.common import (
    DURATION,
    MAX_EVALS,
    _add_truncation_arg,
    _check_outputs,
    _dumps,
    _load_bag,
)
from tplat_sensing.estimators.length_map import DEFAULT_FORM, FORMS
from tplat_sensing.params import ParameterError, TPlatformParams, load_params


def _stage_into(path: Path, params: TPlatformParams, header: str, **section: Any) -> Calibration:
    """``path``'s calibration (validated; its other stages kept) with one stage replaced, or a new one."""
    if path.exists():
        try:
            base = Calibration.load(path)
        except CalibrationError as exc:
            raise CalibrationError(f"{exc}; refusing to overwrite it (choose another -o)") from None
        base.check_params(params)
        return base.with_sections(**section)
    return Calibration(params=params.name, header=header).with_sections(**section)


def cmd_calibrate_lengths(args: argparse.Namespace) -> int:
    from tplat_sensing.replay import calibrate_lengths

    _check_outputs(args, args.output)
    params = load_params(args.params)
    lmap = calibrate_lengths(args.bag, params=params, data=_load_bag(args), form=args.length_map_form)
    out = Path(args.output)
    header = (f"# tplat calibration (written by: tplat calibrate lengths {args.bag} -o {args.output})\n"
              f"# length_map: thesis eq. (5.10) per DEA in scaled form ({args.length_map_form} fit) against\n"
              "# camera pivot distances - 2 l_cr (nominal), with the RLS capacitance and actuation voltage.\n")  # fmt: skip
    _stage_into(out, params, header, length_map=lmap).save(out)
    rms = lmap.info["rms_residual_mm"]
    if args.json:
        print(_dumps({"output": str(out), "length_map": lmap.as_dict()}))
    else:
        print(f"wrote {out}: length map (5.10) fitted on {lmap.info['camera_frames']} camera frames, "
              f"residual RMS {rms[0]:.4f} / {rms[1]:.4f} mm (DEA 1 / 2)")  # fmt: skip
    return 0


def cmd_calibrate_kinematics(args: argparse.Namespace) -> int:
    from tplat_sensing.calibration import fit_kinematics

    _check_outputs(args, args.output)
    params = load_params(args.params)
    kin = fit_kinematics(_load_bag(args), params, args.bag)
    out = Path(args.output)
    _stage_into(out, params, "# tplat calibration\n", kinematics=kin).save(out)
    rms = kin.fit["rms_residual_mm"]
    print(f"wrote {out}: mounting offsets fitted on {kin.fit['frames']} frames, residual RMS "
          f"{rms[0]:.4f} / {rms[1]:.4f} mm")  # fmt: skip
    return 0


def cmd_calibrate_statics(args: argparse.Namespace) -> int:
    """The measured alpha(Delta v) per well, for the controller's well map (tplat_sensing.well_statics.fit_well_statics)."""
    from tplat_sensing.calibration import actuator_outputs, fit_statics, statics_summary

    _check_outputs(args, args.output)
    params = load_params(args.params)
    data = _load_bag(args)
    section = fit_statics(data, actuator_outputs(data, params), str(args.bag))
    out = Path(args.output)
    _stage_into(out, params, "# tplat calibration\n", statics=section).save(out)
    print(f"wrote {out}: statics {statics_summary(section)}")
    return 0


def _parse_configs(text: str) -> list[Any]:
    """``--configs`` as EKF configurations (:func:`tplat_sensing.estimators.pose.parse_configs`)."""
    from tplat_sensing.estimators.pose import parse_configs

    try:
        return parse_configs(text)
    except ValueError as exc:
        raise ParameterError(f"--configs {exc}") from None


def cmd_tune(args: argparse.Namespace) -> int:
    """``tplat tune BAG -o FILE``: diagonal S_f, S_h per configuration by numerical optimisation (5.2.4)."""
    from tplat_sensing.calibration import actuator_outputs, noise_info, pose_problem, tune_configs

    nominal = load_params(args.params)
    configs = _parse_configs(args.configs)
    _check_outputs(args, args.output)
    data = _load_bag(args)
    calibration = calibration_for_bag(args.calib, data.custom)
    problem = pose_problem(data, actuator_outputs(data, nominal), calibration, nominal).window(args.seconds)
    print(f"tuning S_f, S_h on {args.bag} ({problem.duration:.1f} s) with {calibration.source}")
    entries = tune_configs(problem, configs, max_evals=args.max_evals, log=(lambda _m: None) if args.json else print)
    out = Path(args.output)
    header = f"# tplat calibration (noise tuned by: tplat tune {args.bag} -o {args.output})\n"
    calibration.with_sections(noise=entries, noise_info=noise_info(entries, str(args.bag)), header=header).save(out)
    if args.json:
        print(_dumps({"output": str(out), "noise": [e.as_dict() for e in entries]}))
    else:
        print(f"wrote {out}")
    return 0


def cmd_calibrate_dynamics(args: argparse.Namespace) -> int:
    from tplat_sensing.calibration import DynamicsCalibration, actuator_outputs, pose_problem
    from tplat_sensing.tuning import identify_dynamics

    _check_outputs(args, args.output)
    nominal = load_params(args.params)
    data = _load_bag(args)
    calibration = calibration_for_bag(args.calib, data.custom)
    raw = identify_dynamics(pose_problem(data, actuator_outputs(data, nominal), calibration, nominal,
                                         use_dynamics=False))  # fmt: skip
    section = DynamicsCalibration(dict(raw["values_si"]), bool(raw["use_in_ekf"]), dict(raw["fit"]))
    out = Path(args.output)
    _stage_into(out, nominal, "# tplat calibration\n", dynamics=section).save(out)
    v, fit = section.values_si, section.fit
    print(f"wrote {args.output}: l_cr1 {v['l_cr1'] * 1e3:.4f} mm, l_cr2 {v['l_cr2'] * 1e3:.4f} mm, "
          f"d_alpha {v['d_alpha'] * 1e3:.4f} mN m s/rad, tau_y {v['tau_y']:.3f} N; segment RMS "
          f"q_x {fit['segment_rms_before']['q_x_mm']:.3f} -> {fit['segment_rms_after']['q_x_mm']:.3f} mm, "
          f"alpha {fit['segment_rms_before']['alpha_deg']:.3f} -> {fit['segment_rms_after']['alpha_deg']:.3f} deg")  # fmt: skip
    return 0


def cmd_calibrate_all(args: argparse.Namespace) -> int:
    """Every stage on one calibration bag into one file (:func:`tplat_sensing.calibration.calibrate_all`)."""
    from tplat_sensing.calibration import calibrate_all

    configs = _parse_configs(args.configs)  # the arguments first, then the files
    _check_outputs(args, args.output)
    t0 = time.perf_counter()
    nominal = load_params(args.params)
    data = _load_bag(args)  # read once; every stage below works on it
    print(f"calibrating on {args.bag} ({data.duration:.1f} s)")
    calib = calibrate_all(data, nominal, configs, bag=str(args.bag), dynamics=not args.no_dynamics,
                          max_evals=args.max_evals, seconds=args.seconds,
                          length_map_form=args.length_map_form)  # fmt: skip
    header = (f"# tplat calibration (written by: tplat calibrate all {args.bag} -o {args.output})\n"
              "# length_map (5.10), kinematics (4.5)-(4.7), dynamics (l_cr, d_alpha: multiple shooting of 4.19;\n"
              "# tau_y: 4.21) and noise (S_f, S_h of 5.5, tuned per configuration), all from the one bag.\n")  # fmt: skip
    if calib.invalid:
        why = "; ".join(calib.invalid)
        if not args.write_invalid:
            raise CalibrationFailed(f"{args.bag}: calibration refused: {why}. No file written "
                                    "(--write-invalid writes it, marked invalid, for inspection)")  # fmt: skip
        calib.with_sections(header=header).save(args.output)
        print(f"tplat: wrote {args.output} MARKED INVALID ({why}); the estimators refuse it", file=sys.stderr)
        return 1
    calib.with_sections(header=header).save(args.output)
    print(f"wrote {args.output} in {time.perf_counter() - t0:.0f} s")
    return 0


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub``."""
    cal = sub.add_parser("calibrate", help="calibrate estimators on a calibration bag (the sine scene)")
    cal_sub = cal.add_subparsers(dest="calibration", required=True)

    def stage(name: str, help_: str, func: Any) -> argparse.ArgumentParser:
        """A single-stage calibration verb: BAG, -o (its other stages kept), --params, truncation, --force."""
        p = cal_sub.add_parser(name, help=help_)
        p.add_argument("bag")
        p.add_argument("-o", "--output", required=True, help="calibration YAML to write (other stages in it are kept)")
        p.add_argument("--params", default="genb")
        _add_truncation_arg(p)
        p.add_argument("--force", action="store_true", help="replace an existing -o (its other stages are kept)")
        p.set_defaults(func=func)
        return p

    form_help = ("fit of the length map (5.10): 'parasitic' (default; l = (C - C_p) g(v) with a prior on the rest, "
                 "robust where a scene puts high voltage on a short DEA) or 'free' (all 8 coefficients by least "
                 "squares, as the thesis)")  # fmt: skip
    cl = stage("lengths", "fit the length map (5.10) against the camera-tracked lengths", cmd_calibrate_lengths)
    cl.add_argument("--json", action="store_true")
    cl.add_argument("--length-map-form", choices=FORMS, default=DEFAULT_FORM, help=form_help)
    stage("kinematics", "fit the mounting offsets (w_j, v_j, a_j, b_j) to the camera data", cmd_calibrate_kinematics)
    cd = stage(
        "dynamics", "identify l_cr1, l_cr2, d_alpha (multiple shooting) and tau_y (4.21)", cmd_calibrate_dynamics
    )
    cd.add_argument("--calib", help="calibration with the length map and kinematics (default: the committed one)")
    stage("statics", "measure alpha(Delta v) of each well for the controller's well map", cmd_calibrate_statics)
    configs_help = (
        f"comma-separated ESTIMATOR[+STATES]:INTEGRATOR:RATE_HZ to tune (default {DEFAULT_CONFIGS}; "
        "the calibration records which EKF2 and EKF3 variant its robot runs, noise.ekf2_states and ekf3_states)"
    )
    ca = cal_sub.add_parser("all", help="every stage (length map, kinematics, dynamics, statics, noise) into one file")
    ca.add_argument("bag")
    ca.add_argument("-o", "--output", required=True, help="calibration YAML to write (replaced)")
    ca.add_argument("--configs", default=DEFAULT_CONFIGS, help=configs_help)
    ca.add_argument(
        "--max-evals", type=MAX_EVALS, default=150, help="filter runs per tuned configuration (default 150)"
    )
    ca.add_argument("--seconds", type=DURATION, help="tune on the first SECONDS of the bag only")
    ca.add_argument("--no-dynamics", action="store_true", help="skip the l_cr / d_alpha / tau_y identification")
    ca.add_argument("--length-map-form", choices=FORMS, default=DEFAULT_FORM, help=form_help)
    ca.add_argument("--write-invalid", action="store_true",
                    help="write a calibration that failed its checks anyway, marked invalid (exit status 1)")  # fmt: skip
    ca.add_argument("--params", default="genb")
    _add_truncation_arg(ca)
    ca.add_argument("--force", action="store_true", help="replace an existing -o")
    ca.set_defaults(func=cmd_calibrate_all)
    tu = sub.add_parser("tune", help="tune the EKF noise S_f, S_h by numerical optimisation on a calibration bag")
    tu.add_argument("bag")
    tu.add_argument("-o", "--output", required=True, help="calibration YAML to write: --calib plus the noise section")
    tu.add_argument("--calib", help="calibration to start from (default: the committed one)")
    tu.add_argument("--configs", default=DEFAULT_CONFIGS, help=configs_help)
    tu.add_argument("--max-evals", type=MAX_EVALS, default=150, help="filter runs per configuration (default 150)")
    tu.add_argument("--seconds", type=DURATION, help="tune on the first SECONDS of the bag only")
    tu.add_argument("--params", default="genb")
    tu.add_argument("--json", action="store_true")
    _add_truncation_arg(tu)
    tu.add_argument("--force", action="store_true", help="replace an existing -o")
    tu.set_defaults(func=cmd_tune)

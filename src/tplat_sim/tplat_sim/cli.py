"""The ``tplat`` command: the user's entry point to tplat's analyses and tools.

Subcommands (each one appears when it works):

* ``tplat analyze bistability``: equilibria, stability and switching voltages of the
  T-Platform (thesis sec. 4.2), with the plots of Fig. 4.2-4.4 and 4.6.
* ``tplat analyze dynamics``: well-switching time under a voltage step and the
  stiffness ratio (5.11) of the full and reduced models.
* ``tplat analyze rdea``: 3R / 1R / SU model comparison of Fig. 3.5-3.7.
* ``tplat sim``: a scene simulated offline into a rosbag2 MCAP bag.
* ``tplat bag info``: summary of a bag, including lost sample blocks.
* ``tplat run``: a scene live (hardware, camera, recorder as separate ROS 2 processes).
* ``tplat record``: live topics into a bag.
* ``tplat calibrate lengths``: fit the length map (5.10) on a calibration bag.
* ``tplat replay --stage lengths``: actuator-level self-sensing of a bag, with errors.
* ``tplat calibrate kinematics``: mounting offsets from the camera data (sec. 4.3.3).
* ``tplat replay`` (``--stage pose``): EKF2/EKF3 or a baseline, errors vs the camera.
* ``tplat bench estimators``: run time against error per estimator, integrator and rate (Fig. 5.10).
* ``tplat analyze overview``: all of the above for Gen. B with plots.
* ``tplat bag plot``: voltages, currents, DEA lengths and pose of a bag as a PNG.
* ``tplat demo``: the main job (``make demo``): the default scene live, then its
  bag summary and plot.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.bag.cdr import CdrError
from tplat_sensing.bag.reader import BagError
from tplat_sensing.bag.writer import BagWriteError
from tplat_sensing.calibration import (
    Calibration,
    CalibrationError,
    CalibrationFailed,
    calibration_for_bag,
    reference_path,
)
from tplat_sensing.hysteresis_id import TensileDataError
from tplat_sensing.params import ParameterError, TPlatformParams, load_params
from tplat_sim.fileio import atomic_write_text
from tplat_sim.scene import SceneError

DEFAULT_OUT = Path("out")


def _process_started() -> float:
    """``time.perf_counter()`` at the start of this process (Linux /proc), else at the import of this module.

    ``replay``'s real_time_factor counts from here: interpreter start-up and imports included.
    """
    try:
        ticks = os.sysconf("SC_CLK_TCK")
        with open("/proc/self/stat") as fh:
            start = int(fh.read().rsplit(")", 1)[1].split()[19]) / ticks
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return time.perf_counter() - max(0.0, uptime - start)
    except (OSError, ValueError, IndexError):
        return time.perf_counter()


PROCESS_STARTED = _process_started()


def _params_from_args(args: argparse.Namespace) -> TPlatformParams:
    params = load_params(args.params)
    if args.set:
        overrides = {}
        for item in args.set:
            if "=" not in item:
                raise ParameterError(f"--set {item!r}: expected NAME=VALUE (e.g. l_cr1=3.425mm)")
            k, v = item.split("=", 1)
            overrides[k.strip()] = v.strip()
        params = params.with_overrides(overrides)
        params = params.replace(name=f"{params.name}+{','.join(args.set)}")
    if getattr(args, "symmetric", None):
        params = params.symmetric(0 if args.symmetric == "left" else 1)
    return params


def _add_param_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default="genb", help="parameter set: gena, genb (default) or a YAML file")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a parameter; SI, or with a unit: l_cr1=3.425mm, C_1h=380,84,-51.7kPa, L_1[0]=0.026")  # fmt: skip
    p.add_argument("--symmetric", choices=("left", "right"),
                   help="set both DEA sides to the left or right values (sec. 4.2.1 assumes symmetry)")  # fmt: skip


def _plain_json(o: Any) -> Any:
    """numpy values as Python ones, and NaN/Inf as null: the JSON we print is always valid JSON."""
    if isinstance(o, dict):
        return {k: _plain_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain_json(v) for v in o]
    if hasattr(o, "tolist"):
        return _plain_json(o.tolist())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _dumps(o: Any) -> str:
    return json.dumps(_plain_json(o), allow_nan=False)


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
    res = rig_tables(args.out, max_evals=int(args.max_evals), force=args.force, log=log)
    print(_dumps(res) if args.json else format_tables(res))
    return 0


def cmd_control_sim(args: argparse.Namespace) -> int:
    """``tplat control sim``: a closed-loop scene offline (plant, RLS, EKF, controller)."""
    from tplat_sim.closed_loop import control_sim

    _check_outputs(args, args.plot)
    m, tr = control_sim(args.scene, controller=args.controller, estimator=args.estimator, plant_seed=args.plant_seed,
                        seed=args.seed, fidelity=args.fidelity, calib=args.calib, bag_out=args.out,
                        overwrite=args.force)  # fmt: skip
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
    _parse_configs(args.configs)  # a clear error before any worker starts
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.force and args.out != str(DEFAULT_OUT / "study_robots"):
        raise ParameterError(f"{out}: exists and holds files (use --force)")
    res = study_robots(args.robots, first_seed=args.first_seed, seed=args.seed, scenes=scenes,
                       fidelity=args.fidelity or DEFAULT_FIDELITY, workers=args.workers, scheduler=args.scheduler,
                       duration=args.duration, max_evals=int(args.max_evals), configs=args.configs,
                       all_draws=args.all_draws, progress=progress_bar)  # fmt: skip
    res["outputs"] = write_outputs(res, out)
    print(_dumps(res["summary"] | {"wall_s": res["wall_s"], "outputs": res["outputs"]}) if args.json
          else format_summary(res) + f"\nwrote {', '.join(res['outputs'].values())}")  # fmt: skip
    return 0


def cmd_control_study(args: argparse.Namespace) -> int:
    """``tplat control study``: tplat_sim/analysis/control_study.py."""
    from tplat_sim.analysis.control_study import control_study
    from tplat_sim.fileio import atomic_write_text

    _check_outputs(args, args.out)
    res = control_study(args.robots, first_seed=args.first_seed, workers=args.workers,
                        **({"fidelity": args.fidelity} if args.fidelity else {}),
                        progress=lambda m: print(m, file=sys.stderr, flush=True))  # fmt: skip
    if args.out:
        atomic_write_text(args.out, _dumps(res))
    if args.json:
        print(_dumps(res["summary"] | {"wall_s": res["wall_s"]}))
        return 0
    sm = res["summary"]
    print(f"control study: {sm['calibrated']} of {sm['robots']} accepted robots calibrated, {res['wall_s']:.0f} s")
    for name, q in sm.items():
        if isinstance(q, dict):
            f = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
            print(f"  {name:32s} median {f(q['median'])}  p90 {f(q['p90'])}  worst {f(q['worst'])}")
    print(f"  switches missed {sm['switches_missed']}, uncommanded {sm['uncommanded_switches']}, "
          f"safe stops {sm['safe_stops']}, max voltage {sm['max_voltage_v']}")  # fmt: skip
    return 0


def cmd_analyze_backbone(args: argparse.Namespace) -> int:
    """``tplat analyze backbone``: BCM against elastica equilibria at 0, +-2.5, +-3 kV, convergence in N."""
    from tplat_sim.analysis.backbone import backbone_report, format_report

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


def cmd_sim_tensile(args: argparse.Namespace) -> int:
    """``tplat sim tensile``: the tensile campaign of sec. 3.2.2 (Table 3.5 specimen, Table 3.6 Maxwell-Lion)."""
    from tplat_sensing.models.rdea import MaxwellLion
    from tplat_sim.tensile import TensileCampaign, simulate_campaign, write_campaign

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{out}: is not a directory")
    if (out / "tensile.csv").exists() and not args.force:
        raise ParameterError(f"{out / 'tensile.csv'} exists; --force replaces it")
    campaign = (
        TensileCampaign() if args.load_cell_noise is None else TensileCampaign(force_noise_n=args.load_cell_noise)
    )
    model = MaxwellLion()
    t0 = time.perf_counter()
    summary = write_campaign(out, simulate_campaign(model, campaign, seed=args.seed), model=model,
                             campaign=campaign, seed=args.seed)  # fmt: skip
    summary["wall_s"] = time.perf_counter() - t0
    if args.json:
        print(_dumps(summary))
    else:
        print(f"wrote {out}/tensile.csv and specimen.yaml: {len(summary['experiments'])} tests "
              f"({', '.join(summary['experiments'])}), {summary['samples']} samples at 1 kHz")  # fmt: skip
    return 0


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


def _scene_with_overrides(args: argparse.Namespace) -> Any:
    """The scene of ``args.scene`` with --duration and --fidelity applied."""
    from tplat_sim.scene import load_scene

    scene = load_scene(args.scene)
    if args.duration is not None:
        scene = scene.with_duration(args.duration)
    if getattr(args, "fidelity", None):
        scene = scene.with_fidelity(args.fidelity)
    return scene


def _add_fidelity_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fidelity", choices=("ideal", "realistic"),
                   help="the rig: 'ideal' (the estimators' own model) or 'realistic' (hysteresis, parasitics, "
                        "tolerances, assembly; docs/design-notes.md sec. 12); default: the scene's (realistic unless it says)")  # fmt: skip
    p.add_argument("--raw-draw", action="store_true",
                   help="realistic rig: skip the assembly step (the raw population, which may not switch)")  # fmt: skip


def cmd_sim(args: argparse.Namespace) -> int:
    from tplat_sim.offline import simulate_to_bag

    if args.scene == "tensile" and not Path(args.scene).exists():
        return cmd_sim_tensile(args)
    if args.load_cell_noise is not None:
        raise ParameterError("--load-cell-noise is for 'tplat sim tensile' only")
    scene = _scene_with_overrides(args)
    summary = simulate_to_bag(scene, args.out, seed=args.seed, plant_seed=args.plant_seed, ns=args.ns,
                              block_size=args.block_size, overwrite=args.force, progress=not args.json,
                              raw_draw=args.raw_draw)  # fmt: skip
    if args.json:
        print(_dumps(summary))
        return 0
    print(f"wrote {summary['bag']}: scene {scene.name} ({scene.fidelity.level} rig), {scene.duration:.1f} s simulated in {summary['wall_s']:.2f} s "
          f"({1 / summary['real_time_factor']:.0f}x faster than real time), seed {args.seed}, plant seed {args.plant_seed}")  # fmt: skip
    for topic, n in sorted(summary["messages"].items()):
        print(f"  {topic:34s} {n:7d} messages")
    return 0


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


def cmd_run(args: argparse.Namespace) -> int:
    from tplat_sim.ros.launch import run_scene

    scene = _scene_with_overrides(args)  # validate before starting any process
    main_est = "ekf3" if args.estimator == "ekf3" else "ekf2"
    integ = args.integrator or ("sdirk" if main_est == "ekf3" else "rk4")
    controller_params: dict[str, object] = {}
    if args.controller:
        from tplat_sensing.control import CONTROL_SCENES

        if args.no_sensing or args.split_sensing:
            print("tplat run: error: --controller needs the sensing node (not --no-sensing or --split-sensing)",
                  file=sys.stderr)  # fmt: skip
            return 2
        if args.scene in CONTROL_SCENES and args.alpha_ref is not None:
            print(f"tplat run: error: {args.scene!r} has its own reference program; --alpha-ref is for other scenes",
                  file=sys.stderr)  # fmt: skip
            return 2
        if args.scene in CONTROL_SCENES:
            controller_params = {"program": args.scene}
        elif args.alpha_ref is None or not math.isfinite(args.alpha_ref):
            print(f"tplat run: error: --controller on {args.scene!r} (not a control scene: "
                  f"{', '.join(CONTROL_SCENES)}) needs a finite --alpha-ref DEG", file=sys.stderr)  # fmt: skip
            return 2
        else:
            controller_params = {"program": "constant", "alpha_reference_deg": float(args.alpha_ref)}
    elif args.alpha_ref is not None:
        print("tplat run: error: --alpha-ref needs --controller", file=sys.stderr)
        return 2
    return run_scene(args.scene, scene, ns=args.ns, record=args.record, seed=args.seed, plant_seed=args.plant_seed,
                     duration=args.duration, block_size=args.block_size, command_source=args.commands,
                     force=args.force, sensing=not args.no_sensing, calib=args.calib,
                     split_sensing=args.split_sensing, camera_node=args.camera_node,
                     sensing_params={"estimator": main_est, "integrator": integ},
                     extra_estimators=("ekf3",) if args.estimator == "both" else (),
                     domain_id=args.domain_id, fidelity=args.fidelity or "", raw_draw=args.raw_draw,
                     controller=args.controller or "", controller_params=controller_params)  # fmt: skip


SOAK_TARGETS = {"lost_blocks": 0, "latency_p99_ms": 5.0, "sensing_cpu_share": 0.5}


def cmd_soak(args: argparse.Namespace) -> int:
    """``tplat soak``: the live chain for a long time; latency, CPU per node, dropped blocks, against the targets."""
    import tempfile

    from tplat_sim.ros.launch import run_scene
    from tplat_sim.scene import load_scene

    scene = load_scene(args.scene).with_duration(args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        summary_file = Path(tmp) / "sensing_summary.json"
        report: dict = {}
        print(f"tplat soak: {args.scene} live for {args.duration:g} s "
              f"(hardware, sensing{', recorder' if args.record else ''}); targets {SOAK_TARGETS}", flush=True)  # fmt: skip
        code = run_scene(args.scene, scene, record=args.record, duration=args.duration, force=False,
                         sensing_params={"summary_file": str(summary_file)}, report=report, quiet=False,
                         domain_id=args.domain_id)  # fmt: skip
        if not summary_file.is_file():
            print("tplat soak: the sensing node wrote no summary", file=sys.stderr)
            return 1
        try:
            summary = json.loads(summary_file.read_text())
        except json.JSONDecodeError:
            print(f"tplat soak: the sensing node's summary is unreadable: {summary_file.read_text()[:200]!r}",
                  file=sys.stderr)  # fmt: skip
            return 1
    cpu = {name: c["cpu_s"] / c["wall_s"] for name, c in report.get("cpu", {}).items()}
    lat = summary["latency_ms"]
    result = {
        "scene": args.scene, "duration_s": args.duration, "run_status": code,
        "lost_blocks": summary["lost_blocks"], "updates": summary["updates"], "resets": summary["resets"],
        "latency_ms": lat, "processing_ms": summary["processing_ms"],
        "sensing_cpu_share_running": summary["cpu_share_running"],
        "cpu_share_lifetime": cpu,
    }  # fmt: skip
    checks = {
        "lost_blocks": summary["lost_blocks"] <= SOAK_TARGETS["lost_blocks"],
        "latency_p99_ms": lat["p99"] is not None and lat["p99"] <= SOAK_TARGETS["latency_p99_ms"],
        "sensing_cpu_share": (summary["cpu_share_running"] or 1.0) <= SOAK_TARGETS["sensing_cpu_share"],
        "updates": summary["updates"] >= 0.99 * args.duration * 1000,
    }
    result["checks"] = checks
    result["passed"] = code == 0 and all(checks.values())
    if args.json:
        print(_dumps(result))
    else:
        print(f"sensing node: {summary['updates']} pose updates, {summary['lost_blocks']} lost blocks, "
              f"{summary['resets']} resets")  # fmt: skip
        print(f"sample-to-pose latency (publish - last sample): p50 {lat['p50']:.2f} ms, p90 {lat['p90']:.2f} ms, "
              f"p99 {lat['p99']:.2f} ms, p99.9 {lat['p999']:.2f} ms, max {lat['max']:.2f} ms")  # fmt: skip
        pr = summary["processing_ms"]
        print(f"  of which in the sensing node (block callback start -> pose published): p50 {pr['p50']:.3f} ms, "
              f"p99 {pr['p99']:.3f} ms, max {pr['max']:.2f} ms; the rest is the block's wait for delivery")  # fmt: skip
        print(f"sensing node CPU while running: {100 * summary['cpu_share_running']:.1f} % of one core")
        for k, ok in checks.items():
            print(f"  {'ok  ' if ok else 'FAIL'} {k}")
    return 0 if result["passed"] else 1


def cmd_record(args: argparse.Namespace) -> int:
    import os

    from tplat_sim.ros import recorder
    from tplat_sim.ros.launch import ros_network_env

    os.environ.update(ros_network_env(args.domain_id))  # read by rclpy.init in this process

    extra = ["--topics", *args.topics] if args.topics else []
    return recorder.main([args.out, *extra, *(["--force"] if args.force else []), "--duration", str(args.duration),
                          "--ros-args", "-r", f"__ns:=/{args.ns.strip('/')}"])  # fmt: skip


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
    lmap = calibrate_lengths(args.bag, params=params, data=_load_bag(args))
    out = Path(args.output)
    header = (f"# tplat calibration (written by: tplat calibrate lengths {args.bag} -o {args.output})\n"
              "# length_map: thesis eq. (5.10) per DEA in scaled form, fitted by least squares against\n"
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


def _parse_configs(text: str) -> list[Any]:
    """``--configs`` as EKF configurations (:func:`tplat_sensing.estimators.pose.parse_configs`)."""
    from tplat_sensing.estimators.pose import parse_configs

    try:
        return parse_configs(text)
    except ValueError as exc:
        raise ParameterError(f"--configs {exc}") from None


def cmd_tune(args: argparse.Namespace) -> int:
    """``tplat tune BAG -o FILE``: diagonal S_f, S_h per configuration by numerical optimisation (5.2.4)."""
    from tplat_sensing.calibration import NOISE_METHOD, actuator_outputs, pose_problem, tune_configs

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
    calibration.with_sections(noise=entries, noise_info={"method": NOISE_METHOD, "bag": str(args.bag)},
                              header=header).save(out)  # fmt: skip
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
                          max_evals=args.max_evals, seconds=args.seconds)  # fmt: skip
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


class _PlotSink:
    """The track and camera poses for ``replay --plot``, gathered as the replay streams (the track decimated)."""

    MAX_HZ = 200.0  # plotted track points per second of data

    def __init__(self, rate_hz: float) -> None:
        self.every = max(1, int(round(rate_hz / self.MAX_HZ)))
        self.k = 0
        self.t: list[Any] = []
        self.q: list[Any] = []
        self.cam_t: list[Any] = []
        self.cam_q: list[Any] = []

    def __call__(self, piece: Any, window: Any) -> None:
        sel = (self.k + np.arange(len(piece.t_ns))) % self.every == 0
        self.k += len(piece.t_ns)
        self.t.append(piece.t_ns[sel])
        self.q.append(piece.q[sel])
        if window is not None:
            self.cam_t.append(window.camera_stamp)
            self.cam_q.append(window.camera_q)

    def write(self, args: argparse.Namespace, res: dict) -> Path:
        from tplat_sim.analysis.bagplot import plot_pose_estimate

        t, q = np.concatenate(self.t), np.concatenate(self.q)
        cam_t, cam_q = np.concatenate(self.cam_t), np.concatenate(self.cam_q)
        n = min(len(cam_t), len(cam_q))
        t0 = t[0]
        r = res["rms"]
        title = (f"{Path(args.bag).name}: {res['estimator']} ({res['integrator']}, {res['rate_hz']:g} Hz), RMS q_x "
                 f"{r['q_x_mm']:.3f} mm, q_y {r['q_y_mm']:.3f} mm, alpha {r['alpha_deg']:.3f} deg")  # fmt: skip
        return plot_pose_estimate((t - t0) / 1e9, q, (cam_t[:n] - t0) / 1e9, cam_q[:n], args.plot, title)


class _OdometrySink:
    """``replay --out``: the estimates as nav_msgs/Odometry on /tplat/pose/odometry, written as the replay streams.

    The camera poses are copied from the bag at :meth:`close` (a second, bulk pass over its chunks).
    The writer is atomic: a replay that fails leaves no bag (and an existing one as it was).
    """

    PRE = "/tplat/"

    def __init__(self, args: argparse.Namespace) -> None:
        from tplat_sensing.bag.writer import QOS_RELIABLE, BagWriter

        self.args = args
        self.w = BagWriter(args.out, overwrite=args.force, atomic=True)
        self.w.add_topic(self.PRE + "pose/odometry", "nav_msgs/msg/Odometry", QOS_RELIABLE)
        self.w.add_topic(self.PRE + "camera/pose", "geometry_msgs/msg/PoseWithCovarianceStamped")

    def __call__(self, piece: Any, _window: Any) -> None:
        from tplat_sensing.bag import cdr
        from tplat_sensing.estimators.pose import odometry_fields

        n = piece.x.shape[1]
        kind = "ekf3" if n == 6 else "ekf2"  # the kinematic baseline's r = (q_x, alpha) is laid out as EKF2's
        m_state = 6 if n == 6 else 4
        for k in range(len(piece.t_ns)):
            if not np.all(np.isfinite(piece.q[k])):
                continue
            x = np.zeros(m_state)
            x[:n] = piece.x[k]
            P = np.zeros((m_state, m_state))  # only the diagonal of P is kept per step
            P[np.arange(n), np.arange(n)] = np.nan_to_num(piece.p_diag[k][:n]) if piece.p_diag.shape[1] == n else 0.0
            fields = odometry_fields(kind, piece.q[k], x, P)
            stamp = int(piece.t_ns[k])
            msg = {"header": {"stamp_ns": stamp, "frame_id": "base_link"}, "child_frame_id": "top_plate", **fields}
            self.w.write(self.PRE + "pose/odometry", stamp, cdr.encode("nav_msgs/msg/Odometry", msg))

    def close(self, res: dict) -> Path:
        from tplat_sensing.bag.reader import BagReader

        for b in BagReader(self.args.bag).batches([self.PRE + "camera/pose"]):
            for i in range(len(b)):
                self.w.write(self.PRE + "camera/pose", int(b.log_time_ns[i]), b.payload(i))
        keep = ("estimator", "integrator", "rate_hz", "rms", "bag", "calibration", "noise")
        self.w.set_custom_data("tplat_replay", {k: v for k, v in res.items() if k in keep})
        self.w.close()
        return Path(self.args.out)

    def abort(self) -> None:
        self.w.abort()


class _ProgressBar:
    """One status line on stderr (a TTY): stage and percentage, shown after 2 s, redrawn at most 5 times a second."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.last = 0.0
        self.shown = False

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.monotonic()
        if now - self.t0 < 2.0 or now - self.last < 0.2:
            return
        self.last, self.shown = now, True
        n = int(30 * fraction)
        print(f"\r  [{'#' * n}{'.' * (30 - n)}] {100 * fraction:3.0f} %  {stage:40s}", end="", file=sys.stderr,
              flush=True)  # fmt: skip

    def close(self) -> None:
        if self.shown:
            print("\r" + " " * 80 + "\r", end="", file=sys.stderr, flush=True)


def cmd_replay(args: argparse.Namespace) -> int:
    from tplat_sensing.replay import replay_lengths, replay_pose

    if args.stage not in ("lengths", "pose"):
        raise ParameterError(f"--stage {args.stage}: unknown (available: pose, lengths)")
    _check_outputs(args, args.plot, args.out)
    if args.stage == "pose":
        bar = _ProgressBar() if sys.stderr.isatty() and not args.no_progress else None
        plot = _PlotSink(args.rate) if args.plot else None
        out = _OdometrySink(args) if args.out else None
        sinks = [k for k in (plot, out) if k is not None]
        try:  # streams: read, estimate, score, plot and write in windows (bounded memory)
            res, _track = replay_pose(args.bag, estimator=args.estimator, integrator=args.integrator, rate_hz=args.rate,
                                      calib=args.calib, params=load_params(args.params), progress=bar,
                                      augment=args.augment, consistency=args.consistency, keep_track=False,
                                      on_piece=(lambda piece, window: [k(piece, window) for k in sinks]) if sinks else None,
                                      allow_truncated=args.allow_truncated, started=PROCESS_STARTED)  # fmt: skip
        except ValueError as exc:
            if out is not None:
                out.abort()
            raise ParameterError(str(exc)) from None
        except BaseException:
            if out is not None:
                out.abort()
            raise
        finally:
            if bar is not None:
                bar.close()
        if res["truncated"]:
            print(f"tplat: WARNING: {args.bag} is truncated or damaged ({res.get('problem')}); used the "
                  f"{res['data_seconds']:.1f} s of samples before it", file=sys.stderr)  # fmt: skip
        if plot is not None:
            res["plot"] = str(plot.write(args, res))
        if out is not None:
            res["out"] = str(out.close(res))
        if args.json:
            print(_dumps(res))
            return 0
        r = res["rms"]
        label = "+".join((res["estimator"], *res.get("augment", [])))
        print(f"system-level self-sensing of {args.bag}: {label} ({res['integrator']}, {res['rate_hz']:g} Hz)")
        print(
            f"  RMS error vs camera   q_x {r['q_x_mm']:.3f} mm   q_y {r['q_y_mm']:.3f} mm   alpha {r['alpha_deg']:.3f} deg"
        )
        print(f"  mean |alpha| error    {res['mean_abs_alpha_err_deg']:.3f} deg")
        st = res["stages_s"]
        print(f"  real-time factor      {res['real_time_factor']:.5f} (wall clock {res['wall_s']:.2f} s: start-up "
              f"{st['startup']:.2f}, io {st['io']:.2f}, RLS {st['actuator']:.2f}, EKF {st['estimator']:.2f}, "
              f"scoring {st['evaluation']:.2f} s; estimators alone {res['compute_real_time_factor']:.5f})")  # fmt: skip
        print(f"  diverged {res['diverged']} (resets {res['resets']}), rejected updates {res['rejected_updates']}")
        for name, c in ((k, res["consistency"][k]) for k in ("nis", "nees") if "consistency" in res):
            lo, hi = c["bounds_95"]
            print(f"  mean {name.upper():4s} {c['mean']:8.2f}  (chi^2 {c['dof']} dof: 95 % bounds of the mean "
                  f"{lo:.2f} .. {hi:.2f}; median {c['median']:.2f})")  # fmt: skip
        for key in ("plot", "out"):
            if key in res:
                print(f"  wrote {res[key]}")
        return 0
    res = replay_lengths(args.bag, calib=args.calib, params=load_params(args.params), physics_map=args.physics_map,
                         data=_load_bag(args), started=PROCESS_STARTED)  # fmt: skip
    if args.json:
        print(_dumps(res))
        return 0
    fmt = lambda xs, f: " / ".join("n/a" if x is None else f.format(x) for x in xs)  # noqa: E731
    print(f"actuator-level self-sensing of {args.bag} ({res['data_seconds']:.1f} s, length map: {res['length_map']})")
    if "length_rms_mm" in res:
        print(f"  DEA length RMS error          {fmt(res['length_rms_mm'], '{:.4f}')} mm   (DEA 1 / 2)")
        if res.get("physics_map_length_rms_mm"):
            print(f"    with the physics map (3.57) {fmt(res['physics_map_length_rms_mm'], '{:.4f}')} mm")
        print(f"  capacitance RMS error, steady {fmt([x * 100 for x in res['capacitance_rms_rel']], '{:.4f}')} %")
        print(f"  capacitance RMS error, all    {fmt([x * 100 for x in res['capacitance_rms_rel_all']], '{:.4f}')} %")
    print(f"  real-time factor {res['real_time_factor']:.5f} (wall clock: {res['wall_s']:.2f} s), estimator "
          f"{res['compute_real_time_factor']:.5f}, bag reading {res['io_real_time_factor']:.4f}")  # fmt: skip
    print(f"  lost blocks {res['lost_blocks']}, low-excitation periods {res['low_excitation_periods']}")
    return 0


def cmd_bench_estimators(args: argparse.Namespace) -> int:
    from tplat_sim.analysis.estimator_bench import bench_estimators

    _check_report_dir(args, DEFAULT_OUT / "bench")
    t0 = time.perf_counter()
    print(f"tplat bench estimators ({'quick' if args.quick else 'full'}) on {args.bag}")
    bench_estimators(args.bag, args.out, quick=args.quick, tune=not args.no_tune)
    print(f"wrote {args.out}/bench_estimators.csv, .json, .png in {time.perf_counter() - t0:.0f} s")
    return 0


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
    res = long_haul(scene, args.hours, calib,
                    EkfConfig(estimator=args.estimator, integrator=args.integrator), seed=args.seed,
                    plant_seed=args.plant_seed, window_s=args.window, progress=log)  # fmt: skip
    print(_dumps(res) if args.json else format_report(res))
    return 0 if res["ok"] else 1


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: the default scene live (hardware, camera, recorder), then its bag summary and plot."""
    from tplat_sensing.bag.reader import bag_info, format_info
    from tplat_sim.analysis.bagplot import plot_bag
    from tplat_sim.ros.launch import run_scene
    from tplat_sim.scene import load_scene

    _check_report_dir(args, DEFAULT_OUT / "demo")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.control:
        return _demo_control(args, out)
    bag = out / f"live_{args.scene}"
    scene = load_scene(args.scene).with_duration(args.duration)
    print(f"tplat demo: scene '{args.scene}' live for {args.duration:.0f} s "
          "(hardware with the camera stub, sensing (RLS + EKF2) and recorder nodes)\n")  # fmt: skip
    summary_file = out / f"live_{args.scene}_sensing.json"
    summary_file.unlink(missing_ok=True)
    report: dict = {}
    code = run_scene(args.scene, scene, ns="tplat", record=str(bag), duration=args.duration, force=True,
                     sensing_params={"summary_file": str(summary_file.resolve())}, report=report,
                     domain_id=args.domain_id)  # fmt: skip
    if code != 0:
        print(f"tplat demo: the live run failed (status {code})", file=sys.stderr)
        return code
    print()
    print(format_info(bag_info(bag)))
    print("\nlive real-time factor of each node (CPU seconds per second of its lifetime):")
    for name, c in report.get("cpu", {}).items():
        print(f"  {name:9s} {c['cpu_s'] / c['wall_s']:.3f}")
    pose_png = _print_live_pose_summary(bag, out / f"live_{args.scene}_pose.png")
    if summary_file.is_file():
        sm = json.loads(summary_file.read_text())
        lat, pr = sm["latency_ms"], sm["processing_ms"]
        print(f"sensing node: {sm['updates']} pose updates, {sm['lost_blocks']} dropped blocks, {sm['resets']} resets; "
              f"sample-to-pose latency at publication p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, "
              f"max {lat['max']:.1f} ms (in the node: p50 {pr['p50']:.2f} ms, p99 {pr['p99']:.2f} ms)")  # fmt: skip
    png = plot_bag(bag, out / f"live_{args.scene}.png")
    print(f"\nwrote {png}")
    if pose_png:
        print(f"wrote {pose_png} (Fig. 5.7 style: camera vs live EKF2 per DoF)")
    print(f"bag: {bag} (open with Foxglove / PlotJuggler, or `ros2 bag info` on a ROS 2 machine)")
    print("physics overview of Gen. B: .venv/bin/tplat analyze overview")
    return 0


def _demo_control(args: argparse.Namespace, out: Path) -> int:
    """``tplat demo --control``: track_steps live in closed loop on the EKF pose, its figures and plot."""
    from tplat_sim.closed_loop import live_control_metrics, plot_traces
    from tplat_sim.ros.launch import run_scene
    from tplat_sim.scene import control_plant_scene

    scene = "track_steps"
    bag = out / f"live_{scene}_sensorless"
    print(f"tplat demo --control: '{scene}' live, closed on the EKF pose (hardware, sensing, controller and "
          "recorder nodes)\n")  # fmt: skip
    code = run_scene(scene, control_plant_scene(scene), ns="tplat", record=str(bag), force=True,
                     controller="sensorless", controller_params={"program": scene}, domain_id=args.domain_id)  # fmt: skip
    if code != 0:
        print(f"tplat demo: the live run failed (status {code})", file=sys.stderr)
        return code
    m, tr = live_control_metrics(str(bag), scene)
    m.update(controller="sensorless", estimator="ekf2")
    png = out / f"live_{scene}_sensorless.png"
    plot_traces(tr, m, str(png))
    print(_dumps({k: v for k, v in m.items() if k != "events"}))
    print(f"\nwrote {png}\nbag: {bag}")
    return 0


def _print_live_pose_summary(bag: Path, png: Path | None = None) -> Path | None:
    """Table 5.1-style errors of the live pose (EKF2) and of the open-loop model, and latency percentiles.

    With ``png``, also the Fig. 5.7-style plot of the live estimate against the camera; returns its path.
    """
    import numpy as np

    from tplat_sensing.bag.reader import BagReader
    from tplat_sensing.replay import replay_pose

    odo = [(m.log_time_ns, m.decode()) for m in BagReader(bag).messages(["/tplat/pose/odometry"])]
    cam = [m.decode() for m in BagReader(bag).messages(["/tplat/camera/pose"])]
    if not odo or not cam:
        print("\n(no pose/odometry or camera/pose in the bag: no error table)")
        return None
    yaw = lambda d: 2 * np.arctan2(d["orientation"][2], d["orientation"][3])  # noqa: E731
    t = np.array([d["header"]["stamp_ns"] for _, d in odo])
    q = np.array([[d["position"][0], d["position"][1], yaw(d)] for _, d in odo])
    tc = np.array([d["header"]["stamp_ns"] for d in cam])
    qc = np.array([[d["position"][0], d["position"][1], yaw(d)] for d in cam])
    sel = (tc > t[0] + 500_000_000) & (tc < t[-1])
    err = np.column_stack([np.interp(tc[sel], t, q[:, j]) for j in range(3)]) - qc[sel]
    rms = np.sqrt(np.mean(err**2, axis=0))
    model, _ = replay_pose(bag, estimator="model")
    mr = model["rms"]
    print(
        "\nTable 5.1-style RMS errors vs the camera (live EKF2 from pose/odometry; Model = open-loop full model replay)"
    )
    print(f"  {'DoF':12s} {'Model':>9s} {'EKF2':>9s}")
    print(f"  {'q_x (mm)':12s} {mr['q_x_mm']:9.3f} {rms[0] * 1e3:9.3f}")
    print(f"  {'q_y (mm)':12s} {mr['q_y_mm']:9.3f} {rms[1] * 1e3:9.3f}")
    print(f"  {'alpha (deg)':12s} {mr['alpha_deg']:9.3f} {np.degrees(rms[2]):9.3f}")
    lat = np.array([log - d["header"]["stamp_ns"] for log, d in odo]) / 1e6
    print(f"sample-to-pose latency (recorder receive time - time of the last sample described): "
          f"p50 {np.percentile(lat, 50):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, max {lat.max():.2f} ms")  # fmt: skip
    if png is None:
        return None
    from tplat_sim.analysis.bagplot import plot_pose_estimate

    title = (f"{bag.name}: live EKF2, RMS q_x {rms[0] * 1e3:.3f} mm, q_y {rms[1] * 1e3:.3f} mm, "
             f"alpha {np.degrees(rms[2]):.3f} deg")  # fmt: skip
    return plot_pose_estimate((t - t[0]) / 1e9, q, (tc - t[0]) / 1e9, qc, png, title)


def cmd_bag_plot(args: argparse.Namespace) -> int:
    from tplat_sim.analysis.bagplot import plot_bag

    print(f"wrote {plot_bag(args.bag, args.output, ns=args.ns)}")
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


def _scene_names() -> tuple[str, ...]:
    from tplat_sim.scene import builtin_scenes

    return builtin_scenes()


def _one_line(exc: BaseException) -> str:
    """An error message on one line, whatever the user's input put into it."""
    return " ".join(str(exc).split("\n"))


def _number(lo: float, hi: float, *, integer: bool = False, unit: str = "") -> Any:
    """An argparse type: a finite number in [lo, hi] (one-line usage error otherwise, exit status 2)."""

    def parse(text: str) -> float | int:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if integer and (not v.is_integer() or "." in text or "e" in text.lower()):
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
        if not math.isfinite(v) or not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text} is outside {lo:g} .. {hi:g}{unit}")
        return int(v) if integer else v

    return parse


#: longest scene a command simulates or runs (a day; a 1e9 s request would be about 240 TB of bag)
MAX_DURATION_S = 86400.0
DURATION = _number(0.01, MAX_DURATION_S, unit=" s")
SEED = _number(0, 2**32 - 1, integer=True)
BLOCK_SIZE = _number(1, 10000, integer=True)
MAX_EVALS = _number(1, 100000, integer=True)


def _check_outputs(args: argparse.Namespace, *paths: str | None) -> None:
    """Before any work: an output that exists is replaced only with --force (one-line error otherwise)."""
    for p in paths:
        if p is None:
            continue
        if Path(p).is_dir() and not Path(p, "metadata.yaml").is_file():
            raise ParameterError(f"{p}: is a directory")
        if Path(p).exists() and not args.force:
            raise ParameterError(f"{p} exists; --force replaces it")


def _check_report_dir(args: argparse.Namespace, default: Path) -> None:
    """Before any work: a named --out directory that already holds files is written into only with --force.

    The default directories under out/ are the tools' own scratch space and are refreshed
    (``make demo`` stays idempotent); every file is written to a temporary name and renamed.
    """
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{out}: is not a directory")
    if out.resolve() == default.resolve():
        return
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise ParameterError(f"{out} is not empty; --force writes into it (replacing this command's files)")


def _add_truncation_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--allow-truncated", action="store_true",
                   help="use what a truncated or damaged bag holds before the damage (a loud warning; JSON "
                        "'truncated': true) instead of refusing it")  # fmt: skip


def _load_bag(args: argparse.Namespace, progress: Any = None) -> Any:
    """The bag of ``args.bag``, read once; a truncated one only with --allow-truncated, and then loudly."""
    from tplat_sensing.bag.data import load_bag

    data = load_bag(args.bag, progress=progress, allow_truncated=args.allow_truncated)
    if data.truncated:
        print(f"tplat: WARNING: {args.bag} is truncated or damaged ({data.problem}); using the "
              f"{data.duration:.1f} s of samples before it", file=sys.stderr)  # fmt: skip
    return data


def _namespace(text: str) -> str:
    """A ROS 2 namespace: tokens of letters, digits and '_', not starting with a digit, separated by '/'."""
    tokens = text.strip("/").split("/")
    if not text.strip("/") or not all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", t) for t in tokens) or "__" in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not a valid ROS namespace (e.g. tplat, tplat1, lab/tplat2)")
    return text.strip("/")


def _domain_id(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= v <= 232:
        raise argparse.ArgumentTypeError(f"{v} is outside the ROS domain ids 0..232")
    return v


def _add_network_args(p: argparse.ArgumentParser) -> None:
    """The options of every command that starts nodes: they talk on this host only unless the environment opens it."""
    p.add_argument("--domain-id", type=_domain_id, metavar="N",
                   help="ROS_DOMAIN_ID of the nodes (default: the environment's, else 0); discovery stays on "
                        "localhost unless ROS_AUTOMATIC_DISCOVERY_RANGE is set (README, Network)")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tplat", description="tplat: self-sensing T-Platform tools (models, analyses)")
    sub = ap.add_subparsers(dest="command", required=True)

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
    bb.add_argument("--json", action="store_true")
    bb.set_defaults(func=cmd_analyze_backbone)

    rt = an_sub.add_parser("rig-tables", help="Table 5.1 on the ideal and the realistic rig, beside the thesis")
    rt.add_argument("--out", default="out/rig_tables", help="realistic bags and calibration (default out/rig_tables)")
    rt.add_argument("--force", action="store_true", help="simulate and calibrate again even if --out has them")
    rt.add_argument("--max-evals", type=MAX_EVALS, default=150, help="noise tuning evaluations (default 150)")
    rt.add_argument("--json", action="store_true")
    rt.set_defaults(func=cmd_analyze_rig_tables)

    sim = sub.add_parser("sim", help="simulate a scene offline (faster than real time) into a rosbag2 MCAP bag")
    sim.add_argument(
        "scene",
        help=f"built-in scene ({', '.join(_scene_names())}), a scene YAML file, or 'tensile' "
        "(the tensile campaign of sec. 3.2.2 as CSV)",
    )
    sim.add_argument("--out", required=True, help="bag directory to write")
    sim.add_argument("--seed", type=SEED, default=0, help="noise seed of this run (default 0)")
    sim.add_argument("--plant-seed", type=SEED, default=1, help="seed of the plant draw; 1 = the reference robot")
    sim.add_argument("--duration", type=DURATION, help="override the scene duration [s]")
    sim.add_argument("--ns", type=_namespace, default="tplat", help="namespace of the topics (default tplat)")
    sim.add_argument(
        "--block-size", type=BLOCK_SIZE, default=20, help="samples per amplifier block (default 20 = 2 ms)"
    )
    sim.add_argument("--force", action="store_true", help="overwrite an existing bag directory")
    sim.add_argument("--json", action="store_true", help="print a JSON summary")
    _add_fidelity_args(sim)
    sim.add_argument("--load-cell-noise", type=_number(0.0, 1.0, unit=" N"), metavar="N",
                     help="tensile only: RMS force noise of the load cell [N] (default 0.005)")  # fmt: skip
    sim.set_defaults(func=cmd_sim)

    ident = sub.add_parser("identify", help="identify material models from test data")
    ident_sub = ident.add_subparsers(dest="identify", required=True)
    hy = ident_sub.add_parser("hysteresis", help="Table 3.7: five SU hysteresis configurations fitted on tensile tests")
    hy.add_argument("data", help="directory with tensile.csv (and specimen.yaml), or a CSV file (see README)")
    hy.add_argument("--json", action="store_true")
    hy.add_argument("--plot", metavar="PNG", help="stress over stretch, last cycle of each test (Fig. 3.21/3.22)")
    hy.add_argument("--force", action="store_true", help="replace an existing --plot file")
    hy.set_defaults(func=cmd_identify_hysteresis)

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

    run = sub.add_parser("run", help="run a scene live: hardware, camera, sensing (and recorder) nodes as processes")
    run.add_argument("scene", help="built-in scene or scene YAML file")
    run.add_argument(
        "--ns", type=_namespace, default="tplat", help="namespace (several platforms side by side: tplat1, tplat2)"
    )
    run.add_argument("--record", metavar="DIR", help="record all topics of the namespace into this bag")
    run.add_argument("--seed", type=SEED, default=0)
    run.add_argument("--plant-seed", type=SEED, default=1)
    run.add_argument("--duration", type=DURATION, help="override the scene duration [s]")
    run.add_argument("--block-size", type=BLOCK_SIZE, default=20, help="samples per amplifier block")
    run.add_argument("--commands", choices=("scene", "topic"), default="scene",
                     help="follow the scene's voltage program or commands on <ns>/voltage_command")  # fmt: skip
    run.add_argument("--force", action="store_true", help="overwrite the --record bag")
    run.add_argument("--no-sensing", action="store_true", help="do not start the self-sensing node(s)")
    run.add_argument("--calib", help="calibration YAML for the sensing nodes (default: reference robot)")
    run.add_argument("--estimator", choices=("ekf2", "ekf3", "both"), default="ekf2",
                     help="EKF of the sensing node; both: EKF3 (sdirk) also, as a pose node under pose_ekf3/")  # fmt: skip
    run.add_argument("--integrator", choices=("euler", "rk4", "rk45", "sdirk"),
                     help="integrator of the sensing node's EKF (default rk4 for ekf2, sdirk for ekf3)")  # fmt: skip
    run.add_argument("--split-sensing", action="store_true",
                     help="run the lengths and pose nodes as two processes instead of the one sensing node")  # fmt: skip
    run.add_argument("--controller", choices=("sensorless", "camera", "openloop"),
                     help="close the loop with the controller node (on the EKF pose, the camera, or feed-forward "
                          "only); with a control scene (track_steps, track_sine, hold_under_push) it follows "
                          "that scene's reference, else --alpha-ref")  # fmt: skip
    run.add_argument("--alpha-ref", type=float, metavar="DEG",
                     help="constant alpha reference [deg] for --controller on a scene without a reference program")  # fmt: skip
    run.add_argument("--camera-node", action="store_true",
                     help="run the camera stub as its own node (fed by ground_truth/state) instead of in the hardware node")  # fmt: skip
    _add_fidelity_args(run)
    _add_network_args(run)
    run.set_defaults(func=cmd_run)

    so = sub.add_parser("soak", help="the live chain for minutes: latency, CPU per node, dropped blocks vs targets")
    so.add_argument("--scene", default="sine")
    so.add_argument("--duration", type=DURATION, default=600.0, help="seconds (default 600)")
    so.add_argument("--record", metavar="DIR", help="also record everything (adds the recorder's load)")
    so.add_argument("--json", action="store_true")
    _add_network_args(so)
    so.set_defaults(func=cmd_soak)

    rec = sub.add_parser("record", help="record live topics into a rosbag2 MCAP bag (raw, kill-safe)")
    rec.add_argument("out", help="bag directory to create")
    rec.add_argument("--topics", nargs="*", help="topics (default: everything under the namespace)")
    rec.add_argument("--ns", type=_namespace, default="tplat")
    rec.add_argument(
        "--duration",
        type=_number(0.0, MAX_DURATION_S, unit=" s"),
        default=0.0,
        help="stop after S seconds (0 = until Ctrl-C)",
    )
    rec.add_argument("--force", action="store_true")
    _add_network_args(rec)
    rec.set_defaults(func=cmd_record)

    ov = an_sub.add_parser("overview", help="Gen. B physics overview: Table B.2 variants, dynamics, RDEA, plots")
    ov.add_argument("--out", default=str(DEFAULT_OUT / "overview"))
    ov.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    ov.set_defaults(func=cmd_overview)

    plot = bag_sub.add_parser("plot", help="PNG of voltages, currents, DEA lengths and pose over time")
    plot.add_argument("bag")
    plot.add_argument("-o", "--output", required=True, help="PNG file to write")
    plot.add_argument("--ns", type=_namespace, default="tplat")
    plot.set_defaults(func=cmd_bag_plot)

    cal = sub.add_parser("calibrate", help="calibrate estimators on a calibration bag (the sine scene)")
    cal_sub = cal.add_subparsers(dest="calibration", required=True)
    cl = cal_sub.add_parser("lengths", help="fit the length map (5.10) against the camera-tracked lengths")
    cl.add_argument("bag")
    cl.add_argument("-o", "--output", required=True, help="calibration YAML to write (other stages in it are kept)")
    cl.add_argument("--params", default="genb")
    cl.add_argument("--json", action="store_true")
    _add_truncation_arg(cl)
    cl.add_argument("--force", action="store_true", help="replace an existing -o (its other stages are kept)")
    cl.set_defaults(func=cmd_calibrate_lengths)

    ck = cal_sub.add_parser("kinematics", help="fit the mounting offsets (w_j, v_j, a_j, b_j) to the camera data")
    ck.add_argument("bag")
    ck.add_argument("-o", "--output", required=True, help="calibration YAML to write (other stages in it are kept)")
    ck.add_argument("--params", default="genb")
    _add_truncation_arg(ck)
    ck.add_argument("--force", action="store_true", help="replace an existing -o (its other stages are kept)")
    ck.set_defaults(func=cmd_calibrate_kinematics)

    cd = cal_sub.add_parser("dynamics", help="identify l_cr1, l_cr2, d_alpha (multiple shooting) and tau_y (4.21)")
    cd.add_argument("bag")
    cd.add_argument("-o", "--output", required=True, help="calibration YAML to write (other stages in it are kept)")
    cd.add_argument("--calib", help="calibration with the length map and kinematics (default: the committed one)")
    cd.add_argument("--params", default="genb")
    _add_truncation_arg(cd)
    cd.add_argument("--force", action="store_true", help="replace an existing -o (its other stages are kept)")
    cd.set_defaults(func=cmd_calibrate_dynamics)

    configs_help = "comma-separated ESTIMATOR:INTEGRATOR:RATE_HZ to tune (default ekf2:rk4:1000,ekf3:sdirk:1000)"
    ca = cal_sub.add_parser("all", help="every stage (length map, kinematics, dynamics, noise) into one file")
    ca.add_argument("bag")
    ca.add_argument("-o", "--output", required=True, help="calibration YAML to write (replaced)")
    ca.add_argument("--configs", default="ekf2:rk4:1000,ekf3:sdirk:1000", help=configs_help)
    ca.add_argument(
        "--max-evals", type=MAX_EVALS, default=150, help="filter runs per tuned configuration (default 150)"
    )
    ca.add_argument("--seconds", type=DURATION, help="tune on the first SECONDS of the bag only")
    ca.add_argument("--no-dynamics", action="store_true", help="skip the l_cr / d_alpha / tau_y identification")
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
    tu.add_argument("--configs", default="ekf2:rk4:1000,ekf3:sdirk:1000", help=configs_help)
    tu.add_argument("--max-evals", type=MAX_EVALS, default=150, help="filter runs per configuration (default 150)")
    tu.add_argument("--seconds", type=DURATION, help="tune on the first SECONDS of the bag only")
    tu.add_argument("--params", default="genb")
    tu.add_argument("--json", action="store_true")
    _add_truncation_arg(tu)
    tu.add_argument("--force", action="store_true", help="replace an existing -o")
    tu.set_defaults(func=cmd_tune)

    rp = sub.add_parser("replay", help="replay a bag through the estimators offline (deterministic)")
    rp.add_argument("bag")
    rp.add_argument(
        "--stage", default="pose", help="pose (default): the whole chain to the pose; lengths: RLS + length map only"
    )
    rp.add_argument("--estimator", default="ekf2", choices=("ekf2", "ekf3", "model", "kinematic"))
    rp.add_argument("--augment", default="", metavar="STATES",
                    help="EKF2's optional random-walk states, comma-separated: force, moment, bias "
                         "(docs/design-notes.md sec. 14; default none)")  # fmt: skip
    rp.add_argument("--consistency", action="store_true",
                    help="EKF2 on a simulator bag: mean NIS and NEES against their 95 %% chi-square bounds")  # fmt: skip
    rp.add_argument("--integrator", default="rk4", choices=("euler", "rk4", "rk45", "sdirk"),
                    help="prediction integrator; sdirk is the stiff one for EKF3 at 1 kHz")  # fmt: skip
    rp.add_argument(
        "--rate", type=_number(10.0, 1e6, unit=" Hz"), default=1000.0, help="EKF update rate [Hz] (default 1000)"
    )
    rp.add_argument("--calib", help="calibration YAML (default: the committed reference-robot calibration)")
    rp.add_argument("--physics-map", action="store_true", help="use the uncalibrated SU map (3.57) instead")
    rp.add_argument("--params", default="genb")
    rp.add_argument("--plot", metavar="PNG", help="write a Fig. 5.7-style PNG: camera vs estimate per DoF")
    rp.add_argument("--out", metavar="BAG", help="write the estimates (nav_msgs/Odometry) and camera poses to a bag")
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--no-progress", action="store_true", help="no progress line on stderr (shown on a terminal)")
    _add_truncation_arg(rp)
    rp.add_argument("--force", action="store_true", help="replace existing --plot / --out files")
    rp.set_defaults(func=cmd_replay)

    st = sub.add_parser("stress", help="numerical stress tests")
    st_sub = st.add_subparsers(dest="stress", required=True)
    se = st_sub.add_parser("estimators", help="EKF2/EKF3 per integrator under bad starts, noise, rates, input faults")
    se.add_argument("--quick", action="store_true", help="EKF2 rk4 and EKF3 sdirk on the first 8 s (about a minute)")
    se.add_argument("--bag", default="bags/steps", help="simulator bag with ground truth (default bags/steps)")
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
    cst.add_argument("--out", metavar="JSON", help="also write the rows and the summary here")
    cst.add_argument("--force", action="store_true", help="replace an existing --out file")
    cst.add_argument("--json", action="store_true")
    cst.set_defaults(func=cmd_control_study)

    sty = sub.add_parser("study", help="studies across drawn robots")
    sty_sub = sty.add_subparsers(dest="study", required=True)
    sr = sty_sub.add_parser("robots", help="each drawn robot calibrated on its own sine bag, every scene replayed "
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
    sr.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786 "
                                                           "(default: a LocalCluster here)")  # fmt: skip
    sr.add_argument("--workers", type=_number(1, 256, integer=True), default=os.cpu_count() or 1,
                    help="LocalCluster worker processes (default: one per core)")  # fmt: skip
    sr.add_argument("--duration", type=DURATION, help="cap every scene at this many seconds (short studies)")
    sr.add_argument("--max-evals", type=MAX_EVALS, default=150, help="noise tuning evaluations per configuration")
    sr.add_argument("--configs", default="ekf2:rk4:1000,ekf3:sdirk:1000", help="configurations calibrate all tunes")
    sr.add_argument("--out", default=str(DEFAULT_OUT / "study_robots"), help="rows.csv, study.json, boxplots.png")
    sr.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    sr.add_argument("--json", action="store_true", help="print the summary as JSON")
    sr.set_defaults(func=cmd_study_robots)

    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    be = bench_sub.add_parser("estimators", help="run time vs error of EKF2/EKF3 per integrator and rate (Fig. 5.10)")
    be.add_argument("--quick", action="store_true", help="3 rates on the first 12 s (under 3 minutes)")
    be.add_argument("--bag", default="bags/sine", help="reference bag (default bags/sine)")
    be.add_argument("--no-tune", action="store_true", help="skip the per-configuration S_f/S_h tuning")
    be.add_argument("--out", default=str(DEFAULT_OUT / "bench"), help="output directory")
    be.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    be.set_defaults(func=cmd_bench_estimators)

    demo = sub.add_parser("demo", help="the main job: the default scene live, its bag summary and plot")
    demo.add_argument("--scene", default="sine", help="scene to run (default: sine)")
    demo.add_argument("--duration", type=DURATION, default=20.0, help="seconds (default 20)")
    demo.add_argument("--out", default=str(DEFAULT_OUT / "demo"))
    demo.add_argument("--force", action="store_true", help="write into a named --out that already holds files")
    demo.add_argument("--control", action="store_true",
                      help="instead: track_steps live in closed loop on the EKF pose (controller node), then its "
                           "tracking figures (JSON) and plot")  # fmt: skip
    _add_network_args(demo)
    demo.set_defaults(func=cmd_demo)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except BagError as exc:  # damaged data: 1; a path that is no bag: 2
        print(f"tplat: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_status
    except CalibrationError as exc:  # a file or value that is wrong: 2; a calibration the data do not support: 1
        print(f"tplat: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_status
    except (ParameterError, SceneError, BagWriteError, CdrError) as exc:
        print(f"tplat: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except TensileDataError as exc:
        print(f"tplat: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("tplat: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our stdout went away (``tplat ... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # as a shell reports a process killed by SIGPIPE


if __name__ == "__main__":
    sys.exit(main())

"""tplat_sim's verbs of the ``tplat`` command: the simulator, the live rig and the analyses.

The command itself is :mod:`tplat_sensing.cli`; this package adds its verbs through the entry
point ``sim = tplat_sim.cli:register`` (group ``tplat.commands``), and ``python -m tplat_sim.cli``
runs the whole command with them. The verbs of tplat_sensing (``replay``, ``calibrate``,
``tune``, ``bag info|import|export``) are in :mod:`tplat_sensing.cli.sensing`. Here:

* ``tplat analyze bistability``: equilibria, stability and switching voltages of the
  T-Platform (thesis sec. 4.2), with the plots of Fig. 4.2-4.4 and 4.6.
* ``tplat analyze dynamics``: well-switching time under a voltage step and the
  stiffness ratio (5.11) of the full and reduced models.
* ``tplat analyze rdea``: 3R / 1R / SU model comparison of Fig. 3.5-3.7.
* ``tplat analyze overview``: all of the above for Gen. B with plots.
* ``tplat sim``: a scene simulated offline into a rosbag2 MCAP bag.
* ``tplat run``: a scene live (hardware, camera, recorder as separate ROS 2 processes).
* ``tplat record``: live topics into a bag.
* ``tplat soak``: the live chain for minutes against its targets.
* ``tplat control sim|study``, ``tplat study robots``, ``tplat stress``, ``tplat identify``.
* ``tplat bench estimators``: run time against error per estimator, integrator and rate (Fig. 5.10).
* ``tplat bag plot``: voltages, currents, DEA lengths and pose of a bag as a PNG.
* ``tplat demo``: the main job (``make demo``): the default scene live, then its
  bag summary and plot.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.calibration import Calibration, calibration_for_bag, reference_path
from tplat_sensing.cli import main as _tplat_main
from tplat_sensing.cli.common import (  # noqa: F401 - shared helpers, used by the verbs below
    BLOCK_SIZE,
    DEFAULT_OUT,
    DURATION,
    MAX_DURATION_S,
    MAX_EVALS,
    PROCESS_STARTED,
    SEED,
    _add_truncation_arg,
    _check_outputs,
    _check_report_dir,
    _dumps,
    _load_bag,
    _namespace,
    _number,
    _one_line,
    _plain_json,
)
from tplat_sensing.cli.sensing import _parse_configs
from tplat_sensing.fileio import atomic_write_text
from tplat_sensing.params import ParameterError, TPlatformParams, load_params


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
    from tplat_sensing.fileio import atomic_write_text
    from tplat_sim.analysis.control_study import control_study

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
    if args.params_file and not Path(args.params_file).is_file():
        print(f"tplat run: error: --params-file {args.params_file}: no such file", file=sys.stderr)
        return 2
    return run_scene(args.scene, scene, ns=args.ns, record=args.record, seed=args.seed, plant_seed=args.plant_seed,
                     duration=args.duration, block_size=args.block_size, command_source=args.commands,
                     force=args.force, sensing=not args.no_sensing, calib=args.calib,
                     split_sensing=args.split_sensing, camera_node=args.camera_node,
                     sensing_params={"estimator": main_est, "integrator": integ},
                     extra_estimators=("ekf3",) if args.estimator == "both" else (),
                     domain_id=args.domain_id, fidelity=args.fidelity or "", raw_draw=args.raw_draw,
                     controller=args.controller or "", controller_params=controller_params,
                     params_file=args.params_file)  # fmt: skip


SOAK_TARGETS = {"lost_blocks": 0, "latency_p99_ms": 5.0, "sensing_cpu_share": 0.5}


def _soak_platforms(args: argparse.Namespace) -> int:
    """``tplat soak --platforms N``: N namespaced platforms (tplat1..tplatN), each its own hardware and sensing
    node, side by side in one DDS domain; each runs as a ``tplat soak --ns`` child process and reports its JSON."""
    import subprocess

    cmd = [sys.executable, "-m", "tplat_sim.cli", "soak", "--scene", args.scene, "--duration", str(args.duration),
           "--json", *(["--domain-id", str(args.domain_id)] if args.domain_id is not None else [])]  # fmt: skip
    print(f"tplat soak: {args.platforms} platforms of {args.scene} live for {args.duration:g} s, targets per "
          f"platform {SOAK_TARGETS}", flush=True)  # fmt: skip
    procs = [subprocess.Popen([*cmd, "--ns", f"tplat{k}"], stdout=subprocess.PIPE, text=True)
             for k in range(1, args.platforms + 1)]  # fmt: skip
    results = []
    for k, proc in enumerate(procs, start=1):
        out, _ = proc.communicate()
        try:
            res = json.loads(out.strip().splitlines()[-1])
        except (json.JSONDecodeError, IndexError):
            res = {"run_status": proc.returncode, "passed": False, "problem": "no report"}
        results.append({"ns": f"tplat{k}", **res})
    ok = [r for r in results if "latency_ms" in r]
    cpu: dict[str, list[float]] = {}
    for r in ok:
        for node, share in r["cpu_share_lifetime"].items():
            cpu.setdefault(node, []).append(share)
    summary = {
        "platforms": args.platforms, "scene": args.scene, "duration_s": args.duration,
        "passed": len(ok) == args.platforms and all(r["passed"] for r in results),
        "lost_blocks": [r.get("lost_blocks") for r in results],
        "latency_p99_ms": [r["latency_ms"]["p99"] if "latency_ms" in r else None for r in results],
        "latency_max_ms": [r["latency_ms"]["max"] if "latency_ms" in r else None for r in results],
        "cpu_share_per_platform": {node: sum(v) / len(v) for node, v in cpu.items()},
        "per_platform": results,
    }  # fmt: skip
    if args.json:
        print(_dumps(summary))
    else:
        for r in results:
            lat = r.get("latency_ms") or {}
            fmt = lambda v: "n/a" if v is None else f"{v:.2f}"  # noqa: E731
            print(f"  {r['ns']}: {r.get('lost_blocks')} lost blocks, latency p99 {fmt(lat.get('p99'))} ms, max "
                  f"{fmt(lat.get('max'))} ms, {'passed' if r.get('passed') else 'FAILED'} (checks {r.get('checks')})")  # fmt: skip
        print("  CPU per platform (lifetime share of a core): "
              + ", ".join(f"{n} {100 * v:.0f} %" for n, v in summary["cpu_share_per_platform"].items()))  # fmt: skip
    return 0 if summary["passed"] else 1


def cmd_soak(args: argparse.Namespace) -> int:
    """``tplat soak``: the live chain for a long time; latency, CPU per node, dropped blocks, against the targets."""
    import tempfile

    from tplat_sim.ros.launch import run_scene
    from tplat_sim.scene import load_scene

    if args.platforms > 1:
        if args.record:
            raise ParameterError("--record records one platform: use it without --platforms")
        return _soak_platforms(args)
    scene = load_scene(args.scene).with_duration(args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        summary_file = Path(tmp) / "sensing_summary.json"
        report: dict = {}
        print(f"tplat soak: {args.scene} live for {args.duration:g} s "
              f"(hardware, sensing{', recorder' if args.record else ''}); targets {SOAK_TARGETS}", flush=True)  # fmt: skip
        code = run_scene(args.scene, scene, ns=args.ns, record=args.record, duration=args.duration, force=False,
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
        "scene": args.scene, "ns": args.ns, "duration_s": args.duration, "run_status": code,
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
    from tplat_sensing.plotting import plot_pose_estimate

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


def register(sub: Any, groups: dict[str, Any]) -> None:
    """tplat_sim's verbs (the entry point ``sim`` of the group ``tplat.commands``): analyze, sim, run, soak,
    record, demo, control, study, stress, bench, identify, and ``bag plot`` in the bag group of tplat_sensing."""
    bag_sub = groups["bag"]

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
    run.add_argument("--params-file", metavar="YAML",
                     help="your parameters for the nodes (keys /**/<node>, as src/*/config/*.yaml), loaded after "
                          "the packaged files and this command's settings")  # fmt: skip
    _add_fidelity_args(run)
    _add_network_args(run)
    run.set_defaults(func=cmd_run)

    so = sub.add_parser("soak", help="the live chain for minutes: latency, CPU per node, dropped blocks vs targets")
    so.add_argument("--scene", default="sine")
    so.add_argument("--duration", type=DURATION, default=600.0, help="seconds (default 600)")
    so.add_argument("--record", metavar="DIR", help="also record everything (adds the recorder's load)")
    so.add_argument("--json", action="store_true")
    so.add_argument("--ns", type=_namespace, default="tplat", help="namespace of the platform (default tplat)")
    so.add_argument("--platforms", type=_number(1, 32, integer=True), default=1,
                    help="run N platforms side by side (namespaces tplat1..tplatN, one DDS domain); report each")  # fmt: skip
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


def build_parser() -> argparse.ArgumentParser:
    """The whole ``tplat`` parser (tplat_sensing's verbs and these), as :func:`tplat_sensing.cli.build_parser`."""
    from tplat_sensing.cli import build_parser as _build

    return _build(extra=(register,))


def main(argv: list[str] | None = None) -> int:
    """``python -m tplat_sim.cli``: the ``tplat`` command with this package's verbs, installed entry points or not."""
    return _tplat_main(argv, extra=(register,))


if __name__ == "__main__":
    from tplat_sim.cli import main as _main  # this module by its name: its register() is the entry point's

    sys.exit(_main())

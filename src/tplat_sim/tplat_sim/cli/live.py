"""The live rig: ``tplat run``, ``soak``, ``record`` and ``demo`` (ROS 2 processes, :mod:`tplat_sim.ros.launch`)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.cli.common import (
    BLOCK_SIZE,
    DEFAULT_OUT,
    DURATION,
    MAX_DURATION_S,
    SEED,
    _add_network_args,
    _check_report_dir,
    _dumps,
    _namespace,
    _number,
)
from tplat_sensing.params import ParameterError
from tplat_sensing.ros import EXECUTORS
from tplat_sim.cli.common import (
    _add_fidelity_args,
    _scene_with_overrides,
)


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
    if args.record_topics and not args.record:
        print("tplat run: error: --record-topics needs --record", file=sys.stderr)
        return 2
    return run_scene(args.scene, scene, ns=args.ns, record=args.record, seed=args.seed, plant_seed=args.plant_seed,
                     duration=args.duration, block_size=args.block_size, command_source=args.commands,
                     force=args.force, sensing=not args.no_sensing, calib=args.calib,
                     split_sensing=args.split_sensing, camera_node=args.camera_node,
                     sensing_params={"estimator": main_est, "integrator": integ},
                     extra_estimators=("ekf3",) if args.estimator == "both" else (),
                     domain_id=args.domain_id, fidelity=args.fidelity or "", raw_draw=args.raw_draw,
                     controller=args.controller or "", controller_params=controller_params,
                     params_file=args.params_file, record_topics=tuple(args.record_topics))  # fmt: skip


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

    from tplat_sensing.network import ros_network_env
    from tplat_sim.ros import recorder

    os.environ.update(ros_network_env(args.domain_id))  # read by rclpy.init in this process

    extra = ["--topics", *args.topics] if args.topics else []
    return recorder.main([args.out, *extra, *(["--force"] if args.force else []), "--duration", str(args.duration),
                          "--executor", args.executor, "--ros-args", "-r", f"__ns:=/{args.ns.strip('/')}"])  # fmt: skip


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
    print(f"bag: {bag} (open with Foxglove, layout docs/foxglove/tplat_layout.json; PlotJuggler; or `ros2 bag info` "
          "on a ROS 2 machine); its 3D view as a PNG: tplat bag view " + str(bag))  # fmt: skip
    print("physics overview of Gen. B: .venv/bin/tplat analyze overview")
    return 0


#: what ``tplat demo --control`` records (the figures of live_control_metrics, its plot, and the camera for a look)
CONTROL_DEMO_TOPICS = ("amplifier/samples", "ground_truth/state", "pose/odometry", "controller/state", "voltage_command",
                       "controller/diagnostics", "camera/pose")  # fmt: skip


def _demo_control(args: argparse.Namespace, out: Path) -> int:
    """``tplat demo --control``: track_steps live in closed loop on the EKF pose, its figures and plot."""
    from tplat_sim.closed_loop import live_control_metrics, plot_traces
    from tplat_sim.ros.launch import run_scene
    from tplat_sim.scene import control_plant_scene

    scene = "track_steps"
    bag = out / f"live_{scene}_sensorless"
    print(f"tplat demo --control: '{scene}' live, closed on the EKF pose (hardware, sensing, controller and "
          "recorder nodes)\n")  # fmt: skip
    # what the figures and the plot need, not every topic: with all of them (4 kHz of messages) the recorder, the
    # sensing node and the hardware node outran this 2-core machine, the poses came late and the loop stopped safe
    code = run_scene(scene, control_plant_scene(scene), ns="tplat", record=str(bag), force=True,
                     controller="sensorless", controller_params={"program": scene}, domain_id=args.domain_id,
                     record_topics=CONTROL_DEMO_TOPICS, sensing_params={"publish_estimates": False})  # fmt: skip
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


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add this group's verbs to ``sub`` (``groups``: other packages' verb groups, e.g. ``bag``)."""
    run = sub.add_parser("run", help="run a scene live: hardware, camera, sensing (and recorder) nodes as processes")
    run.add_argument("scene", help="built-in scene or scene YAML file")
    run.add_argument(
        "--ns", type=_namespace, default="tplat", help="namespace (several platforms side by side: tplat1, tplat2)"
    )
    run.add_argument("--record", metavar="DIR", help="record all topics of the namespace into this bag")
    run.add_argument("--record-topics", nargs="+", metavar="TOPIC", default=(),
                     help="with --record: only these topics (relative to the namespace, e.g. amplifier/samples "
                          "pose/odometry); a lighter recording for a loaded machine")  # fmt: skip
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
    rec.add_argument("--executor", choices=EXECUTORS, default="events",
                     help="rclpy's EventsExecutor (C++; default) or the SingleThreadedExecutor")  # fmt: skip
    rec.add_argument(
        "--duration",
        type=_number(0.0, MAX_DURATION_S, unit=" s"),
        default=0.0,
        help="stop after S seconds (0 = until Ctrl-C)",
    )
    rec.add_argument("--force", action="store_true")
    _add_network_args(rec)
    rec.set_defaults(func=cmd_record)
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

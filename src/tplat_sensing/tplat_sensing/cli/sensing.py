"""tplat_sensing's verbs: ``replay``, ``calibrate``, ``tune`` and ``bag`` (info, import, export).

What a lab with a real rig needs, without the simulator package: read a bag (recorded live
or imported from its own logs), calibrate the estimators on it, and replay it through them.
:func:`register` adds them to the ``tplat`` parser (:mod:`tplat_sensing.cli`).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.calibration import Calibration, CalibrationError, CalibrationFailed, calibration_for_bag
from tplat_sensing.cli.common import (
    DEFAULT_OUT,
    DURATION,
    MAX_EVALS,
    PROCESS_STARTED,
    _add_truncation_arg,
    _check_outputs,
    _dumps,
    _load_bag,
    _number,
    _ProgressBar,
)
from tplat_sensing.params import ParameterError, TPlatformParams, load_params

__all__ = ["register"]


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


def cmd_bag_view(args: argparse.Namespace) -> int:
    """``tplat bag view BAG``: the platform markers of a bag at a few instants, as a PNG (what a 3D panel shows)."""
    from tplat_sensing.bag.reader import BagReader
    from tplat_sensing.markers import decode_marker_array
    from tplat_sensing.plotting import plot_platform_view

    if Path(args.output).resolve() != (DEFAULT_OUT / "bag_view.png").resolve():  # out/ is the tools' scratch
        _check_outputs(args, args.output)
    reader = BagReader(args.bag)
    arrays: list[tuple[int, list]] = []  # (log time, markers) of every MarkerArray, in order
    for b in reader.batches([args.topic]):
        for i in range(len(b)):
            try:
                arrays.append((int(b.log_time_ns[i]), decode_marker_array(b.payload(i))[2]))
            except ValueError as exc:
                raise ParameterError(f"{args.bag}: {args.topic} message {len(arrays)}: {exc}") from None
    if not arrays:
        raise ParameterError(f"{args.bag}: no {args.topic} messages (bags of tplat run, or of tplat replay --out, "
                             "have them)")  # fmt: skip
    arrays.sort(key=lambda a: a[0])
    t0, t1 = arrays[0][0], arrays[-1][0]
    at = args.at if args.at else list(np.linspace(0.0, (t1 - t0) / 1e9, 4))
    frames = []
    for t in at:
        if not 0.0 <= t <= (t1 - t0) / 1e9 + 1e-9:
            raise ParameterError(f"--at {t:g}: outside the markers' 0..{(t1 - t0) / 1e9:.2f} s")
        newest: dict[str, list] = {}  # per namespace, the newest array at or before t
        for stamp, markers in arrays:
            if stamp > t0 + t * 1e9:
                break
            for m in markers:
                newest.setdefault(m.ns, {})[m.id] = m
        frames.append((float(t), [m for ms in newest.values() for m in ms.values()]))
    png = plot_platform_view(frames, args.output, f"{args.bag}: {args.topic} (estimate solid, camera green)")
    print(f"wrote {png}: {len(frames)} instants of {len(arrays)} marker arrays")
    return 0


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
        from tplat_sensing.plotting import plot_pose_estimate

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

    Also /tplat/markers (visualization_msgs/MarkerArray, 30 Hz): the platform drawn at the estimate
    (namespace ``estimate``) and at the camera pose (``camera``), from the kinematics with the
    calibrated parameters (:mod:`tplat_sensing.markers`). The camera poses are copied from the bag
    at :meth:`close` (a second, bulk pass over its chunks). The writer is atomic: a replay that
    fails leaves no bag (and an existing one as it was).
    """

    PRE = "/tplat/"

    def __init__(self, args: argparse.Namespace) -> None:
        from tplat_sensing.bag.reader import BagReader
        from tplat_sensing.bag.writer import QOS_RELIABLE, BagWriter
        from tplat_sensing.markers import MARKER_ARRAY, RateLimit

        self.args = args
        custom = BagReader(args.bag).peek_custom_data()
        self.params = calibration_for_bag(args.calib, custom).apply_to(load_params(args.params))
        self.w = BagWriter(args.out, overwrite=args.force, atomic=True)
        self.w.add_topic(self.PRE + "pose/odometry", "nav_msgs/msg/Odometry", QOS_RELIABLE)
        self.w.add_topic(self.PRE + "camera/pose", "geometry_msgs/msg/PoseWithCovarianceStamped")
        self.w.add_topic(self.PRE + "markers", MARKER_ARRAY, QOS_RELIABLE)
        self.marker_rate = RateLimit()

    def _markers(self, stamp: int, q: Any, ns: str) -> None:
        from tplat_sensing.markers import encode_marker_array, platform_markers

        self.w.write(self.PRE + "markers", stamp, encode_marker_array(platform_markers(q, self.params, ns), stamp))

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
            if self.marker_rate(stamp):
                self._markers(stamp, piece.q[k], "estimate")

    def close(self, res: dict) -> Path:
        from tplat_sensing.bag import cdr
        from tplat_sensing.bag.reader import BagReader
        from tplat_sensing.markers import RateLimit

        rate = RateLimit()
        for b in BagReader(self.args.bag).batches([self.PRE + "camera/pose"]):
            for i in range(len(b)):
                self.w.write(self.PRE + "camera/pose", int(b.log_time_ns[i]), b.payload(i))
                m = cdr.decode("geometry_msgs/msg/PoseWithCovarianceStamped", b.payload(i))
                stamp = int(m["header"]["stamp_ns"])
                if rate(stamp):
                    (x, y, _), (_, _, qz, qw) = m["position"], m["orientation"]
                    self._markers(int(b.log_time_ns[i]), (x, y, 2 * math.atan2(qz, qw)), "camera")
        keep = ("estimator", "integrator", "rate_hz", "rms", "bag", "calibration", "noise")
        self.w.set_custom_data("tplat_replay", {k: v for k, v in res.items() if k in keep})
        self.w.close()
        return Path(self.args.out)

    def abort(self) -> None:
        self.w.abort()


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


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add ``bag`` (info, import, export), ``calibrate``, ``tune`` and ``replay`` to ``sub``; ``groups["bag"]`` is
    the bag verb's subparsers, for other packages' bag tools (tplat_sim adds ``bag plot``)."""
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
    view = bag_sub.add_parser("view", help="the platform markers (visualization_msgs/MarkerArray) at a few instants "
                                           "as a PNG: the 3D view without a viewer")  # fmt: skip
    view.add_argument("bag")
    view.add_argument("-o", "--output", default="out/bag_view.png", help="PNG to write (default out/bag_view.png)")
    view.add_argument("--at", type=float, nargs="+", metavar="T", help="seconds from the first marker (default: 4 "
                                                                        "instants across the bag)")  # fmt: skip
    view.add_argument("--topic", default="/tplat/markers")
    view.add_argument("--force", action="store_true")
    view.set_defaults(func=cmd_bag_view)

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
    groups["bag"] = bag_sub

"""``tplat replay``: a bag through the estimators offline, streamed, against the camera (sec. 5.1, Table 5.1)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.calibration import calibration_for_bag
from tplat_sensing.cli.common import (
    PROCESS_STARTED,
    _add_truncation_arg,
    _check_outputs,
    _dumps,
    _load_bag,
    _number,
    _ProgressBar,
)
from tplat_sensing.params import ParameterError, load_params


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
        from tplat_sensing.markers import MARKER_ARRAY, MarkerStream

        self.args = args
        custom = BagReader(args.bag).peek_custom_data()
        params = calibration_for_bag(args.calib, custom).apply_to(load_params(args.params))
        self.markers = {ns: MarkerStream(params, ns) for ns in ("estimate", "camera")}
        self.w = BagWriter(args.out, overwrite=args.force, atomic=True)
        self.w.add_topic(self.PRE + "pose/odometry", "nav_msgs/msg/Odometry", QOS_RELIABLE)
        self.w.add_topic(self.PRE + "camera/pose", "geometry_msgs/msg/PoseWithCovarianceStamped")
        self.w.add_topic(self.PRE + "markers", MARKER_ARRAY, QOS_RELIABLE)

    def _markers(self, ns: str, stamp: int, q: Any, log_time: int) -> None:
        """The platform at q in namespace ns, if one is due at stamp (<= 30 Hz), written at log_time."""
        stream = self.markers[ns]
        if stream.due(stamp):
            self.w.write(self.PRE + "markers", log_time, stream.encode(stamp, q))

    def __call__(self, piece: Any, _window: Any) -> None:
        from tplat_sensing.bag import cdr
        from tplat_sensing.estimators.pose import odometry_fields

        n_x = piece.x.shape[1]
        kind = "ekf3" if n_x in (6, 10) else "ekf2"  # the kinematic baseline's r = (q_x, alpha) is laid out as EKF2's
        m_state = 6 if kind == "ekf3" else 4
        n = min(n_x, m_state)  # augmented (8, 10 states): the model's first four or six; the rest not in Odometry
        for k in range(len(piece.t_ns)):
            if not np.all(np.isfinite(piece.q[k])):
                continue
            x = np.zeros(m_state)
            x[:n] = piece.x[k][:n]
            P = np.zeros((m_state, m_state))  # only the diagonal of P is kept per step
            P[np.arange(n), np.arange(n)] = np.nan_to_num(piece.p_diag[k][:n]) if piece.p_diag.shape[1] == n_x else 0.0
            fields = odometry_fields(kind, piece.q[k], x, P)
            stamp = int(piece.t_ns[k])
            msg = {"header": {"stamp_ns": stamp, "frame_id": "base_link"}, "child_frame_id": "top_plate", **fields}
            self.w.write(self.PRE + "pose/odometry", stamp, cdr.encode("nav_msgs/msg/Odometry", msg))
            self._markers("estimate", stamp, piece.q[k], stamp)

    def close(self, res: dict) -> Path:
        from tplat_sensing.bag import bulk
        from tplat_sensing.bag.reader import BagReader
        from tplat_sensing.control import yaw_of

        for b in BagReader(self.args.bag).batches([self.PRE + "camera/pose"]):
            f, bad = bulk.decode_many(b.msgtype, b.buf, b.start, b.length)  # the poses of the chunk at once
            for i in range(len(b)):
                self.w.write(self.PRE + "camera/pose", int(b.log_time_ns[i]), b.payload(i))
                if not bad[i]:
                    q = (f["position"][i, 0], f["position"][i, 1], yaw_of(f["orientation"][i]))
                    self._markers("camera", int(f["header.stamp_ns"][i]), q, int(b.log_time_ns[i]))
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
            integrator = args.integrator or ("sdirk" if args.estimator == "ekf3" else "rk4")  # as tplat run
            res, _track = replay_pose(args.bag, estimator=args.estimator, integrator=integrator, rate_hz=args.rate,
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
    """Add this group's verbs to ``sub``."""
    rp = sub.add_parser("replay", help="replay a bag through the estimators offline (deterministic)")
    rp.add_argument("bag")
    rp.add_argument(
        "--stage", default="pose", help="pose (default): the whole chain to the pose; lengths: RLS + length map only"
    )
    rp.add_argument("--estimator", default="ekf2", choices=("ekf2", "ekf3", "model", "kinematic"))
    rp.add_argument("--augment", metavar="STATES",
                    help="the EKF's optional random-walk states, comma-separated: force, moment, bias, or none "
                         "(docs/design-notes.md sec. 14; default: the calibration's noise.ekf2_states, or "
                         "ekf3_states for --estimator ekf3)")  # fmt: skip
    rp.add_argument("--consistency", action="store_true",
                    help="EKF2 or EKF3 on a simulator bag: mean NIS and NEES against their 95 %% chi-square bounds")  # fmt: skip
    rp.add_argument("--integrator", choices=("euler", "rk4", "rk45", "sdirk"),
                    help="prediction integrator (default rk4; sdirk for ekf3, whose full model is stiff: rk4 "
                         "diverges on it at 1 kHz)")  # fmt: skip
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

"""Offline replay of recorded bags through the estimators (same core code as the nodes).

``replay_lengths`` runs the actuator-level stage on a bag's amplifier blocks. The
node feeds one block at a time; offline, each run of consecutive blocks (no
sequence gap) goes to the RLS kernel in one call. The estimator is a per-sample
state machine, so the outputs are identical (test), and the per-block Python
overhead disappears. The bag's ground truth (simulator bags) gives the errors;
camera frames give the calibration targets (:func:`calibrate_lengths`).

``replay_pose`` streams: it reads the bag in windows, runs the RLS, the EKF and the scoring
against the camera on each, and keeps sums, not samples, so its memory does not grow with
the bag (results equal one pass over the whole bag to 1e-12, ``tests/test_streaming.py``).

Real-time factors (wall or compute seconds per data second):

* ``real_time_factor``: the wall clock from the start of the process (the CLI; in a
  library call, from the call) to the result: what a user waits;
* ``compute_real_time_factor``: the estimators alone, RLS + length map + EKF (the
  thesis' definition, Fig. 5.10), split into ``actuator_`` and ``estimator_real_time_factor``;
* ``stages_s``: seconds of start-up (imports, kernel loading), io (reading and
  decoding), actuator, estimator and evaluation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.bag.data import BagData, load_bag
from tplat_sensing.calibration import actuator_outputs, calibration_for_bag, fit_lengths
from tplat_sensing.estimators import capacitance_rls as rls
from tplat_sensing.estimators.actuator import ActuatorEstimator, DeaEstimates, run_actuator_stage
from tplat_sensing.estimators.length_map import DEFAULT_FORM, CalibratedLengthMap, PhysicsLengthMap
from tplat_sensing.flags import DeaHealth, EkfFlag
from tplat_sensing.params import TPlatformParams, load_params

F64 = NDArray[np.float64]


def _interp_truth(data: BagData, key: str, stamps: NDArray[np.int64]) -> F64:
    x = data.truth[key]
    return np.column_stack([np.interp(stamps, data.truth_stamp, x[:, j]) for j in range(x.shape[1])])


def steady_mask(data: BagData, stamps: NDArray[np.int64], *, max_alpha_rate: float = np.radians(2.0),
                max_qx_rate: float = 1e-3, margin_s: float = 0.05) -> NDArray[np.bool_]:  # fmt: skip
    """Output times in steady phases: platform nearly at rest (true rates below the limits) for +-margin."""
    qd = data.truth["q_dot"]
    still = (np.abs(qd[:, 2]) < max_alpha_rate) & (np.abs(qd[:, 0]) < max_qx_rate)
    # erode by the margin (truth at 1 kHz)
    k = int(margin_s * 1000)
    if k > 0:
        run = np.convolve(~still, np.ones(2 * k + 1), mode="same") == 0
    else:
        run = still
    idx = np.searchsorted(data.truth_stamp, stamps).clip(0, len(run) - 1)
    return run[idx]


def evaluate_lengths(data: BagData, est: DeaEstimates, *, skip_s: float = 0.1) -> dict[str, Any]:
    """Errors of the estimates against the simulator's ground truth."""
    if not len(data.truth_stamp):
        return {}
    t_rel = (est.stamp_ns - data.block_stamp[0]) / 1e9
    use = t_rel > skip_s  # initial convergence
    c_true = _interp_truth(data, "capacitance", est.stamp_ns)
    l_true = _interp_truth(data, "dea_length", est.stamp_ns)
    rel = (est.capacitance - c_true) / c_true
    steady = steady_mask(data, est.stamp_ns) & use
    dl = est.length - l_true
    rms = lambda x, m: np.sqrt(np.mean(x[m] ** 2, axis=0)).tolist() if m.any() else [None, None]  # noqa: E731
    return {
        "length_rms_mm": [v * 1e3 for v in rms(dl, use)],
        "length_rms_steady_mm": [None if v is None else v * 1e3 for v in rms(dl, steady)],
        "capacitance_rms_rel": rms(rel, steady),
        "capacitance_rms_rel_all": rms(rel, use),
        "capacitance_max_rel_steady": np.max(np.abs(rel[steady]), axis=0).tolist() if steady.any() else [None, None],
        "steady_fraction": float(steady.mean()),
        "nan_outputs": int(
            np.count_nonzero(~np.isfinite(est.length)) + np.count_nonzero(~np.isfinite(est.capacitance))
        ),
    }


def replay_lengths(bag: str | Path, *, calib: str | Path | None = None, params: TPlatformParams | None = None,
                   cfg: rls.RlsConfig | None = None, physics_map: bool = False,
                   data: BagData | None = None, started: float | None = None) -> dict[str, Any]:  # fmt: skip
    """``tplat replay BAG --stage lengths``: run, evaluate, time (in memory: the evaluation needs the ground truth).

    ``started``: the ``time.perf_counter()`` that ``real_time_factor``'s wall clock counts from
    (the CLI: the process start; default: this call, plus the reading of ``data`` if given).
    """
    t_call = time.perf_counter()
    params = params or load_params("genb")
    bag_given = data is not None
    data = data if data is not None else load_bag(bag)
    calibration = None if physics_map else calibration_for_bag(calib, data.custom)
    lmap = PhysicsLengthMap.from_params(params) if calibration is None else calibration.length_map_for(params)
    est = ActuatorEstimator(lmap, cfg)
    est.warm_up()  # compile/load the kernels outside the timed run
    out, compute_s = run_actuator_stage(data, est)
    res = {
        "bag": str(bag),
        "stage": "lengths",
        "length_map": lmap.kind,
        "calibration": None if calibration is None else calibration.source,
        **evaluate_lengths(data, out),
        "real_time_factor": math.nan,  # below: the wall clock to the result
        "compute_real_time_factor": compute_s / data.duration,
        "io_real_time_factor": data.read_seconds / data.duration,
        "data_seconds": data.duration,
        "truncated": data.truncated,
        **({"problem": data.problem} if data.truncated else {}),
        "outputs": len(out),
        "lost_blocks": out.lost_blocks,
        "low_excitation_periods": int(np.count_nonzero(out.health & DeaHealth.LOW_EXCITATION)),
    }
    if not physics_map and isinstance(lmap, CalibratedLengthMap):
        phys = PhysicsLengthMap.from_params(params)
        res_phys = evaluate_lengths(
            data, DeaEstimates(**{**out.__dict__, "length": phys(out.capacitance, out.actuation_voltage)})
        )
        res["physics_map_length_rms_mm"] = res_phys.get("length_rms_mm")
    t_from = started if started is not None else t_call - (data.read_seconds if bag_given else 0.0)
    res["wall_s"] = time.perf_counter() - t_from
    res["real_time_factor"] = res["wall_s"] / data.duration
    return res


def calibrate_lengths(bag: str | Path, *, params: TPlatformParams | None = None,
                      data: BagData | None = None, form: str = DEFAULT_FORM) -> CalibratedLengthMap:  # fmt: skip
    """Fit the length map (5.10) of each DEA on a calibration bag (the ``sine`` scene).

    Targets: camera pivot distances minus 2 l_crj (nominal) at the frame capture times.
    Inputs: the RLS capacitance and actuation voltage, interpolated to those times.
    ``data``: the bag already loaded (``bag`` then only names it). ``form``: the map's fit form
    (:func:`tplat_sensing.estimators.length_map.fit_length_map`).
    """
    params = params or load_params("genb")
    data = data if data is not None else load_bag(bag)
    return fit_lengths(data, actuator_outputs(data, params), params, str(bag), form=form)


def _concat_tracks(pieces: list[Any], stream: Any) -> Any:
    from tplat_sensing.estimators.pose import PoseTrack

    cat = lambda name: np.concatenate([getattr(t, name) for t in pieces])  # noqa: E731
    return PoseTrack(cat("t_ns"), cat("q"), cat("x"), cat("p_diag"), cat("nis"), cat("flags"), list(stream.resets),
                     min_p_eig=stream.min_p_eig)  # fmt: skip


def replay_pose(bag: str | Path, *, estimator: str = "ekf2", integrator: str = "rk4", rate_hz: float = 1000.0,
                augment: tuple[str, ...] | str | None = None, consistency: bool = False,
                calib: str | Path | None = None, params: TPlatformParams | None = None,
                progress: Callable[[str, float], None] | None = None, data: BagData | None = None,
                window_s: float = 10.0, keep_track: bool = True, on_piece: Callable[[Any, BagData | None], None] | None = None,
                allow_truncated: bool = False, started: float | None = None) -> tuple[dict[str, Any], Any]:  # fmt: skip
    """``tplat replay BAG --estimator ...``: actuator stage, then EKF2/EKF3 or a baseline, against the camera.

    Streams: the bag is read, estimated and scored in windows of ``window_s`` seconds
    (:func:`~tplat_sensing.bag.data.iter_bag`, :class:`~tplat_sensing.estimators.pose.PoseStream`,
    :class:`~tplat_sensing.estimators.pose.PoseErrorStream`), so memory does not grow with the
    bag; the results equal those of one pass over the whole arrays (``data`` given: the bag
    already in memory, one window). ``kinematic`` and ``consistency`` need the whole arrays
    and read the bag into memory. ``on_piece(track_piece, window)`` sees each piece of the
    track as it is made (``--plot``, ``--out``); ``keep_track=False`` keeps none and returns
    None for the track. ``started``: the ``time.perf_counter()`` the wall clock of
    ``real_time_factor`` counts from (the CLI: the process start; default: this call).
    ``augment``: the optional states; None: the calibration's choice (:meth:`Calibration.default_states`).
    """
    from tplat_sensing.bag.data import iter_bag
    from tplat_sensing.bag.reader import BagReader
    from tplat_sensing.estimators.pose import EkfConfig, PoseErrorStream, PoseStream, kinematic_inversion

    t_call = time.perf_counter()
    started = t_call if started is None else started
    nominal = params or load_params("genb")
    if estimator not in ("ekf2", "ekf3", "model", "kinematic"):
        raise ValueError(f"estimator must be ekf2, ekf3, model or kinematic, got {estimator!r}")
    if consistency and estimator not in ("ekf2", "ekf3"):
        raise ValueError("consistency needs --estimator ekf2 or ekf3 and a bag with ground_truth/state")
    whole = data is not None or consistency or estimator == "kinematic"
    if whole and data is None:
        data = load_bag(bag, progress=progress, truth=consistency, allow_truncated=allow_truncated)
    custom = data.custom if data is not None else BagReader(bag).peek_custom_data()
    calibration = calibration_for_bag(calib, custom)  # without --calib: the reference of the bag's rig
    # the open-loop model always takes the identified dynamics; the EKF where calibration found them better
    p = calibration.apply_to(nominal, use_dynamics=True if estimator == "model" else None)
    actuator = ActuatorEstimator(calibration.length_map_for(nominal))
    actuator.warm_up()
    noise_used = None
    if estimator in ("ekf2", "ekf3"):
        cfg = EkfConfig(estimator=estimator, integrator=integrator, rate_hz=rate_hz,
                        augment=calibration.states_for(estimator, augment))  # fmt: skip
        noise = calibration.noise_for(estimator, integrator, rate_hz, cfg.augment)
        cfg = calibration.config_with_noise(cfg)
        noise_used = "default" if noise is None else f"tuned {noise.label}"
    else:
        cfg = EkfConfig(estimator="ekf3", integrator="sdirk", rate_hz=rate_hz)
        integrator = "sdirk" if estimator == "model" else "none"
    stream = PoseStream(p, cfg, updates=estimator != "model")
    errs = PoseErrorStream()
    pieces: list[Any] = []
    stages = {"startup": 0.0, "io": 0.0, "actuator": 0.0, "estimator": 0.0, "evaluation": 0.0}
    counts = {"rejected": 0, "not_pd": 0, "singular": 0, "cameras": 0}
    n_samples, truncated, problems, warm, dea_all = 0, False, [], False, None
    t_end_ns = None

    def take(piece: Any, window: BagData | None) -> None:
        nonlocal t_end_ns
        t0 = time.perf_counter()
        cam_t = window.camera_stamp if window is not None else np.zeros(0, np.int64)
        cam_q = window.camera_q if window is not None else np.zeros((0, 3))
        errs.feed(piece, cam_t, cam_q)
        counts["rejected"] += int(np.count_nonzero(piece.flags & EkfFlag.REJECTED))
        counts["not_pd"] += int(np.count_nonzero(piece.flags & EkfFlag.NOT_PD))
        counts["cameras"] += len(cam_t)
        if len(piece.t_ns):
            t_end_ns = int(piece.t_ns[-1])
        if keep_track:
            pieces.append(piece)
        if on_piece is not None:
            on_piece(piece, window)
        stages["evaluation"] += time.perf_counter() - t0

    label = f"{estimator} ({integrator})"
    shown = None if progress is None else (lambda _stage, f: progress(label, f))
    windows = iter([data]) if data is not None else iter_bag(bag, window_s=window_s, truth=False,
                                                             allow_truncated=allow_truncated, progress=shown)  # fmt: skip
    stages["startup"] = time.perf_counter() - started
    while True:
        t0 = time.perf_counter()
        window = next(windows, None)
        if window is None:
            break
        stages["io"] += (time.perf_counter() - t0) if data is None else data.read_seconds
        n_samples += window.voltage.shape[1]
        truncated |= window.truncated
        problems += [window.problem] if window.problem else []
        if not len(window.sequence):
            take(stream._empty(), window)
            continue
        dea, t_rls = run_actuator_stage(window, actuator)
        stages["actuator"] += t_rls
        valid = (dea.health == 0).all(axis=1)
        if not warm and estimator != "kinematic":  # load the kernels outside the timed estimator stage
            t0 = time.perf_counter()
            PoseStream(p, cfg).feed(dea.stamp_ns[:50], dea.length[:50], dea.actuation_voltage[:50], valid[:50],
                                    final=True)  # fmt: skip
            stages["startup"] += time.perf_counter() - t0
            warm = True
        if progress is not None and data is not None:
            progress(label, 1.0)
        t0 = time.perf_counter()
        if estimator == "kinematic":
            piece = kinematic_inversion(p, dea.stamp_ns, dea.length, rate_hz)
            counts["singular"] = piece.singular_steps
        else:
            piece = stream.feed(dea.stamp_ns, dea.length, dea.actuation_voltage, valid)
        stages["estimator"] += time.perf_counter() - t0
        take(piece, window)
        if whole:
            dea_all = (dea, valid)
    if estimator != "kinematic":
        t0 = time.perf_counter()
        piece = stream.finish()
        stages["estimator"] += time.perf_counter() - t0
        take(piece, None)
    seconds = n_samples / 10_000.0
    if not counts["cameras"]:
        raise ValueError(f"{bag}: no camera/pose messages to evaluate against")
    err = errs.result()
    stability: dict[str, Any] = {"p_not_positive_definite_steps": counts["not_pd"]}
    if seconds >= 180.0 and t_end_ns is not None:  # long runs: does the error grow? first vs last minute
        stability.update(errs.minutes(t_end_ns))
    if consistency:  # mean NIS and NEES against their chi-square bounds (EKF2 or EKF3 on a simulator bag)
        from tplat_sensing.estimators.consistency import consistency as nis_nees

        if not len(data.truth_stamp) or dea_all is None:
            raise ValueError("consistency needs a bag with ground_truth/state")
        dea, valid = dea_all
        stability["consistency"] = nis_nees(p, cfg, dea.stamp_ns, dea.length, dea.actuation_voltage, valid,
                                            data.truth_stamp, data.truth["q"], data.truth["q_dot"])  # fmt: skip
    track = None
    if keep_track and pieces:
        track = _concat_tracks(pieces, stream)
        track.singular_steps = counts["singular"]
    wall = time.perf_counter() - started
    t_rls, t_est = stages["actuator"], stages["estimator"]
    resets = stream.resets
    res = {
        "estimator": estimator,
        **({"augment": list(cfg.augment)} if estimator in ("ekf2", "ekf3") and cfg.augment else {}),
        "integrator": integrator,
        "rate_hz": rate_hz,
        **err,
        "real_time_factor": wall / seconds,  # wall clock from ``started`` (the process start) to this result
        "wall_s": wall,
        "stages_s": stages,
        "compute_real_time_factor": (t_rls + t_est) / seconds,  # the estimators alone (thesis Fig. 5.10)
        "estimator_real_time_factor": t_est / seconds,
        "actuator_real_time_factor": t_rls / seconds,
        "io_real_time_factor": stages["io"] / seconds,
        "diverged": bool(resets),
        "resets": len(resets),
        "rejected_updates": counts["rejected"],
        "min_p_eigenvalue": stream.min_p_eig if estimator != "kinematic" else math.nan,
        "singular_steps": counts["singular"],
        **stability,
        "bag": str(bag),
        "calibration": calibration.source,
        "noise": noise_used,
        "data_seconds": seconds,
        "truncated": truncated,
        **({"problem": "; ".join(problems)} if truncated else {}),
    }
    return res, track

"""Offline replay of recorded bags through the estimators (same core code as the nodes).

``replay_lengths`` runs the actuator-level stage on a bag's amplifier blocks. The
node feeds one block at a time; offline, each run of consecutive blocks (no
sequence gap) goes to the RLS kernel in one call. The estimator is a per-sample
state machine, so the outputs are identical (test), and the per-block Python
overhead disappears. The bag's ground truth (simulator bags) gives the errors;
camera frames give the calibration targets (:func:`calibrate_lengths`).

Real-time factor = compute seconds / data seconds (the thesis' definition, Fig.
5.10). It counts the estimator work (RLS and length map). Reading and decoding
the bag is reported separately as ``io_real_time_factor``.
"""

from __future__ import annotations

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
from tplat_sensing.estimators.length_map import CalibratedLengthMap, PhysicsLengthMap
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
                   data: BagData | None = None) -> dict[str, Any]:  # fmt: skip
    """``tplat replay BAG --stage lengths``: run, evaluate, time."""
    params = params or load_params("genb")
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
        "real_time_factor": compute_s / data.duration,
        "io_real_time_factor": data.read_seconds / data.duration,
        "data_seconds": data.duration,
        "truncated": data.truncated,
        **({"problem": data.problem} if data.truncated else {}),
        "outputs": len(out),
        "lost_blocks": out.lost_blocks,
        "low_excitation_periods": int(np.count_nonzero(out.health & rls.HEALTH_LOW_EXCITATION)),
    }
    if not physics_map and isinstance(lmap, CalibratedLengthMap):
        phys = PhysicsLengthMap.from_params(params)
        res_phys = evaluate_lengths(
            data, DeaEstimates(**{**out.__dict__, "length": phys(out.capacitance, out.actuation_voltage)})
        )
        res["physics_map_length_rms_mm"] = res_phys.get("length_rms_mm")
    return res


def calibrate_lengths(bag: str | Path, *, params: TPlatformParams | None = None,
                      data: BagData | None = None) -> CalibratedLengthMap:  # fmt: skip
    """Fit the length map (5.10) of each DEA on a calibration bag (the ``sine`` scene).

    Targets: camera pivot distances minus 2 l_crj (nominal) at the frame capture times.
    Inputs: the RLS capacitance and actuation voltage, interpolated to those times.
    ``data``: the bag already loaded (``bag`` then only names it).
    """
    params = params or load_params("genb")
    data = data if data is not None else load_bag(bag)
    return fit_lengths(data, actuator_outputs(data, params), params, str(bag))


def replay_pose(bag: str | Path, *, estimator: str = "ekf2", integrator: str = "rk4", rate_hz: float = 1000.0,
                augment: tuple[str, ...] | str = (), consistency: bool = False,
                calib: str | Path | None = None, params: TPlatformParams | None = None,
                progress: Callable[[str, float], None] | None = None,
                data: BagData | None = None) -> tuple[dict[str, Any], Any]:  # fmt: skip
    """``tplat replay BAG --estimator ...``: actuator stage, then EKF2/EKF3 or a baseline, against the camera."""
    from tplat_sensing.estimators.pose import EkfConfig, PoseEstimator, kinematic_inversion, pose_errors

    nominal = params or load_params("genb")
    data = data if data is not None else load_bag(bag, progress=progress)  # data: the bag already loaded
    calibration = calibration_for_bag(calib, data.custom)  # without --calib: the reference of the bag's rig
    # the open-loop model always takes the identified dynamics; the EKF where calibration found them better
    p = calibration.apply_to(nominal, use_dynamics=True if estimator == "model" else None)
    if progress is not None:
        progress("actuator stage (RLS + length map)", 1.0)
    actuator = ActuatorEstimator(calibration.length_map_for(nominal))
    actuator.warm_up()
    dea, t_rls = run_actuator_stage(data, actuator)
    valid = (dea.health == 0).all(axis=1)
    if progress is not None:
        progress(f"{estimator} ({integrator})", 1.0)
    t0 = time.perf_counter()
    noise_used = None
    if estimator in ("ekf2", "ekf3"):
        cfg = EkfConfig(estimator=estimator, integrator=integrator, rate_hz=rate_hz, augment=augment)
        noise = calibration.noise_for(estimator, integrator, rate_hz, cfg.augment)
        cfg = calibration.config_with_noise(cfg)
        noise_used = "default" if noise is None else f"tuned {noise.label}"
        pe = PoseEstimator(p, cfg)
        pe.run(dea.stamp_ns[:50], dea.length[:50], dea.actuation_voltage[:50], valid[:50])  # load kernels
        t0 = time.perf_counter()
        track = pe.run(dea.stamp_ns, dea.length, dea.actuation_voltage, valid)
    elif estimator == "model":
        cfg = EkfConfig(estimator="ekf3", integrator="sdirk", rate_hz=rate_hz)
        track = PoseEstimator(p, cfg).run(dea.stamp_ns, dea.length, dea.actuation_voltage, valid, updates=False)
        integrator = "sdirk"
    elif estimator == "kinematic":
        track = kinematic_inversion(p, dea.stamp_ns, dea.length, rate_hz)
        integrator = "none"
    else:
        raise ValueError(f"estimator must be ekf2, ekf3, model or kinematic, got {estimator!r}")
    t_est = time.perf_counter() - t0
    if not len(data.camera_stamp):
        raise ValueError(f"{bag}: no camera/pose messages to evaluate against")
    err = pose_errors(track, data.camera_stamp, data.camera_q)
    stability: dict[str, Any] = {"p_not_positive_definite_steps": int(np.count_nonzero(track.flags & 4))}
    if data.duration >= 180.0:  # long runs: does the error grow? first vs last minute (after the first 0.5 s)
        t0, t1 = int(track.t_ns[0]), int(track.t_ns[-1])
        for name, lo, hi in (("first", t0, t0 + 60_000_000_000), ("last", t1 - 60_000_000_000, t1)):
            sel = (data.camera_stamp >= lo) & (data.camera_stamp <= hi)
            stability[f"rms_{name}_minute"] = pose_errors(track, data.camera_stamp[sel], data.camera_q[sel])["rms"]
    if consistency:  # mean NIS and NEES against their chi-square bounds (EKF2 on a simulator bag)
        from tplat_sensing.estimators.consistency import consistency as nis_nees

        if estimator != "ekf2" or not len(data.truth_stamp):
            raise ValueError("consistency needs --estimator ekf2 and a bag with ground_truth/state")
        stability["consistency"] = nis_nees(p, cfg, dea.stamp_ns, dea.length, dea.actuation_voltage, valid,
                                            data.truth_stamp, data.truth["q"], data.truth["q_dot"])  # fmt: skip
    res = {
        "estimator": estimator,
        **({"augment": list(cfg.augment)} if estimator in ("ekf2", "ekf3") and cfg.augment else {}),
        "integrator": integrator,
        "rate_hz": rate_hz,
        **err,
        "real_time_factor": (t_rls + t_est) / data.duration,
        "estimator_real_time_factor": t_est / data.duration,
        "actuator_real_time_factor": t_rls / data.duration,
        "diverged": track.diverged,
        "resets": len(track.resets),
        "rejected_updates": int(np.count_nonzero(track.flags & 1)),
        "min_p_eigenvalue": track.min_p_eig,
        "singular_steps": track.singular_steps,
        **stability,
        "bag": str(bag),
        "calibration": calibration.source,
        "noise": noise_used,
        "data_seconds": data.duration,
        "truncated": data.truncated,
        **({"problem": data.problem} if data.truncated else {}),
    }
    return res, track

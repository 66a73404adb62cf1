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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.bag.reader import BagReader
from tplat_sensing.estimators import capacitance_rls as rls
from tplat_sensing.estimators.actuator import ActuatorEstimator, DeaEstimates, concat
from tplat_sensing.estimators.length_map import (
    CalibratedLengthMap,
    PhysicsLengthMap,
    fit_length_map,
    length_map_from_calibration,
    load_calibration,
)
from tplat_sensing.params import TPlatformParams, load_params

F64 = NDArray[np.float64]


@dataclass
class BagData:
    """The parts of a rig bag the estimators and their evaluation use (all SI, stamps in ns)."""

    sequence: NDArray[np.int64]
    block_stamp: NDArray[np.int64]
    samples_per_block: int
    voltage: F64  # (2, N) all samples, in block order
    current: F64  # (2, N)
    status: NDArray[np.uint32]  # (n_blocks, 2)
    truth_stamp: NDArray[np.int64]
    truth: dict[str, F64]
    camera_stamp: NDArray[np.int64]
    camera_pivot: F64  # (m, 2)
    camera_q: F64  # (m, 3)
    custom: dict[str, Any]
    read_seconds: float

    @property
    def duration(self) -> float:
        n = self.voltage.shape[1]
        return n / 10_000.0 if n else 0.0


def _ns_prefix(reader: BagReader, ns: str | None) -> str:
    if ns is not None:
        return f"/{ns.strip('/')}/" if ns.strip("/") else "/"
    for m in reader.messages():
        if m.topic.endswith("/amplifier/samples"):
            return m.topic[: -len("amplifier/samples")]
        break
    for topic in reader.topics:
        if topic.endswith("/amplifier/samples"):
            return topic[: -len("amplifier/samples")]
    return "/tplat/"


def load_bag(path: str | Path, ns: str | None = None, progress: Callable[[str, float], None] | None = None) -> BagData:
    """Read the amplifier blocks, ground truth and camera frames of a bag.

    ``progress(stage, fraction)`` is called now and then while reading (a progress bar).
    """
    t0 = time.perf_counter()
    reader = BagReader(path)
    pre = _ns_prefix(reader, ns)
    seq, stamps, volts, currs, status = [], [], [], [], []
    truth: dict[str, list] = {k: [] for k in ("q", "q_dot", "dea_length", "capacitance", "actuation_voltage")}
    t_stamp, c_stamp, c_piv, c_q = [], [], [], []
    n_per = 0
    for i, m in enumerate(reader.messages()):
        if progress is not None and i % 5000 == 0:
            progress("reading the bag", reader.fraction_read)
        if m.topic == pre + "amplifier/samples":
            d = m.decode()
            n_per = int(d["samples_per_channel"])
            seq.append(int(d["sequence"]))
            stamps.append(d["header"]["stamp_ns"])
            volts.append(d["voltage"].reshape(2, n_per))
            currs.append(d["current"].reshape(2, n_per))
            status.append(d["status"])
        elif m.topic == pre + "ground_truth/state":
            d = m.decode()
            t_stamp.append(d["header"]["stamp_ns"])
            for k in truth:
                truth[k].append(d[k])
        elif m.topic == pre + "camera/dea_lengths":
            d = m.decode()
            c_stamp.append(d["header"]["stamp_ns"])
            c_piv.append(d["pivot_distance"])
        elif m.topic == pre + "camera/pose":
            d = m.decode()
            o = d["orientation"]
            c_q.append((d["position"][0], d["position"][1], 2 * np.arctan2(o[2], o[3])))
    if not seq:
        raise ValueError(f"{path}: no {pre}amplifier/samples messages")
    order = np.argsort(np.asarray(seq), kind="stable")
    cat = lambda a: np.concatenate([a[i] for i in order], axis=1).astype(np.float64)  # noqa: E731
    return BagData(
        sequence=np.asarray(seq)[order], block_stamp=np.asarray(stamps, dtype=np.int64)[order], samples_per_block=n_per,
        voltage=cat(volts), current=cat(currs), status=np.asarray(status, dtype=np.uint32)[order],
        truth_stamp=np.asarray(t_stamp, dtype=np.int64), truth={k: np.asarray(v, float) for k, v in truth.items()},
        camera_stamp=np.asarray(c_stamp, dtype=np.int64), camera_pivot=np.asarray(c_piv, float).reshape(-1, 2),
        camera_q=np.asarray(c_q, float).reshape(-1, 3), custom=reader.custom_data(), read_seconds=time.perf_counter() - t0,
    )  # fmt: skip


def run_actuator_stage(
    data: BagData, estimator: ActuatorEstimator, *, chunked: bool = True
) -> tuple[DeaEstimates, float]:
    """Feed all blocks; returns the estimates and the compute time [s]."""
    n = data.samples_per_block
    t0 = time.perf_counter()
    if not chunked:
        parts = [estimator.process(int(data.sequence[b]), int(data.block_stamp[b]), data.voltage[:, b * n:(b + 1) * n],
                                   data.current[:, b * n:(b + 1) * n], data.status[b]) for b in range(len(data.sequence))]  # fmt: skip
        return concat(parts), time.perf_counter() - t0
    # runs of consecutive sequence numbers, split also where the amplifier flagged saturation
    breaks = (
        np.flatnonzero(
            (np.diff(data.sequence) != 1) | (data.status[1:] & 16).any(axis=1) | (data.status[:-1] & 16).any(axis=1)
        )
        + 1
    )
    starts = np.r_[0, breaks]
    ends = np.r_[breaks, len(data.sequence)]
    parts = []
    for a, b in zip(starts, ends, strict=True):
        run = slice(a * n, b * n)
        parts.append(estimator.process(int(data.sequence[a]), int(data.block_stamp[a]), data.voltage[:, run],
                                       data.current[:, run], np.bitwise_or.reduce(data.status[a:b], axis=0)))  # fmt: skip
        estimator.next_sequence = int(data.sequence[b - 1]) + 1
    return concat(parts), time.perf_counter() - t0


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
                   cfg: rls.RlsConfig | None = None, physics_map: bool = False) -> dict[str, Any]:  # fmt: skip
    """``tplat replay BAG --stage lengths``: run, evaluate, time."""
    params = params or load_params("genb")
    calibration = None if physics_map else load_calibration(calib)
    lmap = length_map_from_calibration(calibration, params)
    data = load_bag(bag)
    est = ActuatorEstimator(lmap, cfg)
    # warm-up: compile/load the kernel outside the timed run
    ActuatorEstimator(lmap, cfg).process(0, 0, data.voltage[:, :20], data.current[:, :20])
    out, compute_s = run_actuator_stage(data, est)
    res = {
        "bag": str(bag),
        "stage": "lengths",
        "length_map": lmap.kind,
        "calibration": None if calibration is None else calibration.get("_source"),
        **evaluate_lengths(data, out),
        "real_time_factor": compute_s / data.duration,
        "io_real_time_factor": data.read_seconds / data.duration,
        "data_seconds": data.duration,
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


def calibrate_lengths(bag: str | Path, *, params: TPlatformParams | None = None, cfg: rls.RlsConfig | None = None,
                      skip_s: float = 0.2, data: BagData | None = None) -> CalibratedLengthMap:  # fmt: skip
    """Fit the length map (5.10) of each DEA on a calibration bag (the ``sine`` scene).

    Targets: camera pivot distances minus 2 l_crj (nominal) at the frame capture times.
    Inputs: the RLS capacitance and actuation voltage, interpolated to those times.
    ``data``: the bag already loaded (``bag`` then only names it).
    """
    params = params or load_params("genb")
    data = data if data is not None else load_bag(bag)
    if not len(data.camera_stamp):
        raise ValueError(f"{bag}: no camera/dea_lengths messages to calibrate against")
    est = ActuatorEstimator(PhysicsLengthMap.from_params(params), cfg)
    out, _ = run_actuator_stage(data, est)
    good = (out.health == 0).all(axis=1) & np.isfinite(out.capacitance).all(axis=1)
    good &= (out.stamp_ns - data.block_stamp[0]) / 1e9 > skip_s
    ts = out.stamp_ns[good]
    tc = data.camera_stamp
    inside = (tc >= ts[0]) & (tc <= ts[-1])
    tc = tc[inside]
    cap = np.column_stack([np.interp(tc, ts, out.capacitance[good, j]) for j in range(2)])
    volt = np.column_stack([np.interp(tc, ts, out.actuation_voltage[good, j]) for j in range(2)])
    target = data.camera_pivot[inside] - 2 * np.array([params.l_cr1, params.l_cr2])
    lmap = fit_length_map(cap, volt, target, (params.dea_c0(0), params.dea_c0(1)))
    lmap.info.update({"bag": str(bag), "camera_frames": int(inside.sum()),
                      "target": f"camera pivot distance - 2 l_cr (l_cr = {params.l_cr1 * 1e3:.4f} / {params.l_cr2 * 1e3:.4f} mm)"})  # fmt: skip
    return lmap


def params_with_calibration(params: TPlatformParams, calibration: dict[str, Any] | None, *,
                            use_dynamics: bool | None = None) -> TPlatformParams:  # fmt: skip
    """Nominal parameters with a calibration's identified values applied.

    ``kinematics``: the mounting offsets (sec. 4.3.3). ``dynamics``: l_cr1, l_cr2,
    d_alpha, tau_y identified from the pose trajectory (:mod:`tplat_sensing.tuning`),
    applied if ``use_dynamics``. ``use_dynamics=None`` follows the section's
    ``use_in_ekf`` flag (what the estimators use).
    """
    from tplat_sensing.estimators.length_map import CalibrationError

    if not calibration:
        return params
    sections = [("kinematics", "offsets_m", {"a_1", "a_2", "b_1", "b_2", "v_1", "v_2", "w_1", "w_2"})]
    if use_dynamics is None:
        use_dynamics = bool((calibration.get("dynamics") or {}).get("use_in_ekf", True))
    if use_dynamics:
        sections.append(("dynamics", "values_si", {"l_cr1", "l_cr2", "d_alpha", "tau_y"}))
    for section, key, known in sections:
        if section not in calibration:
            continue
        values = (calibration[section] or {}).get(key, {})
        bad = set(values) - known
        if bad:
            raise CalibrationError(f"{calibration.get('_source')}: {section}: unknown {', '.join(sorted(bad))}")
        params = params.replace(**{k: float(v) for k, v in values.items()})
    return params


def replay_pose(bag: str | Path, *, estimator: str = "ekf2", integrator: str = "rk4", rate_hz: float = 1000.0,
                calib: str | Path | None = None, params: TPlatformParams | None = None,
                progress: Callable[[str, float], None] | None = None,
                data: BagData | None = None) -> tuple[dict[str, Any], Any]:  # fmt: skip
    """``tplat replay BAG --estimator ...``: actuator stage, then EKF2/EKF3 or a baseline, against the camera."""
    from tplat_sensing.estimators.pose import EkfConfig, PoseEstimator, kinematic_inversion, pose_errors

    nominal = params or load_params("genb")
    calibration = load_calibration(calib)
    # the open-loop model always takes the identified dynamics; the EKF where calibration found them better
    p = params_with_calibration(nominal, calibration, use_dynamics=True if estimator == "model" else None)
    data = data if data is not None else load_bag(bag, progress=progress)  # data: the bag already loaded
    if progress is not None:
        progress("actuator stage (RLS + length map)", 1.0)
    lmap = length_map_from_calibration(calibration, nominal)
    ActuatorEstimator(lmap).process(0, 0, data.voltage[:, :20], data.current[:, :20])  # load kernels
    dea, t_rls = run_actuator_stage(data, ActuatorEstimator(lmap))
    valid = (dea.health == 0).all(axis=1)
    if progress is not None:
        progress(f"{estimator} ({integrator})", 1.0)
    t0 = time.perf_counter()
    noise_used = None
    if estimator in ("ekf2", "ekf3"):
        from tplat_sensing.tuning import config_with_noise, noise_for

        noise = noise_for(calibration, estimator, integrator, rate_hz)
        cfg = config_with_noise(EkfConfig(estimator=estimator, integrator=integrator, rate_hz=rate_hz), noise)
        noise_used = (
            "default" if noise is None else f"tuned {noise['estimator']}/{noise['integrator']}/{noise['rate_hz']:g} Hz"
        )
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
    res = {
        "estimator": estimator,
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
        "calibration": calibration.get("_source"),
        "noise": noise_used,
        "data_seconds": data.duration,
    }
    return res, track

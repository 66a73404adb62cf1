"""``tplat bench estimators``: run time against estimation error (thesis Fig. 5.10).

For EKF2 and EKF3, each integrator and update rates from 400 Hz to 25.6 kHz, the
chain runs on a reference bag: RLS and length map once, then the EKF. The study
records the mean |alpha| error against the camera and the real-time factor
(EKF compute seconds per data second, kernel only, best of ``repeats``).
Diverged configurations are reported as such, as the thesis omits them. As in
sec. 5.2.4, S_f/S_h are tuned per configuration (:func:`tplat_sensing.tuning.tune_noise`
on the first ``tune_seconds`` of the bag, starting from the committed calibration's
entry for the estimator); ``tune=False`` uses the calibration's entries as they are.
Writes a CSV, a JSON and a PNG with both panels.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path
from typing import Any

from tplat_sensing.calibration import NoiseEntry, calibration_for_bag, with_noise
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.pose import EkfConfig, PoseEstimator, pose_errors
from tplat_sensing.fileio import atomic_savefig, atomic_write_text
from tplat_sensing.params import load_params
from tplat_sensing.replay import load_bag, run_actuator_stage
from tplat_sensing.tuning import PoseProblem, evaluate_noise, tune_noise

FULL_RATES = (400.0, 800.0, 1600.0, 3200.0, 6400.0, 12800.0, 25600.0)
QUICK_RATES = (400.0, 1000.0, 3200.0)
INTEGRATORS = ("euler", "rk4", "rk45", "sdirk")


def bench_estimators(bag: str | Path, out_dir: str | Path, *, quick: bool = False, repeats: int = 2, tune: bool = True,
                     tune_seconds: float = 8.0, tune_evals: int | None = None) -> dict[str, Any]:  # fmt: skip
    """Run the study; returns the rows (also written to out_dir)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nominal = load_params("genb")
    data = load_bag(bag)
    cal = calibration_for_bag(None, data.custom)  # the reference calibration of the bag's rig
    params = cal.apply_to(nominal)
    if quick:  # the first 12 s: one well switch each way
        data = data.first_seconds(12.0)
    dea, _ = run_actuator_stage(data, ActuatorEstimator(cal.length_map_for(nominal)))
    valid = (dea.health == 0).all(axis=1)
    seconds = (dea.stamp_ns[-1] - dea.stamp_ns[0]) / 1e9
    problem = PoseProblem(params, dea.stamp_ns, dea.length, dea.actuation_voltage, valid, data.camera_stamp,
                          data.camera_q, seconds).window(tune_seconds)  # fmt: skip
    evals = tune_evals or (30 if quick else 60)
    rows = []
    for est in ("ekf2", "ekf3"):
        for integ in INTEGRATORS:
            for rate in QUICK_RATES if quick else FULL_RATES:
                # the calibration's entry for this estimator: the start of the tuning
                cfg = cal.config_with_noise(EkfConfig(estimator=est, integrator=integ, rate_hz=rate))
                t_tune = 0.0
                t0 = time.perf_counter()
                # a configuration that diverges on the tuning window from the calibrated noise is reported
                # as diverged, untuned (an explicit integrator beyond its stability limit; noise cannot fix it)
                if tune and not evaluate_noise(problem, cfg, max_resets=2)[0]["aborted"]:
                    cfg = with_noise(cfg, NoiseEntry.from_tuning(tune_noise(problem, cfg, max_evals=evals)))
                t_tune = time.perf_counter() - t0
                pe = PoseEstimator(params, cfg)
                pe.run(dea.stamp_ns[:30], dea.length[:30], dea.actuation_voltage[:30], valid[:30])  # compile / load
                best, track = math.inf, None
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    track = pe.run(dea.stamp_ns, dea.length, dea.actuation_voltage, valid, max_resets=3)
                    best = min(best, time.perf_counter() - t0)
                    if track.diverged:
                        break
                assert track is not None
                err = pose_errors(track, data.camera_stamp, data.camera_q)
                rows.append({"estimator": est, "integrator": integ, "rate_hz": rate,
                             "mean_abs_alpha_err_deg": err["mean_abs_alpha_err_deg"], "rms_alpha_deg": err["rms"]["alpha_deg"],
                             "real_time_factor": math.nan if track.aborted else best / seconds,
                             "diverged": track.diverged, "resets": len(track.resets),
                             "rms_q_x_mm": err["rms"]["q_x_mm"], "rms_q_y_mm": err["rms"]["q_y_mm"],
                             "s_f": " ".join(f"{v:.3g}" for v in cfg.s_f), "s_h": " ".join(f"{v:.3g}" for v in cfg.s_h),
                             "tune_seconds": t_tune})  # fmt: skip
                print(f"  {est} {integ:5s} {rate:7.0f} Hz: mean |alpha err| {err['mean_abs_alpha_err_deg']:7.3f} deg, "
                      f"RTF {math.nan if track.aborted else best / seconds:.5f}"
                      f"{'  DIVERGED (' + str(len(track.resets)) + ' resets)' if track.diverged else ''}",
                      flush=True)  # fmt: skip
    result = {
        "bag": str(bag),
        "quick": quick,
        "data_seconds": seconds,
        "noise": (
            f"tuned per configuration on the first {tune_seconds:g} s ({evals} filter runs each)"
            if tune
            else "the committed calibration's entries, untuned per configuration"
        ),
        "rows": rows,
    }
    atomic_write_text(out / "bench_estimators.json", json.dumps(result, indent=1))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out / "bench_estimators.csv", buf.getvalue())
    _plot(rows, out / "bench_estimators.png")
    return result


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, est in enumerate(("ekf2", "ekf3")):
        for integ, marker in zip(INTEGRATORS, "osd^", strict=True):
            sel = [r for r in rows if r["estimator"] == est and r["integrator"] == integ and not r["diverged"]]
            if not sel:
                continue
            rates = [r["rate_hz"] for r in sel]
            axes[0, col].semilogx(rates, [r["mean_abs_alpha_err_deg"] for r in sel], marker + "-", label=integ)
            axes[1, col].loglog(rates, [r["real_time_factor"] for r in sel], marker + "-", label=integ)
        axes[0, col].set_title(f"{est.upper()} (diverged configurations omitted)")
        axes[0, col].set_ylabel(r"mean $|\alpha|$ error [deg]")
        axes[1, col].set_ylabel("real-time factor")
        axes[1, col].set_xlabel("update rate [Hz]")
        for a in axes[:, col]:
            a.grid(alpha=0.3, which="both")
            a.legend(fontsize=8)
    fig.suptitle("Run time against estimation error (cf. thesis Fig. 5.10), S_f/S_h tuned per configuration")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)

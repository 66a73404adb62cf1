"""``tplat stress long-haul``: hours of a simulated scene through the streaming estimators, in bounded memory.

The long-haul check of the hardening issue: the rig simulator (:class:`tplat_sim.plant.RigSimulator`)
runs the scene in chunks, each chunk goes through the actuator stage
(:class:`~tplat_sensing.estimators.actuator.ActuatorEstimator`) and then, one DEA estimate
at a time, through the streaming EKF (:class:`~tplat_sensing.estimators.pose.StreamingEkf`):
the sensing node's path, without ROS and without a bag. Nothing is kept but per-window
statistics, so memory does not grow with the duration.

It must hold over the whole run: no divergence (no filter restart after the first start),
no step whose covariance is not symmetric positive definite (the kernel's own test, flag 4,
and :func:`tplat_sensing.stress.p_health` on the returned P), no non-finite output. Per
window it reports the estimation error against the ground truth, so drift shows.
"""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from tplat_sensing.calibration import Calibration
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf
from tplat_sensing.flags import EkfFlag
from tplat_sensing.params import load_params
from tplat_sensing.stress import p_health
from tplat_sim.plant import SIM_EPOCH_NS, RigSimulator
from tplat_sim.scene import Scene, scene_from_mapping

CHUNK_S = 1.0  # seconds of samples per actuator-stage call


def long_haul(scene: Scene, hours: float, calib: Calibration, cfg: EkfConfig, *, seed: int = 0, plant_seed: int = 1,
              window_s: float = 600.0, progress: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Run ``scene`` (its program repeated) for ``hours`` through the streaming estimators; returns the figures."""
    duration = hours * 3600.0
    run_scene = scene_from_mapping({**scene.raw, "duration": duration, "outputs": ["amplifier", "ground_truth"]})
    sim = RigSimulator(run_scene, seed=seed, plant_seed=plant_seed)
    nominal = load_params(run_scene.params)
    actuator = ActuatorEstimator(calib.length_map_for(nominal))
    ekf = StreamingEkf(calib.apply_to(nominal), calib.config_with_noise(cfg))
    chunk = int(round(CHUNK_S * sim.adc.sample_rate))
    period_ns = 1e9 / sim.adc.sample_rate
    windows: list[dict[str, Any]] = []
    win = _Window(0.0)
    totals = {"steps": 0, "rejected_stamps": 0, "non_pd_flagged": 0, "non_spd_returned": 0, "nonfinite_outputs": 0}
    min_eig = math.inf
    max_cond = 0.0
    t_wall = time.perf_counter()
    seq = 0
    while not sim.done:
        block = sim.step(chunk)
        est = actuator.process(seq, SIM_EPOCH_NS + int(round(block.k0 * period_ns)), block.voltage.astype(float),
                               block.current.astype(float), block.status)  # fmt: skip
        seq += 1
        truth_ns = SIM_EPOCH_NS + np.round(block.truth_t * 1e9).astype(np.int64)
        ok = (est.health == 0).all(axis=1)
        poses = np.full((len(est), 3), np.nan)
        Ps = []
        for k in range(len(est)):
            resets = ekf.resets
            out = ekf.step(int(est.stamp_ns[k]), est.length[k], est.actuation_voltage[k], bool(ok[k]))
            if out is None:
                totals["rejected_stamps"] += 1
                continue
            win.divergences += ekf.resets - resets  # a restart after the first start (divergence or stale gap)
            totals["steps"] += 1
            if ekf.last_flags & EkfFlag.NOT_PD:
                totals["non_pd_flagged"] += 1
            x, P = out
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
                totals["nonfinite_outputs"] += 1
                continue
            poses[k] = ekf.pose(x)
            Ps.append(P)
        if Ps:
            e, c, bad = p_health(np.asarray(Ps), ekf.cfg.active())
            totals["non_spd_returned"] += bad
            min_eig, max_cond = min(min_eig, e), max(max_cond, c)
        good = np.all(np.isfinite(poses), axis=1)
        if good.any() and len(truth_ns):
            tq = np.column_stack([np.interp(est.stamp_ns[good], truth_ns, block.truth["q"][:, j]) for j in range(3)])
            win.add(poses[good] - tq)
        t_end = (block.k0 + block.n) / sim.adc.sample_rate
        if t_end - win.t0 >= window_s - 1e-9 or sim.done:
            windows.append(win.summary(t_end))
            if progress is not None:
                w = windows[-1]
                progress(f"{t_end / 3600:6.2f} h: alpha RMS {w['alpha_rms_deg']:.3f} deg, q_x RMS {w['q_x_rms_mm']:.3f} mm, "
                         f"divergences {w['divergences']}, {time.perf_counter() - t_wall:.0f} s")  # fmt: skip
            win = _Window(t_end)
    wall = time.perf_counter() - t_wall
    divergences = sum(w["divergences"] for w in windows)
    return {
        "scene": scene.name, "hours": hours, "estimator": cfg.estimator, "integrator": cfg.integrator, "filter": cfg.label,
        "seed": seed, "plant_seed": plant_seed, "window_s": window_s, **totals,
        "divergences": divergences, "filter_resets": ekf.resets, "lost_blocks": actuator.lost_blocks,
        "min_eig_p_correlation": min_eig, "max_cond_p_correlation": max_cond,
        "windows": windows, "wall_s": wall, "real_time_factor": wall / duration,
        "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "ok": divergences == 0 and totals["non_pd_flagged"] == 0 and totals["non_spd_returned"] == 0
        and totals["nonfinite_outputs"] == 0,
    }  # fmt: skip


class _Window:
    """Error statistics of one report window (sums only: memory does not grow)."""

    def __init__(self, t0: float) -> None:
        self.t0 = t0
        self.n = 0
        self.sq = np.zeros(3)
        self.max_abs = np.zeros(3)
        self.divergences = 0

    def add(self, err: np.ndarray) -> None:
        self.n += len(err)
        self.sq += np.sum(err**2, axis=0)
        self.max_abs = np.maximum(self.max_abs, np.max(np.abs(err), axis=0))

    def summary(self, t_end: float) -> dict[str, Any]:
        rms = np.sqrt(self.sq / self.n) if self.n else np.full(3, math.nan)
        return {"t_start_s": self.t0, "t_end_s": t_end, "estimates": self.n, "divergences": self.divergences,
                "alpha_rms_deg": float(np.degrees(rms[2])), "q_x_rms_mm": float(rms[0] * 1e3),
                "max_abs_alpha_err_deg": float(np.degrees(self.max_abs[2])),
                "max_abs_q_x_err_mm": float(self.max_abs[0] * 1e3)}  # fmt: skip


def format_report(res: dict[str, Any]) -> str:
    """The per-window table and the verdict."""
    lines = [f"long haul: {res['scene']} for {res['hours']:g} h, {res['estimator']}/{res['integrator']}, "
             f"plant seed {res['plant_seed']}, seed {res['seed']}",
             f"{'window':>17s} {'alpha RMS':>10s} {'max':>7s} {'q_x RMS':>8s} {'max':>7s} {'diverged':>8s}"]  # fmt: skip
    for w in res["windows"]:
        lines.append(f"{w['t_start_s'] / 3600:7.2f}-{w['t_end_s'] / 3600:6.2f} h {w['alpha_rms_deg']:8.3f}° "
                     f"{w['max_abs_alpha_err_deg']:6.2f}° {w['q_x_rms_mm']:5.3f}mm {w['max_abs_q_x_err_mm']:5.2f}mm "
                     f"{w['divergences']:8d}")  # fmt: skip
    lines.append(f"{res['steps']} EKF steps, divergences {res['divergences']}, P not SPD: {res['non_pd_flagged']} flagged, "
                 f"{res['non_spd_returned']} returned; non-finite outputs {res['nonfinite_outputs']}; "
                 f"P correlation: min eig {res['min_eig_p_correlation']:.2e}, max cond {res['max_cond_p_correlation']:.2e}")  # fmt: skip
    lines.append(f"{res['wall_s']:.0f} s wall ({1 / res['real_time_factor']:.1f}x faster than real time), "
                 f"peak memory {res['max_rss_mib']:.0f} MiB: {'ok' if res['ok'] else 'FAILED'}")  # fmt: skip
    return "\n".join(lines)

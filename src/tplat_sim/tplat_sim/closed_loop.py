"""``tplat control sim``: the T-Platform in closed loop, offline: plant, self-sensing, controller.

Every millisecond (one injection period) the rig simulator (:class:`tplat_sim.plant.RigSimulator`,
live command path) advances 10 samples; the actuator stage and the streaming EKF (the
sensing node's classes) turn them into a pose; the :class:`~tplat_sensing.control.WellController`
turns the pose and the reference into the next voltage command. Deterministic, no ROS.

Controllers: ``sensorless`` closes the loop on the EKF pose; ``camera`` on the 120 fps camera
stub's frames, delivered after their 8 ms latency (alpha_dot by finite differences): the
sensor-based reference; ``openloop`` applies the feed-forward (and the switching voltage)
only, with the switch judged from the EKF pose.

Scenes (:data:`CONTROL_SCENES`, references relative to each robot's reachable range):
``track_steps`` (steps in the negative well, a switch, steps in the positive one, a switch
back), ``track_sine`` (a 0.2 Hz sine in the positive well), ``hold_under_push`` (a constant
angle, two pushes below the switching force, then one that flips the platform).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from tplat_sensing.calibration import Calibration
from tplat_sensing.control import Estimate, WellController
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf
from tplat_sensing.params import load_params
from tplat_sim.plant import SIM_EPOCH_NS, RigSimulator
from tplat_sim.scene import load_scene, scene_from_mapping

CONTROLLERS = ("sensorless", "camera", "openloop")
EXCLUDE_AFTER_S = 0.5  # tracking RMS leaves out this long after each reference step or switch


@dataclass(frozen=True)
class ControlScene:
    name: str
    duration: float
    # reference: list of (t_start, well side, fraction of the well's reachable alpha range, or None for a sine)
    segments: tuple[tuple[float, int, float], ...]
    pushes: tuple[dict[str, float], ...] = ()
    sine: tuple[float, float] | None = None  # (amplitude fraction, frequency) in the first segment's well


CONTROL_SCENES = {
    "track_steps": ControlScene(
        "track_steps",
        24.0,
        (
            (0.0, -1, 0.5),
            (3.0, -1, 0.2),
            (6.0, -1, 0.8),
            (9.0, 1, 0.5),
            (13.0, 1, 0.8),
            (16.0, 1, 0.2),
            (19.0, -1, 0.5),
        ),
    ),  # fmt: skip
    "track_sine": ControlScene("track_sine", 15.0, ((0.0, 1, 0.5),), sine=(0.35, 0.2)),
    "hold_under_push": ControlScene(
        "hold_under_push",
        16.0,
        ((0.0, 1, 0.5),),
        pushes=(
            {"start": 3.0, "duration": 1.0, "force_x": 0.03},
            {"start": 6.0, "duration": 1.0, "force_x": -0.03},
            {"start": 9.0, "duration": 1.5, "force_x": 0.2},
        ),
    ),  # fmt: skip
}
SUB_SWITCHING_PUSHES = 2  # in hold_under_push: the first two pushes must not flip it


class Reference:
    """alpha_ref(t) of a control scene on one robot's well map."""

    def __init__(self, scene: ControlScene, ctrl: WellController) -> None:
        self.scene = scene
        self.ranges = {s: w.reachable_alpha() for s, w in ctrl.map.wells.items()}
        self.fallback = next(iter(self.ranges))

    def _alpha(self, side: int, frac: float) -> float:
        lo, hi = self.ranges.get(side) or self.ranges[self.fallback]
        return lo + frac * (hi - lo)

    def __call__(self, t: float) -> float:
        seg = [s for s in self.scene.segments if s[0] <= t][-1]
        a = self._alpha(seg[1], seg[2])
        if self.scene.sine is not None:
            lo, hi = self.ranges.get(seg[1]) or self.ranges[self.fallback]
            a += self.scene.sine[0] * (hi - lo) * math.sin(2 * math.pi * self.scene.sine[1] * t)
        return a

    def step_times(self) -> list[float]:
        return [s[0] for s in self.scene.segments]


def _plant_scene(cs: ControlScene, fidelity: str | None) -> Any:
    raw = {**load_scene("steps").raw, "name": cs.name, "description": f"closed-loop scene {cs.name}",
           "duration": cs.duration, "program": {"dv": {"type": "constant", "value": 0.0}},
           "disturbances": [{"type": "push", **p} for p in cs.pushes],
           "outputs": ["amplifier", "camera", "ground_truth"]}  # fmt: skip
    if fidelity:
        raw["fidelity"] = fidelity
    return scene_from_mapping(raw, f"<{cs.name}>")


def control_sim(scene: str, *, controller: str = "sensorless", estimator: str = "ekf2", plant_seed: int = 1,
                seed: int = 0, fidelity: str | None = None, calib: str | None = None, gains: Any = None,
                progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:  # fmt: skip
    """Run one closed-loop scene; returns the metrics and the traces (t, ref, truth, estimate, voltages)."""
    if scene not in CONTROL_SCENES:
        raise ValueError(f"unknown control scene {scene!r} (available: {', '.join(CONTROL_SCENES)})")
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r} (available: {', '.join(CONTROLLERS)})")
    cs = CONTROL_SCENES[scene]
    sim = RigSimulator(_plant_scene(cs, fidelity), seed=seed, plant_seed=plant_seed)
    calibration = Calibration.load(calib)
    nominal = load_params("genb")
    params = calibration.apply_to(nominal)
    act = ActuatorEstimator(calibration.length_map_for(nominal))
    cfg = calibration.config_with_noise(
        EkfConfig(estimator=estimator, integrator="sdirk" if estimator == "ekf3" else "rk4")
    )
    ekf = StreamingEkf(params, cfg)
    # the statics need the identified dynamics (l_cr): with the nominal ones the calibrated model of the
    # reference robot has one 0-V well only (the EKF may do without them: its lengths carry the pose)
    ctrl = WellController(calibration.apply_to(nominal, use_dynamics=True), gains, feedback=controller != "openloop")
    ref = Reference(cs, ctrl)
    ia, ida = (1, 3) if estimator == "ekf2" else (2, 5)
    n_steps = int(round(cs.duration * 1000))
    period_ns = 1e9 / sim.adc.sample_rate
    tr: dict[str, list[float]] = {k: [] for k in ("t", "ref", "alpha", "alpha_est", "q_x", "q_x_est", "v1", "v2")}
    est: Estimate | None = None
    frames: deque[tuple[float, float, float]] = deque()  # (deliver time, capture time, alpha) of camera frames
    cam_prev: tuple[float, float] | None = None
    cam_est: Estimate | None = None
    v = (0.0, 0.0)
    x_est = None
    t_wall = time.perf_counter()
    for k in range(n_steps):
        block = sim.step(10, live=True)
        t_now = (block.k0 + block.n) / sim.adc.sample_rate
        out = act.process(k, SIM_EPOCH_NS + int(round(block.k0 * period_ns)), block.voltage.astype(float),
                          block.current.astype(float), block.status)  # fmt: skip
        for j in range(len(out)):
            resets = ekf.resets
            res = ekf.step(
                int(out.stamp_ns[j]), out.length[j], out.actuation_voltage[j], bool((out.health[j] == 0).all())
            )
            if res is None:
                continue
            x_est, P = res
            est = Estimate(t=(int(out.stamp_ns[j]) - SIM_EPOCH_NS) / 1e9, alpha=float(x_est[ia]),
                           alpha_dot=float(x_est[ida]), alpha_var=float(P[ia, ia]), nis=ekf.last_nis
                           if math.isfinite(ekf.last_nis) else 0.0, reset=ekf.resets > resets)  # fmt: skip
        for ti, q in zip(block.camera_t, block.camera.get("q", []), strict=False):
            frames.append((float(ti) + sim.cam.latency, float(ti), float(q[2])))
        while frames and frames[0][0] <= t_now + 1e-12:
            _d, tc, a = frames.popleft()
            rate = 0.0 if cam_prev is None else (a - cam_prev[1]) / max(tc - cam_prev[0], 1e-6)
            cam_prev = (tc, a)
            cam_est = Estimate(t=_d, alpha=a, alpha_dot=rate)
        use = cam_est if controller == "camera" else est
        r = ref(t_now)
        v = ctrl.update(t_now, use, r)
        sim.set_command(v, t_now)
        if len(block.truth_t):
            q_true = block.truth["q"][-1]
            tr["t"].append(t_now)
            tr["ref"].append(r)
            tr["alpha"].append(float(q_true[2]))
            tr["q_x"].append(float(q_true[0]))
            tr["alpha_est"].append(float("nan") if est is None else est.alpha)
            tr["q_x_est"].append(float("nan") if x_est is None else float(ekf.pose(x_est)[0]))
            tr["v1"].append(v[0])
            tr["v2"].append(v[1])
        if progress is not None and k % 5000 == 0 and k:
            progress(f"{scene}/{controller}: {t_now:.0f} / {cs.duration:.0f} s")
    traces = {k: np.asarray(val) for k, val in tr.items()}
    metrics = _metrics(cs, traces, ctrl, ref)
    metrics.update(controller=controller, estimator=estimator, scene=scene, plant_seed=plant_seed,
                   fidelity=sim.fidelity.level, wells=ctrl.map.describe(),
                   switch_impossible=ctrl.switch_impossible, wall_s=time.perf_counter() - t_wall,
                   real_time_factor=(time.perf_counter() - t_wall) / cs.duration)  # fmt: skip
    return metrics, traces


def _metrics(cs: ControlScene, tr: dict[str, np.ndarray], ctrl: WellController, ref: Reference) -> dict[str, Any]:
    t, a, r = tr["t"], tr["alpha"], tr["ref"]
    events = ctrl.state.events
    switch_done = [e["t"] for e in events if e["event"] == "switch_done"]
    excl = np.zeros(len(t), bool)
    for ts in [*ref.step_times()[1:], *switch_done]:
        excl |= (t >= ts) & (t < ts + EXCLUDE_AFTER_S)
    # while a switch is under way the angle is not regulated: leave it out too
    side_ref = np.sign(r)
    excl |= np.sign(a) != side_ref
    excl |= t < 1.0  # the filter and the first feed-forward settle
    keep = ~excl
    err = np.degrees(a - r)
    rms = float(np.sqrt(np.mean(err[keep] ** 2))) if keep.any() else math.nan
    # settling and overshoot per reference step within a well
    settle, over = [], []
    steps = ref.step_times()
    for i, ts in enumerate(steps[1:], start=1):
        te = steps[i + 1] if i + 1 < len(steps) else t[-1]
        sel = (t >= ts) & (t < te)
        if not sel.any() or np.sign(r[sel][0]) != np.sign(r[np.searchsorted(t, ts) - 1]):
            continue  # a switch, not a step
        e = np.abs(err[sel])
        r0, r1 = r[np.searchsorted(t, ts) - 1], r[sel][0]
        tol = max(0.5, 0.1 * abs(math.degrees(r1 - r0)))
        bad = np.flatnonzero(e > tol)
        settle.append(float(t[sel][bad[-1]] - ts) if len(bad) else 0.0)
        d = math.copysign(1.0, r1 - r0)
        over.append(float(max(0.0, np.max(d * np.degrees(a[sel] - r1)))))
    # the reference changing wells, and the start if the platform starts in the other well
    commanded = int(np.sum(np.diff(np.sign(r)) != 0)) + int(len(a) > 0 and np.sign(a[0]) != np.sign(r[0]))
    crossings = np.flatnonzero(np.diff(np.sign(a)) != 0)
    uncommanded = 0  # crossings of alpha = 0 that neither a commanded switch nor a push explains
    for c in crossings:
        tc = t[c]
        pushed = any(p["start"] <= tc <= p["start"] + p["duration"] + 0.5 for p in cs.pushes)
        if not pushed and not any(e["event"] == "switch_start" and e["t"] <= tc <= e["t"] + 5.0 for e in events):
            uncommanded += 1
    push = math.nan
    if cs.pushes:
        dev = []
        for p in cs.pushes[:SUB_SWITCHING_PUSHES]:
            sel = (t >= p["start"]) & (t < p["start"] + p["duration"] + 1.0)
            dev.append(float(np.max(np.abs(err[sel]))))
        push = max(dev)
        flip = cs.pushes[-1]
        back = np.flatnonzero((t > flip["start"] + flip["duration"]) & (np.sign(a) == np.sign(r)))
        recovered = float(t[back[0]] - (flip["start"] + flip["duration"])) if len(back) else None
    else:
        recovered = None
    est_err = tr["alpha_est"] - a
    # steady state: the last second of each reference segment (of the whole run after 1 s for a sine)
    steady = np.zeros(len(t), bool)
    if cs.sine is None:
        ends = [*steps[1:], cs.duration]
        for ts, te in zip(steps, ends, strict=True):
            steady |= (t >= te - 1.0) & (t < te) & (t >= ts)
    else:
        steady = t >= 1.0
    steady &= np.sign(a) == np.sign(r)
    steady_rms = float(np.sqrt(np.mean(err[steady] ** 2))) if steady.any() else math.nan
    return {
        "tracking_rms": {"alpha_deg": rms},
        "steady_rms_alpha_deg": steady_rms,
        "estimate_rms": {"alpha_deg": float(np.degrees(np.sqrt(np.nanmean(est_err**2)))),
                         "q_x_mm": float(np.sqrt(np.nanmean((tr["q_x_est"] - tr["q_x"]) ** 2)) * 1e3)},
        "settling_time_s": float(np.median(settle)) if settle else None,
        "overshoot_deg": float(max(over)) if over else None,
        "switches": {"commanded": commanded, "achieved": len(switch_done), "uncommanded": uncommanded},
        "peak_push_deviation_deg": push, "recovered_after_flip_s": recovered,
        "safe_stops": sum(e["event"] == "safe_stop" for e in events),
        "switch_aborts": sum(e["event"] == "switch_aborted" for e in events),
        "max_voltage_v": float(max(np.max(tr["v1"]), np.max(tr["v2"]))),
        "events": events,
    }  # fmt: skip


def plot_traces(tr: dict[str, np.ndarray], m: dict[str, Any], out: str) -> None:
    """Reference, truth and estimate of alpha, and the two DEA voltages, over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tplat_sim.fileio import atomic_savefig

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    a1.plot(tr["t"], np.degrees(tr["ref"]), "k--", lw=1, label="reference")
    a1.plot(tr["t"], np.degrees(tr["alpha"]), lw=1.2, label="truth")
    a1.plot(tr["t"], np.degrees(tr["alpha_est"]), lw=0.8, alpha=0.8, label="estimate")
    for e in m["events"]:
        if e["event"] == "safe_stop":
            a1.axvline(e["t"], color="r", lw=0.5)
    a1.set_ylabel("alpha [deg]")
    a1.legend(fontsize=8)
    a1.set_title(
        f"{m['scene']}: {m['controller']} ({m['estimator']}), alpha RMS {m['tracking_rms']['alpha_deg']:.2f} deg"
    )
    a2.plot(tr["t"], tr["v1"], lw=1, label="v_DE1")
    a2.plot(tr["t"], tr["v2"], lw=1, label="v_DE2")
    a2.set_ylabel("voltage [V]")
    a2.set_xlabel("t [s]")
    a2.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(fig, out, dpi=100)
    plt.close(fig)

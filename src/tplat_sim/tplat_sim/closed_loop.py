"""``tplat control sim``: the T-Platform in closed loop, offline: plant, self-sensing, controller.

Every millisecond (one injection period) the rig simulator (:class:`tplat_sim.plant.RigSimulator`,
live command path) advances 10 samples; the actuator stage and the streaming EKF (the
sensing node's classes) turn them into a pose; every 5 ms (``control.CONTROL_RATE_HZ``) the
controller loop (:class:`~tplat_sensing.control.ControlLoop`, as the controller node runs it)
turns the newest pose and the reference into the next voltage command. Deterministic, no ROS.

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
from typing import Any

import numpy as np

from tplat_sensing.bag import cdr
from tplat_sensing.bag.writer import QOS_RELIABLE, BagWriter
from tplat_sensing.calibration import Calibration, calibration_for_bag, reference_path
from tplat_sensing.control import (
    CONTROL_RATE_HZ,
    CONTROL_SCENES,
    SUB_SWITCHING_PUSHES,
    CameraRate,
    ControlLoop,
    ControlScene,
    Estimate,
    Reference,
    WellController,
    yaw_of,
)
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf, odometry_fields
from tplat_sensing.params import load_params
from tplat_sim.offline import run_info
from tplat_sim.outputs import TOPICS, OrderedQueue, block_messages, full_topic
from tplat_sim.plant import SIM_EPOCH_NS, RigSimulator
from tplat_sim.scene import control_plant_scene

CONTROLLERS = ("sensorless", "camera", "openloop")
EXCLUDE_AFTER_S = 0.5  # tracking RMS leaves out this long after each reference step or switch


class _LoopBag:
    """``tplat control sim --out BAG``: the plant's topics (1 ms amplifier blocks) plus what the live loop
    publishes: pose/odometry, voltage_command and controller/state, as the nodes would."""

    EXTRA = {"pose/odometry": ("nav_msgs/msg/Odometry", QOS_RELIABLE),
             "controller/state": ("tplat_msgs/msg/ControllerState", QOS_RELIABLE)}  # fmt: skip

    def __init__(self, out: str, sim: RigSimulator, overwrite: bool) -> None:
        self.sim, self.queue, self.seq = sim, OrderedQueue(), 0
        self.bag = BagWriter(out, overwrite=overwrite, atomic=True)
        self.ns = "tplat"
        for rel in ("amplifier/samples", "camera/pose", "camera/dea_lengths", "ground_truth/state", "voltage_command"):
            self.bag.add_topic(full_topic(self.ns, rel), TOPICS[rel][0], TOPICS[rel][1])
        for rel, (msgtype, qos) in self.EXTRA.items():
            self.bag.add_topic(full_topic(self.ns, rel), msgtype, qos)
        self.bag.set_custom_data("plant", sim.plant_record)
        self.bag.set_custom_data("run", run_info(sim, self.ns, 10))

    def block(self, block: Any) -> None:
        for rel, stamp, pub, data in block_messages(self.sim, block, self.seq):
            self.queue.push(full_topic(self.ns, rel), stamp, pub, data)
        self.seq += 1

    def message(self, rel: str, msgtype: str, stamp_ns: int, msg: dict[str, Any]) -> None:
        self.queue.push(full_topic(self.ns, rel), stamp_ns, stamp_ns, cdr.encode(msgtype, msg))

    def flush(self, now_ns: int) -> None:
        for m in self.queue.pop_until(now_ns):
            self.bag.write(m.topic, m.publish_ns, m.data, m.publish_ns)

    def close(self) -> None:
        for m in self.queue.drain():
            self.bag.write(m.topic, m.publish_ns, m.data, m.publish_ns)
        self.bag.close()


def control_sim(scene: str, *, controller: str = "sensorless", estimator: str = "ekf2", plant_seed: int = 1,
                seed: int = 0, fidelity: str | None = None, calib: str | None = None, gains: Any = None,
                bag_out: str | None = None, overwrite: bool = False, command_delay_s: float = 0.0,
                augment: tuple[str, ...] | str | None = None,
                progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:  # fmt: skip
    """Run one closed-loop scene; returns the metrics and the traces (t, ref, truth, estimate, voltages).

    ``bag_out``: also write the run as a bag (the plant's topics, pose/odometry, voltage_command,
    controller/state), staged and moved in when complete. ``command_delay_s``: apply each command this
    much later (the live chain's latency from sample to command; 0: at the end of the 1 ms block)."""
    if scene not in CONTROL_SCENES:
        raise ValueError(f"unknown control scene {scene!r} (available: {', '.join(CONTROL_SCENES)})")
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r} (available: {', '.join(CONTROLLERS)})")
    cs = CONTROL_SCENES[scene]
    sim = RigSimulator(control_plant_scene(scene, fidelity), seed=seed, plant_seed=plant_seed)
    calibration = Calibration.load(calib or reference_path(sim.fidelity.level))  # the reference of the rig simulated
    nominal = load_params("genb")
    params = calibration.apply_to(nominal)
    act = ActuatorEstimator(calibration.length_map_for(nominal))
    cfg = calibration.config_with_noise(
        EkfConfig(
            estimator=estimator,
            integrator="sdirk" if estimator == "ekf3" else "rk4",
            augment=calibration.states_for(estimator, augment),
        )  # None: the calibration's EKF2 states
    )
    ekf = StreamingEkf(params, cfg)
    # the controller's statics take the identified dynamics (the EKF may do without them: its lengths carry the pose)
    ctrl = WellController.for_calibration(calibration, nominal, gains, feedback=controller != "openloop")
    ref = Reference(cs, ctrl)
    ia, ida = (1, 3) if estimator == "ekf2" else (2, 5)
    n_steps = int(round(cs.duration * 1000))
    period_ns = 1e9 / sim.adc.sample_rate
    tr: dict[str, list[float]] = {k: [] for k in ("t", "ref", "alpha", "alpha_est", "q_x", "q_x_est", "v1", "v2")}
    est: Estimate | None = None
    frames: deque[tuple[float, float, float]] = deque()  # (deliver time, capture time, alpha) of camera frames
    camera = CameraRate()
    # the controller node's loop: one update per estimate it acts on (EKF poses, or camera frames as they
    # arrive), and the watchdog between them; its clock starts at that first estimate
    loop: ControlLoop | None = None
    t0 = 0.0
    v = (0.0, 0.0)
    x_est, pose = None, None  # the newest estimate and its published pose
    t_wall = time.perf_counter()
    rec = _LoopBag(bag_out, sim, overwrite) if bag_out else None
    pending: deque[tuple[float, tuple[float, float]]] = deque()  # commands in flight (command_delay_s)
    tick_every = max(1, int(round(1000.0 / CONTROL_RATE_HZ)))  # blocks (1 ms) per controller tick
    newest: tuple[Estimate, float] | None = None  # the newest estimate since the last tick, and its stamp [s]

    def command(t_loop: float, v: tuple[float, float]) -> None:  # into the bag, as the node publishes them
        if rec is not None and loop is not None:
            stamp = SIM_EPOCH_NS + int(round((t_loop + t0) * 1e9))
            rec.message("voltage_command", "tplat_msgs/msg/VoltageCommand", stamp,
                        {"header": {"stamp_ns": stamp, "frame_id": ""}, "voltage": v})  # fmt: skip
            rec.message("controller/state", "tplat_msgs/msg/ControllerState", stamp,
                        {"header": {"stamp_ns": stamp, "frame_id": ""}, **loop.state_fields()})  # fmt: skip

    def act_on(e: Estimate, t_update: float, t_origin: float) -> tuple[float, float]:
        nonlocal loop, t0
        if loop is None:  # as the node: its clock, and the reference program, start at the first estimate's stamp
            t0 = t_origin
            loop = ControlLoop(ctrl, ref)
        e.t -= t0
        v = loop.on_estimate(e, t_update - t0)
        command(t_update - t0, v)
        return v

    try:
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
                pose = ekf.pose(x_est)  # the published pose (position map included), as the live node's odometry
                if rec is not None:
                    stamp = int(out.stamp_ns[j])
                    rec.message("pose/odometry", "nav_msgs/msg/Odometry", stamp,
                                {"header": {"stamp_ns": stamp, "frame_id": "base_link"}, "child_frame_id": "top_plate",
                                 **odometry_fields(estimator, pose, x_est, P)})  # fmt: skip
                # alpha as the live controller reads it from pose/odometry (the yaw: the published alpha, with the
                # position map's dalpha); alpha_dot and the variance are the filter's (the odometry's twist, covariance)
                est = Estimate(t=(int(out.stamp_ns[j]) - SIM_EPOCH_NS) / 1e9, alpha=float(pose[2]),
                               alpha_dot=float(x_est[ida]), alpha_var=float(P[ia, ia]), nis=ekf.last_nis
                               if math.isfinite(ekf.last_nis) else 0.0, reset=ekf.resets > resets)  # fmt: skip
                if controller != "camera":
                    newest = (est, est.t)
            for ti, q in zip(block.camera_t, block.camera.get("q", []), strict=False):
                frames.append((float(ti) + sim.cam.latency, float(ti), float(q[2])))
            while frames and frames[0][0] <= t_now + 1e-12:
                t_deliver, t_capture, a = frames.popleft()
                cam_est = camera(t_capture, a, t_deliver)
                if controller == "camera":
                    newest = (cam_est, t_capture)
            if (k + 1) % tick_every == 0:  # the controller's tick: the newest estimate, else the watchdog
                if newest is not None:
                    e = Estimate(**vars(newest[0]))
                    v = act_on(e, e.t, newest[1])
                    newest = None
                elif loop is not None:
                    stale = loop.on_watchdog(t_now - t0)
                    if stale is not None:
                        v = stale
                        command(t_now - t0, v)
            if command_delay_s > 0:  # the live chain's sample-to-command latency (DDS hops, executors)
                pending.append((t_now + command_delay_s, v))
                while pending and pending[0][0] <= t_now + 1e-12:
                    sim.set_command(pending.popleft()[1], t_now)
            else:
                sim.set_command(v, t_now)
            if rec is not None:
                rec.block(block)
                rec.flush(SIM_EPOCH_NS + int(round(t_now * 1e9)))
            if len(block.truth_t):
                q_true = block.truth["q"][-1]
                tr["t"].append(t_now)
                tr["ref"].append(ref(max(t_now - t0, 0.0)) if loop is not None else ref(0.0))
                tr["alpha"].append(float(q_true[2]))
                tr["q_x"].append(float(q_true[0]))
                tr["alpha_est"].append(float("nan") if est is None else est.alpha)
                tr["q_x_est"].append(float("nan") if pose is None else float(pose[0]))
                tr["v1"].append(v[0])
                tr["v2"].append(v[1])
            if progress is not None and k % 5000 == 0 and k:
                progress(f"{scene}/{controller}: {t_now:.0f} / {cs.duration:.0f} s")
    except BaseException:  # a failed or interrupted run leaves no half bag (and an old one as it was)
        if rec is not None:
            rec.bag.abort()
        raise
    if rec is not None:
        rec.close()
    traces = {k: np.asarray(val) for k, val in tr.items()}
    for e in ctrl.state.events:  # the controller's clock starts at its first estimate: back to the sim's
        e["t"] += t0
    metrics = control_metrics(cs, traces, ctrl.state.events, t0)
    metrics.update(controller=controller, estimator=estimator, augment=list(cfg.augment), scene=scene, plant_seed=plant_seed,
                   fidelity=sim.fidelity.level, wells=ctrl.map.describe(),
                   switch_impossible=ctrl.switch_impossible, wall_s=time.perf_counter() - t_wall,
                   real_time_factor=(time.perf_counter() - t_wall) / cs.duration)  # fmt: skip
    return metrics, traces


def control_metrics(cs: ControlScene, tr: dict[str, np.ndarray], events: list[dict[str, Any]],
                    t0: float = 0.0) -> dict[str, Any]:  # fmt: skip
    """The issue's figures of one closed-loop run from its traces (t, ref, alpha, alpha_est, q_x, q_x_est,
    v1, v2 on the plant's clock) and the controller's events (switch_start/done/timeout, safe_stop) on
    the same clock. ``t0``: when the controller's clock (and its reference program) started."""
    t, a, r = tr["t"], tr["alpha"], tr["ref"]
    switch_done = [e["t"] for e in events if e["event"] == "switch_done"]
    excl = np.zeros(len(t), bool)
    steps = [seg[0] + t0 for seg in cs.segments]
    for ts in [*steps[1:], *switch_done]:
        excl |= (t >= ts) & (t < ts + EXCLUDE_AFTER_S)
    # while a switch is under way (start to achieved, or to its timeout) the angle is not regulated
    ends = sorted(e["t"] for e in events if e["event"] in ("switch_done", "switch_timeout"))
    for e in events:
        if e["event"] == "switch_start":
            te = next((x for x in ends if x >= e["t"]), t[-1] if len(t) else e["t"])
            excl |= (t >= e["t"]) & (t < te)
    side_ref = np.sign(r)
    excl |= np.sign(a) != side_ref
    excl |= t < 1.0  # the filter and the first feed-forward settle
    keep = ~excl
    err = np.degrees(a - r)
    rms = float(np.sqrt(np.mean(err[keep] ** 2))) if keep.any() else math.nan
    # settling and overshoot per reference step within a well
    settle, over = [], []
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

    from tplat_sensing.fileio import atomic_savefig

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


def _mode_event(prev: str, mode: str) -> str | None:
    """The controller event a change of its mode (tplat_msgs/ControllerState) stands for."""
    if mode == prev:
        return None
    if mode == "switch" and prev != "capture":
        return "switch_start"
    if mode == "regulate" and prev == "capture":
        return "switch_done"
    if mode == "pause" and prev in ("switch", "capture"):
        return "switch_timeout"
    return {"stopped": "safe_stop", "aborted": "switch_aborted"}.get(mode)


def live_control_metrics(
    bag: str, scene: str, calib: str | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The figures of :func:`control_sim` from a live closed-loop bag (``tplat run SCENE --controller ...
    --record``): truth from ground_truth/state, the reference program on the controller's clock (from its
    first controller/state), the events from its mode changes, the voltages the amplifier applied."""
    from tplat_sensing.bag.reader import BagReader, bag_info

    cs = CONTROL_SCENES[scene]
    reader = BagReader(bag)
    topics = bag_info(bag)["topics"]
    ns = next((t[: -len("/controller/state")] for t in topics if t.endswith("/controller/state")), None)
    if ns is None:
        raise ValueError(f"{bag}: no controller/state topic (was it recorded with --controller?)")
    epoch = int(next(reader.messages([f"{ns}/amplifier/samples"])).decode()["header"]["stamp_ns"])
    sec = lambda stamp: (int(stamp) - epoch) / 1e9  # noqa: E731
    truth = [m.decode() for m in reader.messages([f"{ns}/ground_truth/state"])]
    states = [m.decode() for m in reader.messages([f"{ns}/controller/state"])]
    odo = [m.decode() for m in reader.messages([f"{ns}/pose/odometry"])]
    if not (truth and states and odo):
        raise ValueError(f"{bag}: needs ground_truth/state, controller/state and pose/odometry")
    # the scene ends with the last plant sample; the controller's safe stop after it (no more poses) is not the run's
    end = int(truth[-1]["header"]["stamp_ns"])
    states = [st for st in states if int(st["header"]["stamp_ns"]) <= end]
    ctrl = WellController.for_calibration(calibration_for_bag(calib, reader.custom_data()), load_params("genb"))
    ref = Reference(cs, ctrl)
    t0 = sec(states[0]["header"]["stamp_ns"])
    events, prev = [], "waiting"
    for st in states:
        kind = _mode_event(prev, st["mode"])
        if kind is not None:
            events.append({"t": sec(st["header"]["stamp_ns"]), "event": kind})
        prev = st["mode"]
    t = np.array([sec(d["header"]["stamp_ns"]) for d in truth])
    t_odo = np.array([sec(d["header"]["stamp_ns"]) for d in odo])
    a_odo = np.array([yaw_of(d["orientation"]) for d in odo])
    x_odo = np.array([d["position"][0] for d in odo])
    tr = {"t": t, "ref": np.array([ref(max(x - t0, 0.0)) for x in t]),
          "alpha": np.array([d["q"][2] for d in truth]), "q_x": np.array([d["q"][0] for d in truth]),
          "alpha_est": np.interp(t, t_odo, a_odo, left=np.nan), "q_x_est": np.interp(t, t_odo, x_odo, left=np.nan),
          "v1": np.array([d["actuation_voltage"][0] for d in truth]),
          "v2": np.array([d["actuation_voltage"][1] for d in truth])}  # fmt: skip
    m = control_metrics(cs, tr, events, t0)
    m.update(scene=scene, source=str(bag), wells=ctrl.map.describe(), switch_impossible=ctrl.switch_impossible)
    return m, tr

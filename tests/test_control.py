"""Closed-loop control on the estimated pose (short forms of ``tplat control sim``).

The figures asserted are the method's: the plant is the ideal rig (``--fidelity ideal``, the estimators' own
model) with its reference calibration. On the realistic rig (the default) the same loop is measured by
``test_the_loop_on_the_default_rig_switches_and_stays_safe`` and in docs/design-notes.md sec. 13.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tplat_sensing.calibration import Calibration, reference_path
from tplat_sensing.control import NIS_TAU_S, SWITCH_MAX_S, V_MAX, Estimate, WellController, dv_to_voltages
from tplat_sensing.params import load_params

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def _controller() -> WellController:
    ideal = Calibration.load(reference_path("ideal"))
    return WellController(ideal.apply_to(load_params("genb"), use_dynamics=True))


def test_well_map_and_feed_forward_of_the_reference_robot():
    ctrl = _controller()
    assert ctrl.map.bistable and not ctrl.switch_impossible
    for side, well in ctrl.map.wells.items():
        lo, hi = well.reachable_alpha()
        assert lo < hi and np.sign(lo) == np.sign(hi) == side
        mid = 0.5 * (lo + hi)
        assert abs(well.alpha_at(well.feed_forward(mid)) - mid) < math.radians(0.05)  # the inverse inverts
    assert dv_to_voltages(1500.0) == (1500.0, 0.0) and dv_to_voltages(-4000.0) == (0.0, V_MAX)


def test_safe_stop_on_a_stale_nan_or_reset_pose_and_never_a_bad_command():
    """No pose, a NaN pose, a pose stuck 50 ms in the past, an estimator reset: ramp to 0 V, say why."""
    ref = 0.5 * sum(_controller().map.wells[1].reachable_alpha())
    faults = {
        "none": lambda t: None,
        "nan": lambda t: Estimate(t=t, alpha=math.nan, alpha_dot=0.0),
        "stale": lambda t: Estimate(t=0.4 - 0.05, alpha=ref, alpha_dot=0.0),
        "reset": lambda t: Estimate(t=t, alpha=ref, alpha_dot=0.0, reset=True),
    }
    for name, fault in faults.items():
        ctrl = _controller()
        for k in range(400):  # 0.2 s waiting (NIS_TAU_S), then regulation in the positive well
            v = ctrl.update(k * 1e-3, Estimate(t=k * 1e-3, alpha=ref, alpha_dot=0.0), ref)
        assert ctrl.state.mode == "regulate" and max(v) > 0, name
        volts = [ctrl.update(0.4 + k * 1e-3, fault(0.4 + k * 1e-3), ref) for k in range(1, 151)]
        assert ctrl.state.mode == "stopped" and ctrl.state.stop_reason, name
        assert all(0.0 <= x <= V_MAX and math.isfinite(x) for v in volts for x in v), name
        assert volts[-1] == (0.0, 0.0), name


def test_the_loop_starts_once_the_estimate_is_trusted_and_a_converging_start_is_no_safe_stop():
    """An estimator converging from its start state (mean NIS far above NIS_MAX for 50 ms, as on robot 36 of
    the control study) keeps the loop waiting at 0 V; it starts at the first trusted estimate after NIS_TAU_S."""
    ctrl = _controller()
    ref = 0.5 * sum(ctrl.map.wells[1].reachable_alpha())
    volts = []
    for k in range(600):
        t = k * 1e-3
        nis = 0.0 if k == 0 else (400.0 if t < 0.05 else 1.0)  # the first pose has no update (NIS 0 in the loop)
        volts.append(ctrl.update(t, Estimate(t=t, alpha=ref, alpha_dot=0.0, nis=nis), ref))
    ev = ctrl.state.events
    assert not any(e["event"] == "safe_stop" for e in ev)
    start = next(e["t"] for e in ev if e["event"] == "start")
    assert NIS_TAU_S <= start < NIS_TAU_S + 0.01  # by NIS_TAU_S the clipped mean NIS is below NIS_MAX again
    assert all(v == (0.0, 0.0) for v in volts[: int(start * 1e3)]) and max(volts[-1]) > 0
    assert ctrl.state.mode == "regulate"


def test_a_flips_burst_of_rejections_or_inflated_variance_is_no_safe_stop_but_a_lasting_one_is():
    """The NIS and the alpha variance of a flip (the gate rejects for tens of ms, the filter re-acquires with P
    inflated for a few updates) do not stop the loop (robots 7 and 18 of the control study, design notes sec. 13);
    an estimator whose updates stay rejected, or whose variance stays high (lost, robot 12), does."""
    big = math.radians(2.5) ** 2
    cases = {  # (NIS, alpha variance) after t = 0.5 s -> the reason it stops for, or None
        "flip NIS": (lambda t: 600.0 if t < 0.03 else (40.0 if t < 0.1 else 2.0), lambda t: 0.0, None),
        "flip variance": (lambda t: 2.0, lambda t: big if t < 0.005 else 0.0, None),
        "rejected": (lambda t: 300.0, lambda t: 0.0, "mean NIS"),
        "lost": (lambda t: 0.4, lambda t: big, "alpha variance"),
        "nan variance": (lambda t: 2.0, lambda t: math.nan, "not finite"),
    }
    for name, (nis_of, var_of, reason) in cases.items():
        ctrl = _controller()
        ref = 0.5 * sum(ctrl.map.wells[1].reachable_alpha())
        for k in range(500):  # started, regulating
            ctrl.update(k * 1e-3, Estimate(t=k * 1e-3, alpha=ref, alpha_dot=0.0, nis=1.0), ref)
        for k in range(1, 401):
            t = 0.5 + k * 1e-3
            ctrl.update(t, Estimate(t=t, alpha=ref, alpha_dot=0.0, nis=nis_of(t - 0.5),
                                    alpha_var=var_of(t - 0.5)), ref)  # fmt: skip
        ev = [e for e in ctrl.state.events if e["event"] == "safe_stop"]
        assert bool(ev) == (reason is not None), name
        if ev:
            assert ev[0]["t"] - 0.5 <= 0.1 and reason in ev[0]["reason"], (name, ev[0])


def _switch_events(alpha_of_t, duration: float) -> tuple[WellController, list[dict]]:
    """Drive the controller at its 200 Hz tick with alpha(t) from the positive well towards the negative one."""
    ctrl = _controller()
    ref = 0.5 * sum(ctrl.map.wells[-1].reachable_alpha())
    for k in range(int(round(duration / 5e-3))):
        t = k * 5e-3
        v = ctrl.update(t, Estimate(t=t, alpha=alpha_of_t(t), alpha_dot=0.0), ref)
        assert all(0.0 <= x <= V_MAX for x in v)
    return ctrl, ctrl.state.events


def test_a_slow_switch_goes_on_while_it_progresses_and_a_stuck_one_times_out():
    """A switch attempt lasts SWITCH_TIMEOUT_S at least, then until it stalls (SWITCH_STALL_S without
    SWITCH_PROGRESS_DEG towards the target well) or SWITCH_MAX_S; the 0-V pause would undo a slow creep."""
    a0 = math.radians(20.0)
    # creeping over the saddle-node in 6 s (a well that ends just inside 3 kV): no timeout, 3 kV all along
    ctrl, ev = _switch_events(lambda t: a0 * (1.0 - t / 6.0), 5.9)
    assert [e["event"] for e in ev] == ["start", "switch_start"] and ctrl.state.mode == "switch"
    assert max(ctrl.state.v) == V_MAX
    # stuck at 15 deg: times out at 3 s, pauses 1 s at 0 V, three attempts, then aborts
    ctrl, ev = _switch_events(lambda t: math.radians(15.0), 13.0)
    timeouts = [e for e in ev if e["event"] == "switch_timeout"]
    starts = [e for e in ev if e["event"] == "switch_start"]
    assert len(timeouts) == len(starts) == 3 and all(3.0 <= e["after_s"] <= 3.02 for e in timeouts)
    assert all(abs(s["t"] - e["t"] - 1.0) < 0.02 for e, s in zip(timeouts, starts[1:], strict=False))  # the pause
    assert ev[-1]["event"] == "switch_aborted" and ctrl.state.mode == "aborted"  # then it regulates where it is
    # progressing, but too slowly to ever arrive (0.3 deg/s): cut at SWITCH_MAX_S
    ctrl, ev = _switch_events(lambda t: a0 - math.radians(0.3) * t, 12.5)
    timeouts = [e for e in ev if e["event"] == "switch_timeout"]
    assert len(timeouts) == 1 and abs(timeouts[0]["after_s"] - SWITCH_MAX_S) < 0.01


def test_closed_loop_switch_and_hold_under_push():
    """hold_under_push, sensorless: sub-switching pushes held, the flipping push undone, no uncommanded switch."""
    proc = subprocess.run([*TPLAT, "control", "sim", "hold_under_push", "--json", "--fidelity", "ideal"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    m = json.loads(proc.stdout)
    assert m["switches"]["uncommanded"] == 0 and m["switches"]["achieved"] >= 1
    assert m["recovered_after_flip_s"] is not None and m["recovered_after_flip_s"] < 3.0
    assert m["peak_push_deviation_deg"] < 2.0 and 0 < m["max_voltage_v"] <= V_MAX


def test_control_loop_acts_per_estimate_and_its_watchdog_stops_a_silent_estimator():
    """The node's loop: one command per estimate; nothing from the watchdog while poses come; a ramp to 0 V
    (every command finite, in range) once they stop for more than 20 ms."""
    from tplat_sensing.control import STALE_S, ControlLoop

    ctrl = _controller()
    ref = 0.5 * sum(ctrl.map.wells[1].reachable_alpha())
    loop = ControlLoop(ctrl, lambda t: ref)
    for k in range(300):
        v = loop.on_estimate(Estimate(t=k * 1e-3, alpha=ref, alpha_dot=0.0))
        assert loop.on_watchdog(k * 1e-3 + 0.5e-3) is None
    assert loop.updates == 300 and max(v) > 0 and ctrl.state.mode == "regulate"
    assert loop.on_watchdog(0.299 + STALE_S * 0.9) is None  # not stale yet
    ramp = [loop.on_watchdog(0.299 + STALE_S + k * 5e-3) for k in range(1, 40)]
    assert all(r is not None for r in ramp) and ctrl.state.mode == "stopped"
    assert "stale" in ctrl.state.stop_reason
    assert all(0.0 <= x <= V_MAX for r in ramp for x in r) and ramp[-1] == (0.0, 0.0)
    fields = loop.state_fields()
    assert fields["mode"] == "stopped" and fields["well"] == 1 and fields["delta_v"] == 0.0


def test_commands_leave_the_node_finite_and_in_range():
    from tplat_sensing.control import safe_voltages

    assert safe_voltages((math.nan, 5000.0)) == (0.0, V_MAX)
    assert safe_voltages((-3.0, math.inf)) == (0.0, 0.0)
    assert safe_voltages((1200.5, 0.0)) == (1200.5, 0.0)


def test_controller_messages_round_trip_without_ros():
    from tplat_sensing.bag import cdr

    state = {"header": {"stamp_ns": 1_767_225_600_000_000_123, "frame_id": ""}, "mode": "capture", "well": -1,
             "target_well": 1, "alpha_reference": 0.36, "alpha_error": -1e-3, "delta_v": -2999.0, "saturated": True,
             "switch_impossible": False, "attempts": 2, "stop_reason": ""}  # fmt: skip
    back = cdr.decode("tplat_msgs/msg/ControllerState", cdr.encode("tplat_msgs/msg/ControllerState", state))
    assert back == state
    health = {"header": {"stamp_ns": 5, "frame_id": "base_link"}, "nis": 1.5, "resets": 2, "updates": 7}
    assert cdr.decode("tplat_msgs/msg/EstimatorHealth", cdr.encode("tplat_msgs/msg/EstimatorHealth", health)) == health


def test_track_steps_sensorless_meets_the_tracking_target(tmp_path):
    """The issue's target on the reference robot: steady alpha tracking RMS <= 0.3 deg (0.5 s after steps and
    switches left out), every commanded switch achieved, none uncommanded, no safe stop. The run's bag
    (--out) gives the same figures through the live-bag path (tplat demo --control)."""
    from tplat_sensing.bag.reader import bag_info
    from tplat_sim.closed_loop import live_control_metrics

    bag = tmp_path / "loop"
    proc = subprocess.run([*TPLAT, "control", "sim", "track_steps", "--json", "--out", str(bag), "--fidelity", "ideal"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    m = json.loads(proc.stdout)
    assert m["tracking_rms"]["alpha_deg"] <= 0.3, m
    assert m["switches"]["achieved"] == m["switches"]["commanded"] == 3 and m["switches"]["uncommanded"] == 0
    assert m["safe_stops"] == 0 and m["max_voltage_v"] <= V_MAX
    topics = bag_info(bag)["topics"]
    assert topics["/tplat/voltage_command"]["count"] == topics["/tplat/controller/state"]["count"] >= 4_500  # 200 Hz
    lm, _tr = live_control_metrics(str(bag), "track_steps")
    assert abs(lm["tracking_rms"]["alpha_deg"] - m["tracking_rms"]["alpha_deg"]) < 0.05 * m["tracking_rms"]["alpha_deg"]
    assert lm["switches"] == m["switches"] and lm["safe_stops"] == 0


def test_a_monostable_robot_is_reported_and_regulated_in_its_one_well():
    """Plant seed 4 of the ideal draw has one 0-V well: no switching is attempted (never 3 kV against the
    limits), a reference in the missing well is held at the present well's 0-V equilibrium."""
    from tplat_sensing.control import ControlLoop
    from tplat_sim.plant import RigSimulator
    from tplat_sim.scene import load_scene

    params = RigSimulator(load_scene("steps").with_duration(0.01).with_fidelity("ideal"), plant_seed=4).params
    ctrl = WellController(params)
    assert ctrl.switch_impossible and len(ctrl.map.wells) == 1
    ((side, well),) = ctrl.map.wells.items()
    lo, hi = well.usable()
    loop = ControlLoop(ctrl, lambda t: -side * math.radians(20.0))  # asks for the other well
    alpha = well.alpha_at(0.0)
    for k in range(2000):
        v = loop.on_estimate(Estimate(t=k * 1e-3, alpha=alpha, alpha_dot=0.0))
        assert lo - 1e-9 <= v[0] - v[1] <= hi + 1e-9
        assert ctrl.state.mode == "regulate"
    assert loop.state_fields()["switch_impossible"] is True
    assert abs(v[0] - v[1]) < 50.0  # held at the well's own 0-V equilibrium
    # in a well the map lacks (robot 83 of the control study, whose calibrated map is monostable, after the
    # flipping push): reported, and the way back is tried with the Delta v that empties that well
    ctrl = WellController(params)
    loop = ControlLoop(ctrl, lambda t: alpha)
    for k in range(600):
        v = loop.on_estimate(Estimate(t=k * 1e-3, alpha=-alpha, alpha_dot=0.0))
    events = [e["event"] for e in ctrl.state.events]
    assert events == ["start", "unmapped_well", "switch_start"] and ctrl.state.mode == "switch"
    assert np.sign(v[0] - v[1]) == -side and max(v) == V_MAX


def test_control_study_accepts_only_bistable_switchable_robots_and_summarises():
    """The study's acceptance on the drawn robots' own statics, and its summary over rows (the full study is
    `tplat control study`, about 2 min per robot)."""
    from tplat_sim.analysis.control_study import CONTROLLERS, SCENES, accepted, summarise

    assert accepted(1, "ideal") == (True, "")  # the reference robot
    assert accepted(4, "ideal") == (False, "monostable")
    assert accepted(2, "ideal")[0] is False and "does not vanish" in accepted(2, "ideal")[1]
    assert accepted(4) == (True, "")  # the realistic rig's assembly brought the same draw to both wells

    def row(ps, rms):
        r = {"plant_seed": ps, "calibrated": True}
        for s in SCENES:
            for c in CONTROLLERS:
                track = {"sensorless": rms, "camera": 0.25, "openloop": 4 * rms}[c]
                r[f"{s}/{c}"] = {"tracking_rms": {"alpha_deg": track},
                                 "switches": {"commanded": 3, "achieved": 3 if ps != 9 else 2, "uncommanded": 0},
                                 "peak_push_deviation_deg": rms if c == "sensorless" else 2 * rms,
                                 "recovered_after_flip_s": 0.8 if ps != 8 else None, "safe_stops": 0,
                                 "max_voltage_v": 3000.0}  # fmt: skip
        r["wells"] = {
            "1": {"reachable_alpha_deg": [14.0, 14.0 + 10 * rms]},
            "-1": {"reachable_alpha_deg": [-20.0, -10.0]},
        }
        return r

    sm = summarise([row(5, 0.2), row(8, 0.4), row(9, 0.3), {"plant_seed": 3, "calibrated": False, "refused": "x"}])
    assert sm["robots"] == 4 and sm["calibrated"] == 3
    assert sm["track_steps_rms_deg"]["median"] == 0.3 and sm["track_steps_rms_deg"]["worst"] == 0.4
    assert sm["push_ratio_to_openloop"]["worst"] == 0.5
    assert sm["switches_missed"] == 3 and sm["uncommanded_switches"] == 0
    # robot 8 never came back after the flip: named, not dropped from the recovery figures unseen
    assert sm["not_back_after_flip"] == [8] and sm["recovered_after_flip_s"]["worst"] == 0.8
    # the sine's well (positive): how much of it the controller reports reachable, the narrowest named
    assert sm["track_sine_well_reachable_deg"]["median"] == pytest.approx(3.0)
    assert sm["track_sine_well_reachable_deg"]["narrowest"] == pytest.approx(2.0)
    # issue 11's targets, robot by robot: 8 tracks at 0.4 deg (1.6x its camera loop's 0.25) and is not back
    # after the flip; 9 misses a switch; 5 meets every target
    assert sm["track_steps_ratio_to_camera"]["worst"] == pytest.approx(1.6)
    assert sm["track_steps_ratio_to_openloop"]["median"] == pytest.approx(0.25)
    assert sm["failing"] == {"track_steps_rms_le_0.3_deg": [8], "track_steps_le_1.5x_camera": [8],
                             "track_steps_le_third_of_openloop": [], "switches_all_achieved_none_uncommanded": [9],
                             "track_sine_rms_le_0.3_deg": [8], "push_peak_le_half_of_openloop": [],
                             "back_in_well_within_3_s": [8], "no_safe_stop": []}  # fmt: skip
    assert sm["meet_every_target"] == [5] and sm["not_measured"] == {}
    # a row of a study without the camera loop: that target is not measured, and the robot is not called good
    old = row(5, 0.2)
    for s in SCENES:
        del old[f"{s}/camera"]
    sm = summarise([old])
    assert sm["not_measured"] == {"track_steps_le_1.5x_camera": [5]} and sm["meet_every_target"] == []
    assert sm["track_steps_camera_rms_deg"]["median"] is None


def test_run_with_a_controller_refuses_what_cannot_work_before_starting_anything():
    """And ``control sim`` its EKF2 states and backbone."""
    cases = {("run", "sine", "--controller", "sensorless"): "needs a finite --alpha-ref",
             ("run", "sine", "--controller", "sensorless", "--alpha-ref", "nan"): "needs a finite --alpha-ref",
             ("run", "track_sine", "--controller", "sensorless", "--alpha-ref", "3"): "its own reference program",
             ("run", "sine", "--controller", "camera", "--no-sensing", "--alpha-ref", "20"): "needs the sensing node",
             ("run", "sine", "--alpha-ref", "20"): "--alpha-ref needs --controller",
             ("control", "sim", "track_steps", "--augment", "spring"): "a subset of force, moment, bias",
             ("control", "sim", "track_steps", "--backbone", "wood"): "invalid choice",
             ("control", "study", "--augment", "spring"): "a subset of force, moment, bias"}  # fmt: skip
    for args, why in cases.items():
        proc = subprocess.run([*TPLAT, *args], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and why in proc.stderr and "Traceback" not in proc.stderr, (args, proc.stderr)


def test_the_loop_on_the_default_rig_switches_and_stays_safe():
    """track_steps on the realistic rig (hysteresis, parasitics, tolerances) with its reference calibration:
    every commanded switch achieved, none uncommanded, no safe stop, commands within 0..3 kV. Its tracking
    (docs/design-notes.md sec. 13, realistic rig) is the rig's level, well above the 0.3 deg that the ideal
    rig reaches: bounded here, not a target."""
    proc = subprocess.run([*TPLAT, "control", "sim", "track_steps", "--json"], capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    m = json.loads(proc.stdout)
    assert m["fidelity"] == "realistic"
    assert m["switches"]["achieved"] == m["switches"]["commanded"] == 3 and m["switches"]["uncommanded"] == 0
    assert m["safe_stops"] == 0 and 0 < m["max_voltage_v"] <= V_MAX
    assert m["tracking_rms"]["alpha_deg"] < 1.5 and m["estimate_rms"]["alpha_deg"] <= 0.63, m


def _synthetic_sine(fold_v: float = 2000.0, delay_s: float = 1.2):
    """Camera frames of a 0.1 Hz, 3 kV sine on a bistable platform with known statics: alpha = +-(0.35 -
    2e-5 (Delta v / V) ... ) per well; it leaves a well ``delay_s`` after Delta v passed +-fold_v."""
    t = np.arange(0.0, 30.0, 1 / 120)
    dv = 3000.0 * np.sin(2 * np.pi * 0.1 * t)
    statics = {1: lambda v: 0.35 - 4e-5 * v - 3e-9 * v**2, -1: lambda v: -0.25 - 4e-5 * v + 3e-9 * v**2}
    side, since, sides = 1, None, []
    for v in dv:
        beyond = v > fold_v if side > 0 else v < -fold_v
        since = (since if since is not None else 0.0) + 1 / 120 if beyond else None
        if since is not None and since >= delay_s:
            side, since = -side, None
        sides.append(side)
    sides = np.asarray(sides)
    alpha = np.where(sides > 0, statics[1](dv), statics[-1](dv))
    return t, dv, alpha, statics


def test_measured_statics_recover_a_known_map_and_stop_before_the_platform_left():
    from tplat_sensing.well_statics import STATICS_LEAVE_S, fit_well_statics

    t, dv, alpha, statics = _synthetic_sine()
    st = fit_well_statics(t, dv, alpha)
    assert set(st.wells) == {1, -1}
    for side, (g, a) in st.wells.items():
        g, a = np.asarray(g), np.asarray(a)
        assert np.max(np.abs(a - statics[side](g))) < math.radians(0.05)  # the medians of exact data, smoothed
        assert np.all(np.diff(a) < 0)  # alpha falls with Delta v in both wells
        # it left from beyond the fold after 1.2 s: the map ends where it was STATICS_LEAVE_S before that
        leave_end = g[-1] if side > 0 else -g[0]
        assert 2000.0 - 400.0 < leave_end < 2000.0 + 300.0, (side, leave_end)
        assert st.info["wells"][str(side)]["left_from_v"] and STATICS_LEAVE_S == 1.0
        # where it was 1 s before it left: the most cautious angle over the stays, the furthest Delta v
        angle, v_far = st.leave[side]
        assert side * v_far == pytest.approx(max(side * v for v in st.info["wells"][str(side)]["left_from_v"]))
        assert angle == pytest.approx(statics[side](v_far), abs=math.radians(0.3))
    # a well whose alpha rises with Delta v (not this platform's physics) is left to the model; so is one not seen
    flipped = fit_well_statics(t, dv, np.where(alpha > 0, 0.7 - alpha, alpha))
    assert set(flipped.wells) == {-1} and "does not fall" in flipped.info["wells"]["1"]["left_out"]
    # the RLS's Delta v estimate scatters beyond 3 kV at the peaks: the measurement stays inside the range
    # (ideal study, robot 81: a leave Delta v of 3000.27 V made calibrate all refuse the robot)
    t2, dv2, alpha2, _ = _synthetic_sine(fold_v=2400.0, delay_s=2.03)  # leaves 1 s after the 3 kV peak
    noisy = fit_well_statics(t2, dv2 * 1.001, alpha2)
    assert max(abs(v) for _a, v in noisy.leave.values()) == pytest.approx(V_MAX)
    assert all(abs(v) <= V_MAX for g, _a in noisy.wells.values() for v in g)
    assert all(abs(v) <= V_MAX for _a, v in noisy.leave.values())
    one = fit_well_statics(t[:200], dv[:200], alpha[:200])
    assert -1 not in one.wells and "left_out" in one.info["wells"]["-1"]
    # wells that empty before Delta v is back at 0 V (control study robot 16, realistic: the positive one left from
    # -200 V): left to the model, and the reason says so (it used to read "measured over 2800 V only")
    t3, dv3, alpha3, _ = _synthetic_sine(fold_v=-400.0)
    early = fit_well_statics(t3, dv3, alpha3)
    assert not early.wells
    assert all("without 0 V" in early.info["wells"][w]["left_out"] for w in ("1", "-1"))


def test_the_well_map_takes_measured_statics_only_inside_the_model_usable_range():
    from tplat_sensing.control import WellMap
    from tplat_sensing.well_statics import WellStatics

    ideal = Calibration.load(reference_path("ideal"))
    params = ideal.apply_to(load_params("genb"), use_dynamics=True)
    model = WellMap(params)
    grid = tuple(float(v) for v in np.arange(-3000.0, 3001.0, 100.0))
    wide = {
        1: (grid, tuple(0.4 - 1e-5 * v for v in grid)),
        -1: (grid[10:16], tuple(-0.2 - 1e-5 * v for v in grid[10:16])),
    }
    both = WellMap(params, statics=WellStatics(wide))
    w, m = both.wells[1], model.wells[1]
    assert w.source == "camera" and w.dv_range == m.dv_range  # the model still says where the well ends
    assert w.usable() == (max(m.usable()[0], -3000.0), min(m.usable()[1], 3000.0))
    assert w.alpha_at(0.0) == pytest.approx(0.4) and w.feed_forward(0.4 - 1e-5 * 500) == pytest.approx(500.0)
    assert both.wells[-1].source == "model"  # 500 V measured, not around 0 V: the model keeps the well
    assert both.wells[-1].dv_range == model.wells[-1].dv_range
    assert json.loads(json.dumps(both.describe()))["1"]["statics"] == "camera"


def test_the_angle_guard_ends_the_reachable_angles_and_lets_regulation_past_the_usable_range_up_to_it():
    from tplat_sensing.control import GUARD_MARGIN_DEG, WellMap
    from tplat_sensing.well_statics import WellStatics

    ideal = Calibration.load(reference_path("ideal"))
    params = ideal.apply_to(load_params("genb"), use_dynamics=True)
    model = WellMap(params)
    grid = tuple(float(v) for v in np.arange(-2000.0, 2001.0, 100.0))
    leave_angle = math.radians(21.0)
    st = WellStatics({1: (grid, tuple(0.4 - 2e-5 * v for v in grid))}, {}, {1: (leave_angle, 2900.0)})
    ctrl = WellController(params, statics=st)
    well = ctrl.map.wells[1]
    lo, hi = well.usable()
    assert hi == min(model.wells[1].usable()[1], 2000.0) and well.guard is not None
    guard = leave_angle + math.radians(GUARD_MARGIN_DEG)
    # the map goes on to 0.4 - 2e-5 * 2000 rad = 20.6 deg, beyond the guard: the reachable angles end at the guard
    assert 0.4 - 2e-5 * hi < guard
    assert well.reachable_alpha() == pytest.approx((guard, 0.4 - 2e-5 * lo))
    assert ctrl._reference_in(well, math.radians(15.0)) == pytest.approx(guard)  # the reference is held there
    assert ctrl._limits(well, guard + math.radians(5.0)) == (lo, 2900.0)  # inside: up to where it left from
    assert ctrl._limits(well, guard) == (lo, 2900.0)  # at the guard still all of it
    assert ctrl._limits(well, leave_angle) == (lo, hi) == ctrl._limits(well, leave_angle - math.radians(3.0))
    half = ctrl._limits(well, guard - math.radians(GUARD_MARGIN_DEG / 2))[1]
    assert half == pytest.approx(0.5 * (hi + 2900.0))  # continuous in between
    assert ctrl.map.wells[-1].guard is None and ctrl.map.wells[-1].source == "model"
    # in the loop: a reference beyond the guard is held at the guard; the platform far inside it: the command goes
    # past the usable range; once alpha is past the leave angle it is back inside it (no wind-up beyond)
    t, v = 0.0, []
    for alpha in [guard + math.radians(4.0)] * 400 + [leave_angle - math.radians(0.2)] * 400:
        t += 0.005
        ctrl.update(t, Estimate(t=t, alpha=alpha, alpha_dot=0.0), math.radians(15.0))
        v.append(ctrl.state.dv)
    assert max(v[:400]) > hi + 100.0 and max(v[-200:]) <= hi + 1e-9


def test_a_well_only_the_measurement_has_enters_the_map_with_its_measured_range_and_guard():
    """A calibrated model monostable at 0 V on a bistable robot (robots 7, 11 and 16 of the realistic study):
    the well its calibration bag measured enters the map (source ``camera_only``), with the measured range
    as its usable one and the angle guard; switching into it is no longer impossible."""
    from tplat_sensing.control import GUARD_MARGIN_DEG
    from tplat_sensing.well_statics import WellStatics
    from tplat_sim.plant import RigSimulator
    from tplat_sim.scene import load_scene

    params = RigSimulator(load_scene("steps").with_duration(0.01).with_fidelity("ideal"), plant_seed=4).params
    assert WellController(params).switch_impossible  # the model alone: one well (-1)
    grid = tuple(float(v) for v in np.arange(-2900.0, 401.0, 100.0))
    alpha = tuple(math.radians(15.0) - math.radians(1.1e-3) * v for v in grid)  # 18.2 deg at -2.9 kV, 14.6 at 400 V
    leave = (math.radians(15.06), 1875.0)  # robot 7's most cautious leave angle and furthest leave Delta v
    ctrl = WellController(params, statics=WellStatics({1: (grid, alpha)}, {}, {1: leave}))
    assert not ctrl.switch_impossible and ctrl.map.bistable
    well = ctrl.map.wells[1]
    assert well.source == "camera_only" and well.usable() == (-2900.0, 400.0)
    guard = leave[0] + math.radians(GUARD_MARGIN_DEG)
    assert well.reachable_alpha() == pytest.approx((guard, alpha[0]))  # 15.56 .. 18.19 deg
    assert ctrl._leave_sign(1) == 1.0 and ctrl._leave_sign(-1) == -1.0  # Delta v > 0 empties the positive well
    assert ctrl._limits(well, guard + math.radians(1.0)) == (-2900.0, 1875.0)
    assert json.loads(json.dumps(ctrl.map.describe()))["1"]["statics"] == "camera_only"
    # in the loop: in the model's well, a reference in the measured one is a switch (Delta v < 0 empties the
    # negative well); once there, it regulates on the measured map within its limits
    ref = math.radians(17.0)
    t, a_neg = 0.0, ctrl.map.wells[-1].alpha_at(0.0)
    for _ in range(100):
        t += 0.005
        ctrl.update(t, Estimate(t=t, alpha=a_neg, alpha_dot=0.0), ref)
    assert ctrl.state.mode == "switch" and ctrl.state.dv == -3000.0
    for _ in range(200):
        t += 0.005
        ctrl.update(t, Estimate(t=t, alpha=ref, alpha_dot=0.0), ref)
    assert ctrl.state.mode == "regulate" and ctrl.state.well == 1
    assert ctrl.state.dv == pytest.approx(well.feed_forward(ref), abs=1.0)  # no error: the feed-forward
    assert [e["event"] for e in ctrl.state.events][-1] == "switch_done"

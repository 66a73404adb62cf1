"""``tplat control study``: the closed loop on drawn robots, each calibrated on its own bag (issue 11).

For each plant seed from ``first_seed`` upwards (the ideal rig's default draw: Yeoh +-5 %, mounting
offsets +-0.2 mm, damping +-10 %), the robot is *accepted* when its true model is bistable at 0 V
and each well can be left within +-3 kV (the well map of :class:`tplat_sensing.control.WellMap`
on the drawn parameters). Each accepted robot:

1. simulates the calibration scene ``sine`` (30 s) and runs ``calibrate all`` on it (EKF2 rk4 1 kHz
   only), as a user would; a refused calibration is reported, and the robot is not controlled;
2. runs ``track_steps``, ``track_sine`` and ``hold_under_push`` in closed loop with the sensorless,
   the camera and the open-loop controller on its own calibration.

The summary gives each figure's median / p90 / worst and, under ``failing``, the robots that miss each of
issue 11's targets (:data:`TARGETS`).

Every task is deterministic given its seeds. Robots run in a process pool (``workers``).
"""

from __future__ import annotations

import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sim.rig_config import DEFAULT_FIDELITY

SCENES = ("track_steps", "track_sine", "hold_under_push")
CONTROLLERS = ("sensorless", "camera", "openloop")

#: Issue 11's targets per robot, in the order of the issue (the summary's ``failing`` names the robots that miss each)
TARGETS = (
    "track_steps_rms_le_0.3_deg",
    "track_steps_le_1.5x_camera",
    "track_steps_le_third_of_openloop",
    "switches_all_achieved_none_uncommanded",
    "track_sine_rms_le_0.3_deg",
    "push_peak_le_half_of_openloop",
    "back_in_well_within_3_s",
    "no_safe_stop",
)


def accepted(plant_seed: int, fidelity: Any = DEFAULT_FIDELITY) -> tuple[bool, str]:
    """Bistable at 0 V and switchable both ways within +-3 kV (the drawn robot's own statics; on the realistic
    rig the robot as built, which its assembly step already brought there, docs/design-notes.md sec. 12; on the
    elastica backbone the strip's statics). ``fidelity``: a level or a ``fidelity`` mapping."""
    from tplat_sensing.control import V_MAX, WellMap
    from tplat_sim.plant import RigSimulator
    from tplat_sim.scene import load_scene

    scene = load_scene("steps").with_duration(0.01).with_fidelity(fidelity)
    params = RigSimulator.plant_params(scene, plant_seed)  # the robot as drawn and built; no run started
    if scene.fidelity.backbone == "elastica":  # the robot's own statics are the strip's, not its BCM model's
        return _accepted_on_elastica(params, scene.fidelity.elastica_ei_scale)
    wm = WellMap(params)
    if not wm.bistable:
        return False, "monostable"
    for side, well in wm.wells.items():
        lo, hi = well.dv_range
        if not (lo > -V_MAX or hi < V_MAX):
            return False, f"well {side:+d} does not vanish within 3 kV"
    return True, ""


def _accepted_on_elastica(params: Any, ei_scale: float) -> tuple[bool, str]:
    """:func:`accepted` for an elastica robot: two 0-V wells on the strip, each left within +-3 kV."""
    import numpy as np

    from tplat_sensing.control import V_MAX
    from tplat_sim.elastica_plant import ElasticaStrip

    strip = ElasticaStrip(params, ei_scale)
    wells = strip.wells(np.zeros(2))
    if len(wells) != 2:
        return False, "monostable"
    for well in wells:
        side = 1.0 if well.q[2] > 0 else -1.0
        if all(strip.switch_voltage(well, sign, v_max=V_MAX) is None for sign in (-side, side)):
            return False, f"well {int(side):+d} does not vanish within 3 kV"
    return True, ""


def robot_row(plant_seed: int, seed: int = 0, fidelity: Any = DEFAULT_FIDELITY,
              augment: tuple[str, ...] | None = None) -> dict[str, Any]:  # fmt: skip
    """Calibrate one robot on its own sine bag, then every scene x controller in closed loop.

    ``augment``: the loops' EKF2 carries these optional states, their noise tuned by the calibration too;
    None: the calibration tunes the EKF2 variants of ``calibrate all``'s defaults and chooses
    (:func:`~tplat_sensing.calibration.choose_states`)."""
    from tplat_sensing.calibration import DEFAULT_CONFIGS, calibrate_all
    from tplat_sensing.estimators.pose import EkfConfig, parse_configs
    from tplat_sensing.params import load_params
    from tplat_sensing.replay import load_bag
    from tplat_sim.closed_loop import control_sim
    from tplat_sim.offline import simulate_to_bag
    from tplat_sim.scene import load_scene

    t0 = time.perf_counter()
    row: dict[str, Any] = {"plant_seed": plant_seed}
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "sine"
        simulate_to_bag(load_scene("sine").with_fidelity(fidelity), bag, seed=seed + 100, plant_seed=plant_seed)
        if augment is None:  # the loops run EKF2 only: EKF3's entry would cost its tuning for nothing
            configs = [c for c in parse_configs(DEFAULT_CONFIGS) if c.estimator == "ekf2"]
        else:
            configs = [EkfConfig()] + ([EkfConfig(augment=augment)] if augment else [])
        calib = calibrate_all(load_bag(bag), load_params("genb"), configs, bag=str(bag), log=lambda _m: None)
        if calib.invalid:
            row.update(calibrated=False, refused="; ".join(calib.invalid), wall_s=time.perf_counter() - t0)
            return row
        path = Path(tmp) / "calib.yaml"
        calib.save(path)
        row["calibrated"] = True
        row["ekf2_states"] = list(calib.states_for("ekf2", augment))
        # what the choice saw: each EKF2 entry's tuned cost and its camera error on the calibration bag
        row["ekf2_entries"] = {"+".join(("ekf2", *e.augment)): {"cost": e.info.get("cost_after"),
                                                               "mean_nis": e.info.get("mean_nis_after"),
                                                               **e.info.get("rms_after", {})}
                               for e in calib.noise if e.estimator == "ekf2"}  # fmt: skip
        for scene in SCENES:
            for controller in CONTROLLERS:
                m, _tr = control_sim(scene, controller=controller, plant_seed=plant_seed, seed=seed, calib=str(path),
                                     fidelity=fidelity, augment=augment)  # fmt: skip
                row[f"{scene}/{controller}"] = {k: m[k] for k in (
                    "tracking_rms", "steady_rms_alpha_deg", "switches", "peak_push_deviation_deg",
                    "recovered_after_flip_s", "safe_stops", "switch_aborts", "max_voltage_v", "switch_impossible")}  # fmt: skip
                row.setdefault("wells", m["wells"])  # the controller's map of the robot: reachable angles per well
    row["wall_s"] = time.perf_counter() - t0
    return row


def _q(values: list[float], q: float) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.percentile(v, q)) if v else None


def _alpha_rms(r: dict[str, Any], scene: str, controller: str) -> float | None:
    """A robot's tracking RMS of alpha [deg] (None: that loop was not run, e.g. a row of an older study)."""
    m = r.get(f"{scene}/{controller}")
    return None if m is None else m["tracking_rms"]["alpha_deg"]


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or not b > 0 else a / b


#: the per-robot figures of :func:`_figures`, whose median / p90 / worst the summary gives
FIGURES = (
    "track_steps_rms_deg", "track_steps_camera_rms_deg", "track_steps_openloop_rms_deg", "track_steps_ratio_to_camera",
    "track_steps_ratio_to_openloop", "track_sine_rms_deg", "track_sine_camera_rms_deg", "track_sine_openloop_rms_deg",
    "push_ratio_to_openloop", "recovered_after_flip_s",
)  # fmt: skip


def _figures(r: dict[str, Any]) -> dict[str, float | None]:
    """One calibrated robot's :data:`FIGURES`, which the summary takes percentiles of and the targets check."""
    steps = _alpha_rms(r, "track_steps", "sensorless")
    push = r["hold_under_push/sensorless"]
    return {
        "track_steps_rms_deg": steps,
        "track_steps_camera_rms_deg": _alpha_rms(r, "track_steps", "camera"),
        "track_steps_openloop_rms_deg": _alpha_rms(r, "track_steps", "openloop"),
        "track_steps_ratio_to_camera": _ratio(steps, _alpha_rms(r, "track_steps", "camera")),
        "track_steps_ratio_to_openloop": _ratio(steps, _alpha_rms(r, "track_steps", "openloop")),
        "track_sine_rms_deg": _alpha_rms(r, "track_sine", "sensorless"),
        "track_sine_camera_rms_deg": _alpha_rms(r, "track_sine", "camera"),
        "track_sine_openloop_rms_deg": _alpha_rms(r, "track_sine", "openloop"),
        "push_ratio_to_openloop": _ratio(
            push["peak_push_deviation_deg"], r["hold_under_push/openloop"]["peak_push_deviation_deg"]
        ),  # fmt: skip
        "recovered_after_flip_s": push["recovered_after_flip_s"],
    }


def _misses(r: dict[str, Any], f: dict[str, float | None]) -> dict[str, bool | None]:
    """Which of :data:`TARGETS` one calibrated robot (its row ``r``, its :func:`_figures` ``f``) misses (None: not
    measured in this row)."""
    cam, ol, push, back = (f[k] for k in ("track_steps_ratio_to_camera", "track_steps_ratio_to_openloop",
                                          "push_ratio_to_openloop", "recovered_after_flip_s"))  # fmt: skip
    sw = [r[f"{s}/sensorless"]["switches"] for s in SCENES]
    return {
        "track_steps_rms_le_0.3_deg": not f["track_steps_rms_deg"] <= 0.3,
        "track_steps_le_1.5x_camera": None if cam is None else not cam <= 1.5,
        "track_steps_le_third_of_openloop": None if ol is None else not ol <= 1 / 3,
        "switches_all_achieved_none_uncommanded": any(s["achieved"] < s["commanded"] or s["uncommanded"] for s in sw),
        "track_sine_rms_le_0.3_deg": not f["track_sine_rms_deg"] <= 0.3,
        "push_peak_le_half_of_openloop": None if push is None else not push <= 0.5,
        "back_in_well_within_3_s": back is None or not back <= 3.0,
        "no_safe_stop": any(r[f"{s}/sensorless"]["safe_stops"] for s in SCENES),
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Median / p90 / worst of each figure over the calibrated robots, and the robots that miss each target."""
    ok = [r for r in rows if r.get("calibrated")]
    out: dict[str, Any] = {"robots": len(rows), "calibrated": len(ok)}
    per_robot = [_figures(r) for r in ok]
    figs = {name: [f[name] for f in per_robot] for name in FIGURES}
    for name, vals in figs.items():
        worst = max((v for v in vals if v is not None), default=None) if vals else None
        out[name] = {"median": _q(vals, 50), "p90": _q(vals, 90), "worst": worst}
    # how much of its well the sine could ask for: the reachable range the controller reports (the angle
    # guard ends it on the leaving side), narrowest = worst
    from tplat_sensing.control import CONTROL_SCENES

    side = str(CONTROL_SCENES["track_sine"].segments[0][1])
    widths = [abs(b - a) for r in ok if "wells" in r and side in r["wells"]
              for a, b in [r["wells"][side]["reachable_alpha_deg"]]]  # fmt: skip
    out["track_sine_well_reachable_deg"] = {"median": _q(widths, 50), "p10": _q(widths, 10),
                                            "narrowest": min(widths, default=None)}  # fmt: skip
    # a robot that is not back in its well by the scene's end has no recovery time: the percentiles leave it
    # out, so it is named here (it is the worst case, not a missing one)
    out["not_back_after_flip"] = [
        r["plant_seed"] for r in ok if r["hold_under_push/sensorless"]["recovered_after_flip_s"] is None
    ]
    sw = [r[f"{s}/sensorless"]["switches"] for r in ok for s in SCENES]
    out["switches_missed"] = sum(s["commanded"] - s["achieved"] for s in sw if s["commanded"] > s["achieved"])
    out["uncommanded_switches"] = sum(s["uncommanded"] for s in sw)
    out["safe_stops"] = sum(r[f"{s}/sensorless"]["safe_stops"] for r in ok for s in SCENES)
    out["max_voltage_v"] = max((r[f"{s}/{c}"]["max_voltage_v"] for r in ok for s in SCENES for c in CONTROLLERS
                                if f"{s}/{c}" in r), default=None)  # fmt: skip
    misses = {r["plant_seed"]: _misses(r, f) for r, f in zip(ok, per_robot, strict=True)}
    out["failing"] = {t: [ps for ps, m in misses.items() if m[t]] for t in TARGETS}
    out["not_measured"] = {t: [ps for ps, m in misses.items() if m[t] is None] for t in TARGETS
                           if any(m[t] is None for m in misses.values())}  # fmt: skip
    out["meet_every_target"] = [ps for ps, m in misses.items() if all(v is False for v in m.values())]
    return out


def control_study(robots: int = 20, *, first_seed: int = 2, workers: int = 2, seed: int = 0,
                  fidelity: Any = DEFAULT_FIDELITY, augment: tuple[str, ...] | None = None,
                  progress: Any = print) -> dict[str, Any]:  # fmt: skip
    """Draw robots from ``first_seed`` upwards until ``robots`` are accepted; run them; rows and summary."""
    t0 = time.perf_counter()
    chosen, skipped = [], []
    ps = first_seed
    while len(chosen) < robots:
        ok, why = accepted(ps, fidelity)
        (chosen if ok else skipped).append(ps if ok else {"plant_seed": ps, "reason": why})
        ps += 1
    progress(f"control study: {robots} accepted robots (plant seeds {chosen[0]}..{chosen[-1]}; "
             f"{len(skipped)} draws not accepted)")  # fmt: skip
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        for row in pool.map(robot_row, chosen, [seed] * len(chosen), [fidelity] * len(chosen),
                            [None if augment is None else tuple(augment)] * len(chosen)):  # fmt: skip
            rows.append(row)
            tag = "calibrated" if row.get("calibrated") else f"refused ({row.get('refused')})"
            progress(f"  robot {row['plant_seed']}: {tag}, {row['wall_s']:.0f} s ({len(rows)}/{robots})")
    return {"rows": rows, "not_accepted": skipped, "summary": summarise(rows), "wall_s": time.perf_counter() - t0,
            "workers": workers, "fidelity": fidelity,
            "augment": "calibration" if augment is None else list(augment)}  # fmt: skip

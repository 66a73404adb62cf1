"""``tplat study robots``: the estimators on drawn robots, each calibrated on its own bag (issue 10, part 3).

For each robot (plant seeds ``first_seed``, ``first_seed + 1``, ...), one task:

1. acceptance: on the ideal rig the robot must switch both ways within +-3 kV on its own statics
   (:func:`tplat_sim.analysis.control_study.accepted`); on the realistic rig the assembly step
   already made every robot as built pass (docs/design-notes.md sec. 12);
2. the calibration scene (``calibration_scene``, by default ``sine``; noise seed
   ``seed + 100``) simulated and ``calibrate all`` run on it (by default the configurations it tunes
   for a user, :data:`tplat_sensing.calibration.DEFAULT_CONFIGS`, so it also chooses the EKF2's
   optional states) -- a refusal is a row with its reason;
3. every scene simulated (noise seed ``seed``) and replayed with the calibration's EKF2 (rk4; column
   ``ekf2``, what the nodes and ``tplat replay`` run), plain EKF2 (``ekf2+none``), EKF3 (sdirk) and
   the open-loop model, all at 1 kHz, against the camera. The issue's checks score the ``ekf2`` column.

Tasks run on Dask distributed: a LocalCluster of ``workers`` single-threaded processes, or the
scheduler at ``scheduler`` (``tcp://host:8786``). Every task is a pure function of its seeds,
so the rows do not depend on the number of workers or on the order they finish in.
"""

from __future__ import annotations

import csv
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.calibration import DEFAULT_CONFIGS
from tplat_sensing.estimators.length_map import DEFAULT_FORM
from tplat_sim.rig_config import DEFAULT_FIDELITY

SCENES = ("sine", "modulated_sine", "steps", "stairs", "manual_pushing")
#: the columns: ``ekf2`` is the calibration's EKF2 (its ``noise.ekf2_states``, as the nodes and ``tplat replay``
#: run it), ``ekf2+none`` plain EKF2, ``ekf2+STATES`` EKF2 with those optional states forced; ``ekf3`` and
#: ``ekf3+none``, ``ekf3+moment`` the same for EKF3 (``noise.ekf3_states``)
ESTIMATORS = (
    ("ekf2", "rk4"),
    ("ekf2+none", "rk4"),
    ("ekf3", "sdirk"),
    ("ekf3+none", "sdirk"),
    ("ekf3+moment", "sdirk"),
    ("model", "sdirk"),
)
DOFS = ("q_x_mm", "q_y_mm", "alpha_deg")
#: the scene each robot is calibrated on by default (``calibration`` is better on the ideal rig, worse in the
#: median on the realistic one: docs/design-notes.md sec. 17)
CALIBRATION_SCENE = "sine"
#: issue 10's targets (EKF2, p90 over the accepted robots)
TARGETS = {"voltage_scenes_p90": {"alpha_deg": 0.3, "q_x_mm": 0.25, "q_y_mm": 0.1},
           "manual_pushing_p90_alpha_deg": 0.5, "manual_pushing_vs_model": 10.0}  # fmt: skip


def robot_row(plant_seed: int, *, seed: int = 0, fidelity: Any = DEFAULT_FIDELITY, scenes: tuple[str, ...] = SCENES,
              duration: float | None = None, max_evals: int = 150, configs: str = DEFAULT_CONFIGS,
              estimators: tuple[tuple[str, str], ...] = ESTIMATORS, calibration_scene: str = CALIBRATION_SCENE,
              length_map_form: str = DEFAULT_FORM) -> dict[str, Any]:  # fmt: skip
    """One robot: acceptance, calibration on its own calibration bag, every scene replayed (a plain, picklable row)."""
    from tplat_sensing.bag.data import load_bag
    from tplat_sensing.calibration import calibrate_all
    from tplat_sensing.estimators.pose import parse_configs
    from tplat_sensing.params import load_params
    from tplat_sensing.replay import replay_pose
    from tplat_sim.analysis.control_study import accepted
    from tplat_sim.offline import simulate_to_bag
    from tplat_sim.scene import load_scene

    t0 = time.perf_counter()
    ok, why = accepted(plant_seed, fidelity)
    row: dict[str, Any] = {"plant_seed": plant_seed, "fidelity": fidelity, "accepted": ok, "not_accepted": why,
                           "calibration_scene": calibration_scene}  # fmt: skip
    cfgs = parse_configs(configs)

    def scene_of(name: str):
        s = load_scene(name).with_fidelity(fidelity)
        return s.with_duration(min(duration, s.duration)) if duration else s

    with tempfile.TemporaryDirectory() as tmp:
        cal_bag = Path(tmp) / "calibration"
        simulate_to_bag(scene_of(calibration_scene), cal_bag, seed=seed + 100, plant_seed=plant_seed)
        try:
            calib = calibrate_all(load_bag(cal_bag), load_params("genb"), cfgs, bag="calibration",
                                  max_evals=max_evals, length_map_form=length_map_form, log=lambda _m: None)  # fmt: skip
        except Exception as exc:
            calib, refusal = None, f"{type(exc).__name__}: {exc}"
        else:
            refusal = "; ".join(calib.invalid)
        row["calibrated"] = calib is not None and not refusal
        if not row["calibrated"]:
            row.update(refused=refusal, wall_s=time.perf_counter() - t0)
            return row
        path = calib.save(Path(tmp) / "calibration.yaml")
        pred = calib.prediction
        row["ekf2_states"] = list(calib.ekf2_states)
        row["ekf3_states"] = list(calib.default_states("ekf3"))
        chosen = {"+".join((est, *calib.default_states(est))): est for est in ("ekf2", "ekf3")}
        tuned = {"+".join((e.estimator, *e.augment)) for e in calib.noise}  # the filters, as the columns name them
        row["predicted"] = {}  # per column (ekf2: the calibration's EKF2), its first tuned configuration's prediction
        for e in calib.noise:
            if e.label in pred.get("rms", {}):
                filt = "+".join((e.estimator, *e.augment))
                plain = f"{filt}+none" if filt in ("ekf2", "ekf3") else filt
                for col in (plain, *((chosen[filt],) if filt in chosen else ())):
                    row["predicted"].setdefault(col, pred["rms"][e.label])
        row["well_share"] = pred.get("well_share", {})
        for name in scenes:
            bag = Path(tmp) / name
            simulate_to_bag(scene_of(name), bag, seed=seed, plant_seed=plant_seed)
            data = load_bag(bag)
            for est, integ in estimators:
                base, *forced = est.split("+")  # ekf2+moment: EKF2 with that optional state; ekf2+none: plain
                augment = tuple(a for a in forced if a != "none") if forced else None  # None: the calibration's
                if augment is not None and "+".join((base, *augment)) not in tuned:
                    continue  # a variant this calibration did not tune (not in ``configs``)
                res, _track = replay_pose(bag, estimator=base, integrator=integ, calib=path, data=data,
                                          augment=augment)  # fmt: skip
                row[f"{name}/{est}"] = {**{k: float(res["rms"][k]) for k in DOFS}, "resets": int(res["resets"]),
                                        "diverged": bool(res["diverged"])}  # fmt: skip
    row["wall_s"] = time.perf_counter() - t0
    return row


def rig_name(fidelity: Any) -> str:
    """``realistic``, or ``realistic (elastica)`` for a fidelity mapping with a backbone."""
    if isinstance(fidelity, dict):
        extra = ", ".join(f"{v}" if k == "backbone" else f"{k} {v}" for k, v in fidelity.items() if k != "level")
        return f"{fidelity.get('level', DEFAULT_FIDELITY)} ({extra})" if extra else str(fidelity.get("level"))
    return str(fidelity)


def _stats(values: list[float]) -> dict[str, float | None]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"median": None, "p90": None, "worst": None, "n": 0}
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "worst": float(max(v)), "n": len(v)}


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Median / p90 / worst per scene, estimator and DoF over the accepted, calibrated robots; the issue's checks.

    Robots that are not accepted (ideal rig: not switchable both ways) are still run; for them only
    divergence and resets count (``not_accepted``), as for raw draws."""
    ok = [r for r in rows if r.get("calibrated") and r["accepted"]]
    other = [r for r in rows if r.get("calibrated") and not r["accepted"]]
    keys = sorted({k for r in ok for k in r if "/" in k})
    table = {k: {d: _stats([r[k][d] for r in ok if k in r]) for d in DOFS} for k in keys}
    out: dict[str, Any] = {"robots": len(rows), "accepted": sum(bool(r["accepted"]) for r in rows),
                           "calibrated": len(ok), "refused": [{"plant_seed": r["plant_seed"],
                                                               "reason": r.get("refused", "")}
                                                              for r in rows if not r.get("calibrated")],
                           "table": table}  # fmt: skip
    # the EKF2 each calibration chose (its optional states; none: plain EKF2), counted over the robots
    for est in ("ekf2", "ekf3"):
        chosen = ["+".join(r[f"{est}_states"]) or "none" for r in ok if f"{est}_states" in r]
        out[f"{est}_states"] = {c: chosen.count(c) for c in sorted(set(chosen))}
    out["resets"] = sum(r[k]["resets"] for r in ok for k in keys if not k.endswith("/model"))
    out["diverged"] = sum(r[k]["diverged"] for r in ok for k in keys if not k.endswith("/model"))
    out["not_accepted"] = {"calibrated": len(other),
                           "resets": sum(r[k]["resets"] for r in other for k in keys if k in r and "/model" not in k),
                           "diverged": sum(r[k]["diverged"] for r in other for k in keys if k in r and "/model" not in k),
                           "worst_ekf2_alpha_deg": max((r[k]["alpha_deg"] for r in other for k in keys
                                                        if k in r and k.endswith("/ekf2")), default=None)}  # fmt: skip
    checks: dict[str, Any] = {}
    volt = [s for s in SCENES if s != "manual_pushing" and f"{s}/ekf2" in table]
    if volt:
        checks["voltage_scenes_ekf2_p90"] = {
            d: max(table[f"{s}/ekf2"][d]["p90"] for s in volt) for d in DOFS
        }  # worst scene's p90
        checks["voltage_scenes_ekf2_p90_met"] = all(
            checks["voltage_scenes_ekf2_p90"][d] <= t for d, t in TARGETS["voltage_scenes_p90"].items()
        )
    if "manual_pushing/ekf2" in table:
        checks["manual_pushing_ekf2_p90_alpha_deg"] = table["manual_pushing/ekf2"]["alpha_deg"]["p90"]
        if "manual_pushing/model" in table:
            ratios = [r["manual_pushing/model"]["alpha_deg"] / r["manual_pushing/ekf2"]["alpha_deg"] for r in ok]
            # a ratio's worst robot is its smallest (the target: the EKF at least 10x better than the model)
            checks["manual_pushing_model_over_ekf2_alpha"] = {"median": float(np.median(ratios)),
                                                               "worst": float(min(ratios)), "n": len(ratios)}  # fmt: skip
    ratio = {d: [r[f"{s}/ekf2"][d] / r["predicted"]["ekf2"][d] for r in ok for s in volt
                 if "ekf2" in r.get("predicted", {}) and f"{s}/ekf2" in r] for d in DOFS}  # fmt: skip
    if any(ratio.values()):  # achieved / predicted RMS per robot and voltage scene (calibrate all's prediction)
        checks["achieved_over_predicted_ekf2"] = {d: _stats(v) for d, v in ratio.items()}
    if all(f"{s}/ekf3" in table for s in volt):
        worse = [(r["plant_seed"], s) for r in ok for s in volt
                 if r[f"{s}/ekf3"]["alpha_deg"] > r[f"{s}/ekf2"]["alpha_deg"]]  # fmt: skip
        checks["ekf3_worse_than_ekf2_alpha"] = len(worse)
    out["checks"] = checks
    walls = [r["wall_s"] for r in rows]
    out["wall_s_per_robot"] = _stats(walls)
    return out


def study_robots(robots: int = 20, *, first_seed: int = 2, seed: int = 0, fidelity: Any = DEFAULT_FIDELITY,
                 scenes: tuple[str, ...] = SCENES, workers: int = 2, scheduler: str | None = None,
                 duration: float | None = None, max_evals: int = 150,
                 configs: str = DEFAULT_CONFIGS, all_draws: bool = False,
                 calibration_scene: str = CALIBRATION_SCENE, length_map_form: str = DEFAULT_FORM,
                 estimators: tuple[tuple[str, str], ...] = ESTIMATORS, progress: Any = None) -> dict[str, Any]:  # fmt: skip
    """``robots`` accepted robots from ``first_seed`` upwards (``all_draws``: the draws ``first_seed ..
    first_seed + robots - 1``, accepted or not) on Dask; rows sorted by plant seed, and the summary."""
    from dask.distributed import Client, LocalCluster, as_completed

    from tplat_sim.analysis.control_study import accepted

    t0 = time.perf_counter()
    skipped: list[dict[str, Any]] = []
    if all_draws:
        seeds = list(range(first_seed, first_seed + robots))
    else:  # the acceptance test is cheap (the statics; on the realistic rig the build): run it here first
        seeds, ps = [], first_seed
        while len(seeds) < robots:
            ok, why = accepted(ps, fidelity)
            if ok:
                seeds.append(ps)
            else:
                skipped.append({"plant_seed": ps, "reason": why})
            ps += 1
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)  # fmt: skip
        client = Client(cluster)
    kw = {"seed": seed, "fidelity": fidelity, "scenes": tuple(scenes), "duration": duration,
          "max_evals": max_evals, "configs": configs, "calibration_scene": calibration_scene,
          "length_map_form": length_map_form, "estimators": tuple(estimators)}  # fmt: skip
    rows: list[dict[str, Any]] = []
    try:
        futures = [client.submit(robot_row, ps, **kw, pure=False) for ps in seeds]
        for fut in as_completed(futures):
            row = fut.result()
            rows.append(row)
            if progress is not None:
                progress(len(rows), robots, row)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    rows.sort(key=lambda r: r["plant_seed"])
    return {"rows": rows, "summary": summarise(rows), "fidelity": fidelity, "plant_seeds": [first_seed, seeds[-1]],
            "not_accepted_draws": skipped, "all_draws": all_draws,
            "seed": seed, "scenes": list(scenes), "workers": workers if not scheduler else scheduler,
            "calibration_scene": calibration_scene, "length_map_form": length_map_form,
            "wall_s": time.perf_counter() - t0}  # fmt: skip


def progress_bar(done: int, total: int, row: dict[str, Any]) -> None:
    """One stderr line per finished robot, a bar in front."""
    n = int(30 * done / max(total, 1))
    tag = "calibrated" if row.get("calibrated") else f"refused ({row.get('refused', '')[:60]})"
    print(f"[{'#' * n}{'.' * (30 - n)}] {done}/{total}  robot {row['plant_seed']}: {tag}, {row['wall_s']:.0f} s",
          file=sys.stderr, flush=True)  # fmt: skip


def write_outputs(res: dict[str, Any], out_dir: str | Path) -> dict[str, str]:
    """rows.csv (one row per robot, one column per scene/estimator/DoF), study.json, boxplots.png."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tplat_sensing.fileio import atomic_savefig, atomic_write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = res["rows"]
    keys = sorted({k for r in rows for k in r if "/" in k})
    head = ["plant_seed", "accepted", "calibrated", "refused", "wall_s", "ekf2_states"]
    cols = head + [f"{k}/{d}" for k in keys for d in DOFS]
    with open(out / "rows.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([r.get(c, "") for c in head[:5]] + ["+".join(r["ekf2_states"]) or "none" if "ekf2_states" in r
                                                            else ""]
                       + [r[k][d] if k in r else "" for k in keys for d in DOFS])  # fmt: skip
    atomic_write_text(out / "study.json", json.dumps(res, indent=1, default=float))
    scenes = [s for s in res["scenes"] if any(f"{s}/ekf2" in r for r in rows)]
    fig, axes = plt.subplots(len(DOFS), max(len(scenes), 1), figsize=(3.2 * max(len(scenes), 1), 7), squeeze=False)
    for j, s in enumerate(scenes):
        for i, d in enumerate(DOFS):
            ax = axes[i, j]
            ests = [e for e, _ in ESTIMATORS if any(f"{s}/{e}" in r for r in rows)]
            ax.boxplot([[r[f"{s}/{e}"][d] for r in rows if f"{s}/{e}" in r] for e in ests], tick_labels=ests)
            ax.set_yscale("log")
            ax.set_title(s if i == 0 else "")
            if j == 0:
                ax.set_ylabel(f"RMS {d.replace('_', ' ')}")
    fig.suptitle(f"{len([r for r in rows if r.get('calibrated')])} calibrated robots, {rig_name(res['fidelity'])} rig")
    fig.tight_layout()
    atomic_savefig(fig, out / "boxplots.png")
    plt.close(fig)
    return {"csv": str(out / "rows.csv"), "json": str(out / "study.json"), "png": str(out / "boxplots.png")}


def format_summary(res: dict[str, Any]) -> str:
    sm = res["summary"]
    lines = [f"robot study: {sm['robots']} robots (plant seeds {res['plant_seeds'][0]}..{res['plant_seeds'][1]}, "
             f"{rig_name(res['fidelity'])} rig), {sm['accepted']} accepted, {sm['calibrated']} calibrated, "
             f"{res['wall_s']:.0f} s; {len(res.get('not_accepted_draws', []))} draws in between not accepted",
             "RMS median / p90 / worst (q_x mm, q_y mm, alpha deg):"]  # fmt: skip
    for k, t in sm["table"].items():
        cells = "   ".join(f"{d.split('_')[0] if d != 'alpha_deg' else 'alpha'} {t[d]['median']:.3f}/{t[d]['p90']:.3f}"
                           f"/{t[d]['worst']:.3f}" for d in DOFS if t[d]["median"] is not None)  # fmt: skip
        lines.append(f"  {k:24s} {cells}")
    for est in ("ekf2", "ekf3"):
        if sm.get(f"{est}_states"):
            lines.append(f"  {est} is each calibration's {est.upper()}; its optional states: "
                         + ", ".join(f"{k} on {v}" for k, v in sm[f"{est}_states"].items()))  # fmt: skip
    for r in sm["refused"]:
        lines.append(f"  refused robot {r['plant_seed']}: {r['reason']}")
    lines.append(f"checks: {sm['checks']}; resets {sm['resets']}, diverged {sm['diverged']}")
    return "\n".join(lines)

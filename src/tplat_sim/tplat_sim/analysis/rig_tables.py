"""``tplat analyze rig-tables``: Table 5.1 on the ideal and on the realistic rig, beside the thesis' real rig.

Realistic: the five scenes of Table 5.1 simulated on the realistic rig (plant seed 1, noise seed 0),
a calibration by ``calibrate all`` on its ``sine`` bag, then every scene replayed with EKF2
(RK4), EKF3 (SDIRK) and the open-loop model, all at 1 kHz; these are the committed bags/ and
the committed reference calibration, remade (scripts/make_reference_bags.sh). Ideal: the same
scenes and seeds on the ideal rig, with the committed ideal reference calibration (fitted on
that sine). The estimators are used as they are: nothing is tuned for the
realistic rig beyond what ``calibrate all`` does on its sine bag.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tplat_sensing.bag.data import load_bag
from tplat_sensing.calibration import Calibration, calibrate_all
from tplat_sensing.estimators.pose import EkfConfig
from tplat_sensing.params import load_params
from tplat_sensing.replay import replay_pose
from tplat_sim.offline import simulate_to_bag
from tplat_sim.rig_config import fidelity_from
from tplat_sim.scene import load_scene

SCENES = ("sine", "modulated_sine", "steps", "stairs", "manual_pushing")
ESTIMATORS = (("EKF2", "ekf2", "rk4"), ("EKF3", "ekf3", "sdirk"), ("Model", "model", "rk4"))
#: Table 5.1 (real rig): scene -> estimator -> (q_x mm, q_y mm, alpha deg)
THESIS = {
    "sine": {"Model": (0.74, 0.15, 1.82), "EKF3": (0.50, 0.22, 0.44), "EKF2": (0.48, 0.20, 0.63)},
    "modulated_sine": {"Model": (4.49, 0.44, 9.12), "EKF3": (0.60, 0.25, 0.47), "EKF2": (0.55, 0.23, 0.59)},
    "steps": {"Model": (1.16, 0.20, 2.31), "EKF3": (0.65, 0.28, 0.50), "EKF2": (0.61, 0.26, 0.60)},
    "stairs": {"Model": (1.19, 0.23, 2.24), "EKF3": (0.65, 0.27, 0.47), "EKF2": (0.63, 0.25, 0.58)},
    "manual_pushing": {"Model": (8.13, 0.69, 16.39), "EKF3": (0.98, 0.24, 0.79), "EKF2": (0.97, 0.22, 0.91)},
}


def _replay_all(bags: dict[str, Path], calib: str | Path | None, augment: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every bag with EKF2, EKF3 and the model; with ``augment`` also EKF2 with those states (column EKF2+...)."""
    estimators = [(label, est, integ, ()) for label, est, integ in ESTIMATORS]
    if augment:
        estimators.insert(1, ("+".join(("EKF2", *augment)), "ekf2", "rk4", augment))
    out: dict[str, Any] = {}
    for scene, bag in bags.items():
        data = load_bag(bag)
        out[scene] = {}
        for label, est, integ, aug in estimators:
            res, _track = replay_pose(bag, estimator=est, integrator=integ, calib=calib, data=data, augment=aug)
            r = res["rms"]
            out[scene][label] = {"q_x_mm": r["q_x_mm"], "q_y_mm": r["q_y_mm"], "alpha_deg": r["alpha_deg"],
                                 "diverged": bool(res.get("diverged", False)), "resets": res.get("resets")}  # fmt: skip
    return out


def rig_tables(out_dir: str | Path, *, seed: int = 0, plant_seed: int = 1, max_evals: int = 150,
               force: bool = False, ideal_bags: str | Path | None = None, backbone: str | None = None,
               augment: tuple[str, ...] = (), log: Any = print) -> dict[str, Any]:  # fmt: skip
    """Simulate the realistic bags, calibrate on their sine, replay; and the ideal table beside it.

    ``backbone``: the realistic rig's plant backbone, default the level's (elastica); another one's bags and
    calibration go to ``out_dir`` / backbone (``elastica``: the strip of tplat_sim.elastica_plant, while the
    estimators keep the BCM: the beam-model error of docs sec. 12).
    """
    default = fidelity_from("realistic").backbone
    backbone = backbone or default
    fidelity = {"level": "realistic", "backbone": backbone}
    out = Path(out_dir) if backbone == default else Path(out_dir) / backbone
    t0 = time.perf_counter()
    bags = {}
    plant = None
    for scene in SCENES:
        bags[scene] = out / scene
        if not (bags[scene] / "metadata.yaml").is_file() or force:
            s = simulate_to_bag(load_scene(scene).with_fidelity(fidelity), bags[scene], seed=seed,
                                plant_seed=plant_seed, overwrite=True)  # fmt: skip
            plant = s["plant"]
            log(f"  simulated {scene} (realistic, {backbone} backbone) in {s['wall_s']:.0f} s")
    calib_path = out / "calibration.yaml"
    if not calib_path.is_file() or force:
        nominal = load_params("genb")
        configs = [EkfConfig(estimator="ekf2", integrator="rk4"), EkfConfig(estimator="ekf3", integrator="sdirk")]
        if augment:
            configs.append(EkfConfig(estimator="ekf2", integrator="rk4", augment=augment))
        calib = calibrate_all(load_bag(bags["sine"]), nominal, configs, bag=str(bags["sine"]), max_evals=max_evals,
                              log=lambda m: log("  " + m))  # fmt: skip
        calib.with_sections(header="# tplat calibration of the realistic rig (tplat analyze rig-tables)\n",
                            invalid=()).save(calib_path)  # fmt: skip
        if calib.invalid:
            log(f"  NOTE: calibrate all would refuse this calibration: {'; '.join(calib.invalid)}")
        refused = list(calib.invalid)
    else:
        refused = list(Calibration.load(calib_path).invalid)
    if augment and not Calibration.load(calib_path).noise_for("ekf2", "rk4", 1000.0, augment).augment:
        raise ValueError(
            f"{calib_path}: has no noise tuned for EKF2+{'+'.join(augment)} (use --force to calibrate again)"
        )
    realistic = _replay_all(bags, calib_path, augment)
    ideal_dir = Path(out_dir) / "ideal" if ideal_bags is None else Path(ideal_bags)
    for scene in SCENES:
        if not (ideal_dir / scene / "metadata.yaml").is_file() or (force and ideal_bags is None):
            s = simulate_to_bag(load_scene(scene).with_fidelity("ideal"), ideal_dir / scene, seed=seed,
                                plant_seed=plant_seed, overwrite=True)  # fmt: skip
            log(f"  simulated {scene} (ideal) in {s['wall_s']:.0f} s")
    ideal = _replay_all({s: ideal_dir / s for s in SCENES}, None)  # None: the ideal reference (the bags' rig)
    return {"realistic": realistic, "ideal": ideal, "thesis_real_rig": THESIS, "backbone": backbone,
            "augment": list(augment), "calibration": str(calib_path),
            "calibration_refusal_reasons": refused, "plant": plant, "seconds": time.perf_counter() - t0}  # fmt: skip


def format_tables(res: dict[str, Any]) -> str:
    def cell(d: dict[str, Any]) -> str:
        s = f"{d['q_x_mm']:.2f} / {d['q_y_mm']:.2f} / {d['alpha_deg']:.2f}"
        return s + (" (div)" if d.get("diverged") else "")

    lines = []
    bb = res.get("backbone", "bcm")
    cols = ["EKF2", *(["+".join(("EKF2", *res["augment"]))] if res.get("augment") else []), "EKF3", "Model"]
    for title, key in (("ideal rig (plant seed 1, ideal reference calibration)", "ideal"),
                       (f"realistic rig, {bb} backbone (plant seed 1, calibrated on its sine)", "realistic")):  # fmt: skip
        here = [c for c in cols if c in next(iter(res[key].values()))]
        lines += [f"{title}: RMS q_x mm / q_y mm / alpha deg", f"{'scene':16s} " + " ".join(f"{c:>26s}" for c in here)]
        for scene, row in res[key].items():
            lines.append(f"{scene:16s} " + " ".join(f"{cell(row[e]):>26s}" for e in here))
        lines.append("")
    lines += ["thesis Table 5.1 (real rig)", f"{'scene':16s} {'EKF2':>26s} {'EKF3':>26s} {'Model':>26s}"]
    for scene, row in res["thesis_real_rig"].items():
        lines.append(f"{scene:16s} " + " ".join(f"{' / '.join(f'{v:.2f}' for v in row[e]):>26s}"
                                                for e in ("EKF2", "EKF3", "Model")))  # fmt: skip
    if res.get("calibration_refusal_reasons"):
        lines += [
            "",
            "calibrate all would refuse the realistic calibration: " + "; ".join(res["calibration_refusal_reasons"]),
        ]
    return "\n".join(lines)

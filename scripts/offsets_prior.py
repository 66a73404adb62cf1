"""The mounting offsets with and without their prior, against the truth (docs/design-notes.md sec. 14).

Usage: .venv/bin/python scripts/offsets_prior.py ideal|realistic PLANT_SEED ...
Simulates 30 s of sine per robot (noise seed 100) and prints each offset's error in mm.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from tplat_sensing.estimators.pose import calibrate_kinematics
from tplat_sensing.params import load_params
from tplat_sensing.replay import load_bag
from tplat_sim.offline import simulate_to_bag
from tplat_sim.scene import load_scene

OFFSETS = ("a_1", "b_1", "v_1", "w_1", "a_2", "b_2", "v_2", "w_2")


def main() -> None:
    genb = load_params("genb")
    fidelity = sys.argv[1]
    for plant_seed in map(int, sys.argv[2:]):
        with tempfile.TemporaryDirectory() as tmp:
            bag = Path(tmp) / "sine"
            scene = load_scene("sine").with_fidelity(fidelity).with_duration(30.0)
            simulate_to_bag(scene, bag, seed=100, plant_seed=plant_seed)
            data = load_bag(bag)
        true = data.custom["plant"]["true_params_si"]
        n = min(len(data.camera_q), len(data.camera_pivot))
        for label, kw in (("without prior", {"prior_sigma": None}), ("with prior", {})):
            fitted, info = calibrate_kinematics(genb, data.camera_q[:n], data.camera_pivot[:n], **kw)
            err = {k: (getattr(fitted, k) - true[k]) * 1e3 for k in OFFSETS}
            worst = max(abs(v) for v in err.values())
            cells = " ".join(f"{k} {v:+.3f}" for k, v in err.items())
            rms = " / ".join(f"{x:.4f}" for x in info["rms_residual_mm"])
            print(
                f"robot {plant_seed} {label:13s}: max |error| {worst:.3f} mm  ({cells})  residual {rms} mm", flush=True
            )


if __name__ == "__main__":
    main()

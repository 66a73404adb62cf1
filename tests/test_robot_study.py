"""``tplat study robots`` (issue 10, part 3): Dask runner, determinism, summary, outputs.

The full study (20 robots, five scenes, about 25 min here) is a documented command; this is its short form.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from tplat_sim.analysis.robot_study import ESTIMATORS, study_robots, summarise, write_outputs

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.mark.slow
def test_the_study_does_not_depend_on_the_number_of_workers(tmp_path):
    """Two ideal-rig robots (plant seeds 2, 3), 6 s of steps, on 1 and on 2 Dask workers: the same rows."""
    kw = {"first_seed": 2, "fidelity": "ideal", "scenes": ("steps",), "duration": 6.0, "max_evals": 3,
          "configs": "ekf2:rk4:1000,ekf2+moment:rk4:1000", "all_draws": True,
          "estimators": (*ESTIMATORS, ("ekf2+moment", "rk4"))}  # fmt: skip
    one = study_robots(2, workers=1, **kw)
    two = study_robots(2, workers=2, **kw)
    assert [r["plant_seed"] for r in two["rows"]] == [2, 3]
    assert _strip(one["rows"]) == _strip(two["rows"])
    # robot 2 does not switch both ways within 3 kV on the ideal rig; robot 3 does, and calibrates (its kinematic
    # fit, refused for v_2 < 0 without the offsets' prior, is within the tolerances now)
    r2, r3 = two["rows"]
    assert not r2["accepted"] and r3["accepted"] and r3["calibrated"]
    assert set(r3) >= {"steps/ekf2", "steps/ekf2+none", "steps/ekf2+moment", "steps/ekf3", "steps/model"}
    assert not r3["steps/ekf2"]["diverged"]
    # the ekf2 column is the EKF2 this robot's calibration chose, as the nodes and tplat replay run it
    chosen = "+".join(r3["ekf2_states"]) or "none"
    assert r3["steps/ekf2"] == r3[f"steps/ekf2+{chosen}"]
    assert r3["predicted"]["ekf2"] == r3["predicted"][f"ekf2+{chosen}"]
    sm = two["summary"]
    assert sm["ekf2_states"] == {chosen: 1}
    assert sm["accepted"] == 1 and sm["calibrated"] == 1 and sm["table"]["steps/ekf2"]["alpha_deg"]["n"] == 1
    out = write_outputs(two, tmp_path / "study")
    header = (tmp_path / "study" / "rows.csv").read_text().splitlines()[0]
    assert "steps/ekf2/alpha_deg" in header and (tmp_path / "study" / "boxplots.png").stat().st_size > 10_000
    assert out["json"].endswith("study.json")


def test_summary_over_accepted_robots_and_the_checks():
    def row(ps, alpha, accepted=True, calibrated=True):
        r = {"plant_seed": ps, "accepted": accepted, "calibrated": calibrated, "wall_s": 1.0}
        if calibrated:
            r["predicted"] = {"ekf2": {"q_x_mm": 0.2, "q_y_mm": 0.1, "alpha_deg": 0.5}}
            for s in ("sine", "manual_pushing"):
                for e, k in (("ekf2", 1.0), ("ekf3", 0.9), ("model", 20.0)):
                    r[f"{s}/{e}"] = {"q_x_mm": 0.1 * k, "q_y_mm": 0.05 * k, "alpha_deg": alpha * k, "resets": 0,
                                     "diverged": False}  # fmt: skip
        else:
            r["refused"] = "kinematics: implausible"
        return r

    sm = summarise([row(2, 0.2), row(3, 0.4), row(4, 9.0, accepted=False), row(5, 0, calibrated=False)])
    assert sm["robots"] == 4 and sm["accepted"] == 3 and sm["calibrated"] == 2
    assert sm["table"]["sine/ekf2"]["alpha_deg"]["median"] == pytest.approx(0.3)
    assert sm["table"]["sine/ekf2"]["alpha_deg"]["worst"] == pytest.approx(0.4)  # robot 4 (not accepted) left out
    assert sm["not_accepted"]["worst_ekf2_alpha_deg"] == pytest.approx(9.0)
    assert sm["refused"] == [{"plant_seed": 5, "reason": "kinematics: implausible"}]
    assert sm["checks"]["voltage_scenes_ekf2_p90_met"] is False  # alpha p90 0.38 > 0.3
    ratio = sm["checks"]["manual_pushing_model_over_ekf2_alpha"]
    assert ratio["median"] == pytest.approx(20.0) and ratio["worst"] == pytest.approx(20.0) and ratio["n"] == 2
    assert sm["checks"]["ekf3_worse_than_ekf2_alpha"] == 0
    # what each robot's voltage scenes achieved over what its calibration predicted (robots 2 and 3, sine)
    pred = sm["checks"]["achieved_over_predicted_ekf2"]
    assert pred["alpha_deg"]["median"] == pytest.approx(0.6) and pred["alpha_deg"]["worst"] == pytest.approx(0.8)
    assert pred["q_x_mm"]["n"] == 2 and pred["q_x_mm"]["median"] == pytest.approx(0.5)


def test_study_cli_refuses_bad_arguments_before_starting_workers():
    bad = subprocess.run([*TPLAT, "study", "robots", "--scenes", "sine,lab"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "unknown scene" in bad.stderr
    bad = subprocess.run([*TPLAT, "study", "robots", "--configs", "ekf9:rk4:1000"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "ekf9" in bad.stderr
    bad = subprocess.run([*TPLAT, "study", "robots", "--calibration-scene", "lab"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "--calibration-scene: unknown scene 'lab'" in bad.stderr
    bad = subprocess.run([*TPLAT, "study", "robots", "--augment", "spring"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "--augment: " in bad.stderr and "Traceback" not in bad.stderr
    bad = subprocess.run([*TPLAT, "study", "robots", "--backbone", "wood"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "invalid choice" in bad.stderr

"""Calibration of the system-level stage: tau_y (4.21), dynamics by multiple shooting, S_f/S_h tuning."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tplat_sensing.calibration import Calibration, CalibrationError, actuator_outputs, pose_problem, with_noise
from tplat_sensing.estimators.pose import EkfConfig
from tplat_sensing.models.kernels import kernels
from tplat_sensing.replay import load_bag
from tplat_sensing.tuning import NIS_WEIGHT, NOISE_STARTS, identify_dynamics, identify_tau_y, pose_cost, tune_noise

BAGS = Path(__file__).parents[1] / "bags"
TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


@pytest.fixture(scope="module")
def problem(genb, ideal_bags, ideal_calibration):
    """The ideal rig's sine: the identification and the tuner are checked against the model they assume."""
    data = load_bag(ideal_bags / "sine")
    return pose_problem(data, actuator_outputs(data, genb), ideal_calibration, genb).window(8.0)


def test_tau_y_is_recovered_from_the_vertical_coupling(genb):
    """q_y of (4.21) is affine in tau_y: poses generated with a known tau_y give it back exactly."""
    rng = np.random.default_rng(1)
    p = genb.replace(tau_y=-12.0).to_vector()
    q = np.empty((200, 3))
    out = np.empty(3)
    for k, (qx, al) in enumerate(zip(rng.uniform(-0.01, 0.01, 200), rng.uniform(-0.4, 0.4, 200), strict=True)):
        kernels.reduced_q(np.array([qx, al]), p, out)
        q[k] = out
    tau, rms = identify_tau_y(genb, q)
    assert tau == pytest.approx(-12.0, rel=1e-9) and rms < 1e-12


def test_dynamics_identification_improves_the_open_loop_model(problem):
    d = identify_dynamics(problem, max_segments=30)
    before, after = d["fit"]["segment_rms_before"], d["fit"]["segment_rms_after"]
    assert after["alpha_deg"] < 0.5 * before["alpha_deg"], (before, after)
    assert after["q_x_mm"] < before["q_x_mm"]
    assert set(d["values_si"]) == {"l_cr1", "l_cr2", "d_alpha", "tau_y"}


def test_tuning_lowers_the_cost_and_never_returns_worse(problem):
    base = EkfConfig(s_f2=(1e-6, 1e-2, 1e-1, 100.0))  # deliberately poor start
    res = tune_noise(problem, base, max_evals=40)
    assert res["cost_after"] < res["cost_before"]
    assert res["rms_after"]["q_x_mm"] < res["rms_before"]["q_x_mm"]
    assert len(res["s_f"]) == 4 and len(res["s_h"]) == 2 and all(v > 0 for v in res["s_f"] + res["s_h"])
    assert pose_cost(
        {"rms": res["rms_after"], "mean_nis": res["mean_nis_after"], "resets": 0}, NIS_WEIGHT
    ) == pytest.approx(res["cost_after"])


def test_tuning_starts_from_the_lowest_cost_start_and_records_it(problem):
    """tune_noise runs Nelder-Mead from the given configuration, and again from the cheapest extra start where
    that start is already below the tuned cost (a poor local optimum); it keeps the lower result."""
    poor = EkfConfig(s_f2=(1e-6, 1e-2, 1e-1, 100.0))
    good = NOISE_STARTS[("ekf2", ())]["ideal reference"]  # the ideal reference's tuned values: its own rig here
    res = tune_noise(problem, poor, max_evals=12, starts={"poor again": (poor.s_f2, poor.s_h), "good": good})
    costs = res["start_costs"]
    assert set(costs) == {"given", "poor again", "good"} and res["start"] == "good"
    assert costs["good"] < costs["given"] == pytest.approx(costs["poor again"]) == pytest.approx(res["cost_before"])
    assert res["cost_after"] <= costs["good"] < res["tuned_costs"]["given"]  # never worse than the start taken
    assert set(res["tuned_costs"]) == {"given", "good"} and res["cost_after"] == min(res["tuned_costs"].values())
    kept = tune_noise(
        problem, EkfConfig(s_f2=good[0], s_h=good[1]), max_evals=12, starts={"poor": (poor.s_f2, poor.s_h)}
    )
    assert kept["start"] == "given" and kept["start_costs"]["poor"] > kept["start_costs"]["given"]
    assert set(kept["tuned_costs"]) == {"given"}  # no start below the tuned cost: one run
    with pytest.raises(ValueError, match="S_f needs 4"):
        tune_noise(problem, poor, max_evals=12, starts={"ekf3's": NOISE_STARTS[("ekf3", ())]["ideal reference"]})
    assert set(NOISE_STARTS) == {("ekf2", ()), ("ekf2", ("moment",)), ("ekf3", ())}


def test_noise_lookup_prefers_the_exact_configuration():
    cal = Calibration.from_dict({"kind": "tplat_calibration", "version": 1, "noise": {"configs": [
        {"estimator": "ekf2", "integrator": "rk4", "rate_hz": 1000.0, "s_f": [1, 2, 3, 4], "s_h": [5, 6]},
        {"estimator": "ekf2", "integrator": "rk4", "rate_hz": 3200.0, "s_f": [7, 8, 9, 10], "s_h": [5, 6]},
        {"estimator": "ekf3", "integrator": "sdirk", "rate_hz": 1000.0, "s_f": [1] * 6, "s_h": [5, 6]},
    ]}})  # fmt: skip
    assert cal.noise_for("ekf2", "rk4", 3200.0).s_f[0] == 7
    assert cal.noise_for("ekf2", "rk4", 2000.0).s_f[0] == 7  # nearest rate (log scale)
    assert cal.noise_for("ekf2", "euler", 1000.0).estimator == "ekf2"  # same estimator
    assert cal.noise_for("ekf3", "rk4", 1000.0).integrator == "sdirk"
    assert Calibration().noise_for("ekf2", "rk4", 1000.0) is None
    cfg = cal.config_with_noise(EkfConfig())
    assert cfg.s_f2 == (1.0, 2.0, 3.0, 4.0) and cfg.s_h == (5.0, 6.0)
    with pytest.raises(CalibrationError, match="S_f needs 4"):
        with_noise(EkfConfig(), cal.noise[2])


def test_committed_calibration_has_every_stage_and_replay_uses_its_noise():
    cal = Calibration.load()
    assert cal.length_map and cal.kinematics and cal.dynamics and cal.noise
    proc = subprocess.run([*TPLAT, "replay", str(BAGS / "stairs"), "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)  # EKF2 as the calibration chose it (noise.ekf2_states), with that tuned entry
    assert d["noise"].startswith(f"tuned {'+'.join(('ekf2', *cal.ekf2_states))}/rk4/1000")
    assert d.get("augment", []) == list(cal.ekf2_states) and "ekf2_choice" in cal.noise_info


def test_calibrate_all_cli_writes_one_file_that_replay_accepts(tmp_path):
    out = tmp_path / "cal.yaml"
    proc = subprocess.run([*TPLAT, "calibrate", "all", str(BAGS / "sine"), "-o", str(out), "--seconds", "6",
                           "--max-evals", "12", "--configs", "ekf2:rk4:1000"], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = yaml.safe_load(out.read_text())
    assert {"length_map", "kinematics", "dynamics", "noise"} <= set(doc)
    assert isinstance(doc["dynamics"]["use_in_ekf"], bool)
    rp = subprocess.run(
        [*TPLAT, "replay", str(BAGS / "sine"), "--calib", str(out), "--json"], capture_output=True, text=True
    )
    assert rp.returncode == 0, rp.stderr
    d = json.loads(rp.stdout)
    assert d["calibration"] == str(out) and d["noise"].startswith("tuned") and not d["diverged"]
    bad = subprocess.run([*TPLAT, "calibrate", "all", str(BAGS / "sine"), "-o", str(out), "--configs", "ekf2:rk4"],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode != 0 and "ESTIMATOR:INTEGRATOR:RATE_HZ" in bad.stderr

"""The numerical stress suite (short form of ``tplat stress estimators``): its invariants hold, and its checks can fail."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from tplat_sensing.stress import SCENARIOS, p_health

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def test_quick_stress_suite_holds_every_invariant():
    """EKF2 rk4 and EKF3 sdirk through every scenario: no NaN out, P SPD at each accepted step, converged or reset."""
    proc = subprocess.run([*TPLAT, "stress", "estimators", "--quick", "--json"], capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    res = json.loads(proc.stdout)
    assert proc.returncode == (0 if res["all_ok"] else 1)
    failed = [(r["estimator"], r["integrator"], r["scenario"]) for r in res["runs"] if not r["ok"]]
    assert not failed, failed
    names = {sc.name for sc in SCENARIOS} | {"one DEA at 3 kV"}
    for cfg in ("ekf2/rk4", "ekf3/sdirk"):
        assert {r["scenario"] for r in res["runs"] if f"{r['estimator']}/{r['integrator']}" == cfg} == names
        unconverged = {r["scenario"] for r in res["runs"]
                       if f"{r['estimator']}/{r['integrator']}" == cfg and not r["converged"]}  # fmt: skip
        # EKF2's stiff mode (about -1470 1/s) puts 100 Hz (h = 10 ms) beyond RK4's stability limit
        # (h |lambda| < 2.8): its RK4 step is split into sub-steps there (ekf.rk4_substeps), and it converges.
        # With S_h 100x too small EKF2 over-trusts the lengths; on the realistic rig (bags/, with its reduced-model
        # mismatch) it then diverges and resets, which the invariants allow. With S_f 100x too large it leans on
        # the lengths alone, which resolve q_x poorly: off by degrees and millimetres without a reset, but its P
        # says so (below).
        if cfg == "ekf2/rk4":
            assert unconverged <= {"S_h x0.01", "S_f x100"}, unconverged
        else:
            assert unconverged == set(), unconverged
    ekf2_runs = [r for r in res["runs"] if r["estimator"] == "ekf2"]
    assert all(r.get("augment") == ["moment"] for r in ekf2_runs)  # the calibration's EKF2, as the nodes run it
    noisy = next(r for r in ekf2_runs if r["scenario"] == "S_f x100")
    if not noisy["converged"]:
        assert noisy["resets"] == 0 and noisy["honest_uncertainty"] and noisy["ok"]
        assert max(noisy["error_over_sigma_last_s"].values()) <= 3.0
    slow = next(r for r in res["runs"] if r["scenario"] == "rate 100 Hz" and r["integrator"] == "rk4")
    assert slow["converged"] and slow["resets"] == 0  # the split RK4 steps (before the split: 799 resets)
    tight = next(r for r in ekf2_runs if r["scenario"] == "S_h x0.01")
    if not tight["converged"]:  # the criterion can fail: over-trusting the lengths, EKF2's error is beyond its P,
        # and the suite must say so. Before ekf.RATE_LIMIT went 100 -> 1000 (realistic robot 2's re-acquisition),
        # this run also reset more than 10 times at the old limit; now it resets twice and stays 3.2 deg off
        # at about 20 sigma (docs/design-notes.md sec. 14, stop 36)
        assert tight["reset_within_bound"] and not tight["honest_uncertainty"]
        assert max(tight["error_over_sigma_last_s"].values()) > 3.0
    assert any(not r["honest_uncertainty"] for r in res["runs"] if r["scenario"].startswith(("S_", "rate")))
    assert all(r["nonfinite_outputs"] == 0 and r["non_spd_steps"] == 0 for r in res["runs"])
    stale = next(r for r in res["runs"] if r["scenario"] == "stamp +0.5 s")
    assert stale["resets"] == 1 and stale["reacquire_s"] < 1.0  # the stale gap restarts the filter, it re-acquires


def test_p_health_detects_what_is_not_spd():
    good = np.diag([1e-14, 0.2, 1e-6, 1e-3])  # variances of very different units: still SPD
    good[0, 1] = good[1, 0] = 0.9 * np.sqrt(1e-14 * 0.2)
    asym = good.copy()
    asym[0, 2] = 1e-3
    neg = good.copy()
    neg[2, 2] = -1e-9
    indefinite = np.diag([1.0, 1.0, 1.0, 1.0])
    indefinite[0, 1] = indefinite[1, 0] = 1.5  # correlation beyond 1
    min_eig, cond, bad = p_health(np.array([good, asym, neg, indefinite]))
    assert bad == 3 and min_eig > 0 and 1 < cond < 100


def test_ekf3_explicit_integrators_keep_p_definite_at_1khz():
    """RK45 controls P's error too (P went from 1e-6 to 1e71 in 30 steps when only x was controlled).

    RK4 is unstable for EKF3 at 1 kHz: every step it cannot integrate is reported as divergence
    and restarts the filter, and no P that lost definiteness is ever returned.
    """
    from tplat_sensing.bag.data import load_bag
    from tplat_sensing.calibration import Calibration
    from tplat_sensing.estimators.pose import EkfConfig
    from tplat_sensing.params import load_params
    from tplat_sensing.stress import Scenario, measurements, run_scenario

    calib, nominal = Calibration.load(), load_params("genb")
    data = load_bag("bags/steps").first_seconds(2.0)
    stream = measurements(data, calib, nominal)
    params = calib.apply_to(nominal)
    for integ, converges in (("rk45", True), ("rk4", False)):
        cfg = calib.config_with_noise(EkfConfig(estimator="ekf3", integrator=integ))
        r = run_scenario(params, cfg, stream, Scenario("nominal", "none"), data.truth_stamp, data.truth["q"])
        assert r["nonfinite_outputs"] == 0 and r["non_spd_steps"] == 0, (integ, r)
        assert r["converged"] is converges and (converges or r["resets"] > 100), (integ, r["resets"])


def test_long_haul_short_form_and_its_failure():
    """``tplat stress long-haul`` (8 h in the docs): 20 s here, on the default (realistic) rig with the default EKF2
    (the calibration's EKF2+moment): the errors stay at the thesis' real-rig level (Table 5.1 sine: alpha 0.63 deg)
    in every window. EKF3/rk4 at 1 kHz must fail it (exit 1)."""
    proc = subprocess.run([*TPLAT, "stress", "long-haul", "--hours", str(20 / 3600), "--window", "10", "--json"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["ok"] and res["divergences"] == 0 and res["non_pd_flagged"] == 0 and res["non_spd_returned"] == 0
    assert res["steps"] >= 19_900 and len(res["windows"]) == 2 and res["filter"] == "ekf2+moment"
    assert all(w["alpha_rms_deg"] < 0.63 and w["q_x_rms_mm"] < 1.0 for w in res["windows"]), res["windows"]
    bad = subprocess.run([*TPLAT, "stress", "long-haul", "--hours", "0.001", "--estimator", "ekf3",
                          "--integrator", "rk4", "--json"], capture_output=True, text=True, timeout=300)  # fmt: skip
    res = json.loads(bad.stdout)
    assert bad.returncode == 1 and not res["ok"] and res["divergences"] > 100 and res["non_spd_returned"] == 0

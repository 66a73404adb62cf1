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
        assert res["by_config"][cfg]["convergence_rate"] == 1.0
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

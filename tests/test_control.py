"""Closed-loop control on the estimated pose (short forms of ``tplat control sim``)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

from tplat_sensing.calibration import Calibration
from tplat_sensing.control import V_MAX, Estimate, WellController, dv_to_voltages
from tplat_sensing.params import load_params

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def _controller() -> WellController:
    return WellController(Calibration.load().apply_to(load_params("genb"), use_dynamics=True))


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
        "stale": lambda t: Estimate(t=0.2 - 0.05, alpha=ref, alpha_dot=0.0),
        "reset": lambda t: Estimate(t=t, alpha=ref, alpha_dot=0.0, reset=True),
    }
    for name, fault in faults.items():
        ctrl = _controller()
        for k in range(200):  # 0.2 s of regulation in the positive well
            v = ctrl.update(k * 1e-3, Estimate(t=k * 1e-3, alpha=ref, alpha_dot=0.0), ref)
        assert ctrl.state.mode == "regulate" and max(v) > 0, name
        volts = [ctrl.update(0.2 + k * 1e-3, fault(0.2 + k * 1e-3), ref) for k in range(1, 151)]
        assert ctrl.state.mode == "stopped" and ctrl.state.stop_reason, name
        assert all(0.0 <= x <= V_MAX and math.isfinite(x) for v in volts for x in v), name
        assert volts[-1] == (0.0, 0.0), name


def test_closed_loop_switch_and_hold_under_push():
    """hold_under_push, sensorless: sub-switching pushes held, the flipping push undone, no uncommanded switch."""
    proc = subprocess.run([*TPLAT, "control", "sim", "hold_under_push", "--json"], capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    m = json.loads(proc.stdout)
    assert m["switches"]["uncommanded"] == 0 and m["switches"]["achieved"] >= 1
    assert m["recovered_after_flip_s"] is not None and m["recovered_after_flip_s"] < 3.0
    assert m["peak_push_deviation_deg"] < 2.0 and 0 < m["max_voltage_v"] <= V_MAX

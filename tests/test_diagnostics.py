"""Standard diagnostics: the levels of each node's status follow the documented thresholds."""

from __future__ import annotations

import math

from tplat_sensing.diagnostics import (
    ERROR,
    OK,
    STALE,
    WARN,
    Thresholds,
    controller_status,
    hardware_status,
    pose_status,
)

HEALTHY = {"updates": 1000, "resets": 0, "lost_blocks": 0, "min_p_eigenvalue": 3e-12, "last_nis": 1.2,
           "latency_p99_ms": 3.0, "cpu_share": 0.2}  # fmt: skip


def _pose(**change):
    return pose_status({**HEALTHY, **change}, name="tplat/sensing: pose", hardware_id="tplat", period_blocks=500)


def test_pose_status_levels():
    ok = _pose()
    assert ok.level == OK and ok.message == "OK" and ok.values["updates"] == "1000" and ok.values["last_nis"] == "1.2"
    cases = [({"updates": 0}, STALE, "no pose update"),
             ({"min_p_eigenvalue": -1e-9}, ERROR, "P not positive definite"),
             ({"min_p_eigenvalue": math.nan}, ERROR, "P not positive definite (min eig nan)"),
             ({"min_p_eigenvalue": 1e-20}, WARN, "P nearly singular"),
             ({"last_nis": 20.0}, WARN, "NIS 20.0 above 13.8"),
             ({"last_nis": 80.0}, ERROR, "NIS 80.0 above the gate 50"),
             ({"resets": 2}, WARN, "2 estimator reset(s)"),
             ({"lost_blocks": 3}, WARN, "3 amplifier block(s) lost"),
             ({"lost_blocks": 60}, ERROR, "60 amplifier block(s) lost"),
             ({"latency_p99_ms": 35.0}, WARN, "latency p99 35.0 ms"),
             ({"latency_p99_ms": 250.0}, ERROR, "latency p99 250.0 ms"),
             ({"cpu_share": 0.95}, WARN, "CPU 95 % of a core")]  # fmt: skip
    for change, level, text in cases:
        s = _pose(**change)
        assert s.level == level and text in s.message, (change, s.level_name, s.message)
    both = _pose(resets=1, last_nis=80.0)  # the worst check sets the level; the message lists every one
    assert both.level == ERROR and "reset" in both.message and "NIS" in both.message
    loose = pose_status({**HEALTHY, "last_nis": 20.0}, name="p", hardware_id="t", th=Thresholds(nis_warn=30.0))
    assert loose.level == OK  # the thresholds are parameters


def _hw(**f):
    return hardware_status({"blocks": 500, "status_bits": 0, "late_max_ms": 1.0, **f}, name="hw", hardware_id="t")


def _ctl(**f):
    return controller_status({"mode": "track", **f}, name="c", hardware_id="t")


def test_hardware_and_controller_status_levels():
    assert _hw().level == OK
    assert _hw(blocks=0).level == STALE
    done = _hw(blocks=0, finished=True)
    assert done.level == OK and done.message == "scene finished"
    assert _hw(blocks=0, finished=True, dropped_commands=2).level == WARN
    s = _hw(status_bits=16 | 1)
    assert s.level == WARN and "ADC saturated" in s.message and "clamped" in s.message
    assert _hw(dropped_commands=7).level == WARN and _hw(late_max_ms=45.0).level == WARN
    assert _ctl().level == OK and _ctl(stale_poses=3).level == WARN
    s = _ctl(mode="safe_stop", stop_reason="pose stale for 25 ms")
    assert s.level == ERROR and "pose stale for 25 ms" in s.message


def test_lengths_camera_and_recorder_status_levels():
    from tplat_sensing.diagnostics import actuator_status, camera_status, recorder_status
    from tplat_sensing.flags import DeaHealth

    kw = {"name": "tplat/x: y", "hardware_id": "tplat"}
    ok = actuator_status({"blocks": 500, "lost_blocks": 0, "health_bits": int(DeaHealth.CONVERGING)}, **kw)
    assert (ok.level, ok.message) == (OK, "OK")  # converging after a start is not a fault
    low = actuator_status({"blocks": 500, "health_bits": int(DeaHealth.LOW_EXCITATION | DeaHealth.SATURATED)}, **kw)
    assert low.level == WARN and "injection missing" in low.message and "saturated" in low.message
    assert actuator_status({"blocks": 0}, **kw).level == STALE
    assert actuator_status({"blocks": 400, "lost_blocks": 100}, period_blocks=500, **kw).level == ERROR
    assert camera_status({"frames": 120, "truth": 1000}, **kw).level == OK
    assert camera_status({"frames": 0, "truth": 1000}, **kw).level == STALE
    waiting = camera_status({"frames": 0, "truth": 0}, **kw)
    assert waiting.level == OK and waiting.message == "waiting for ground_truth/state"
    assert recorder_status({"messages": 3000, "topics": 9}, **kw).level == OK
    assert recorder_status({"messages": 0, "topics": 9}, **kw).level == STALE
    assert recorder_status({"messages": 10, "topics": 9, "skipped_topics": 1}, **kw).level == WARN
    assert recorder_status({"messages": 10, "topics": 9, "error": "disk full"}, **kw).level == ERROR

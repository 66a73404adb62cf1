"""Standard diagnostics: each node's health as diagnostic_msgs/DiagnosticStatus levels, without ROS.

The nodes publish ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` once a second
(:mod:`tplat_sensing.ros.diagnostics_pub` converts). Here the figures of one period become
a :class:`Status`: a level, a one-line message naming what is wrong, and key-values. The
levels follow the documented :class:`Thresholds`; the worst check sets the level, and the
message lists every check that is not OK. Any monitoring tool that reads ``/diagnostics``
(rqt_runtime_monitor, Foxglove's diagnostics panel, a diagnostic_aggregator) shows them.

Checks per node:

* sensing (pose stage): the pose is STALE when no update came in the period; P's smallest
  eigenvalue not positive, or not finite: ERROR; below ``min_p_eig_warn``: WARN; the last NIS
  above ``nis_error`` (the EKF's gate, 50): ERROR, above ``nis_warn`` (13.8, chi^2 with 2
  dof at 99.9 %): WARN; a reset in the period: WARN; lost amplifier blocks in the period:
  WARN, above ``lost_error_fraction`` of the period's blocks: ERROR; sample-to-pose latency
  p99 above ``latency_warn_ms`` (20 ms, the controller's stale limit): WARN, above
  ``latency_error_ms``: ERROR; CPU share above ``cpu_warn``: WARN.
* hardware (the amplifiers): no block in the period: STALE; amplifier status bits in the
  period (saturated, clamped, rejected or stale command, injection off): WARN; commands
  dropped by the rate limit: WARN; a block published later than ``late_warn_ms``: WARN;
  CPU share as above.
* controller: mode ``safe_stop``: ERROR (with its reason); poses found stale, unsafe
  commands replaced or switch aborts in the period: WARN.
* lengths (the actuator stage alone): no block in the period: STALE; lost blocks as the
  sensing node's; health bits in the period (low excitation, invalid samples, saturation):
  WARN; CPU as above.
* pose (the pose stage alone, split sensing): as the sensing node's pose status.
* camera: no frame in the period once the ground truth flows: STALE.
* recorder: nothing written in the period once recording: STALE; topics whose type cannot be
  recorded: WARN; a write error: ERROR.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from tplat_sensing.flags import AMP_STATUS_TEXT, DeaHealth

__all__ = ["OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "Thresholds", "Status", "CpuShare", "pose_status",
           "hardware_status", "controller_status", "actuator_status", "camera_status", "recorder_status"]  # fmt: skip

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


@dataclass(frozen=True)
class Thresholds:
    """Where a figure turns a status WARN or ERROR (the module docstring says which check uses which)."""

    min_p_eig_warn: float = 1e-18  # [SI] P nearly singular (EKF2's q_x variance is ~1e-10 m^2 in a healthy run)
    nis_warn: float = 13.8  # chi^2(2) 99.9 %
    nis_error: float = 50.0  # the EKF's gate (EkfConfig.gate): the update was rejected
    lost_error_fraction: float = 0.1  # of the period's blocks
    latency_warn_ms: float = 20.0  # the controller stops safely on a pose older than this
    latency_error_ms: float = 100.0
    cpu_warn: float = 0.9  # of one core
    late_warn_ms: float = 20.0  # a hardware block published this long after its last sample


@dataclass
class Status:
    """One DiagnosticStatus: level, name, message, hardware_id and key-values (strings, as the message has)."""

    name: str
    hardware_id: str
    level: int = OK
    message: str = "OK"
    values: dict[str, str] = field(default_factory=dict)

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES[self.level]


class _Checks:
    def __init__(self) -> None:
        self.level = OK
        self.why: list[str] = []

    def add(self, level: int, why: str) -> None:
        if level > OK:
            self.why.append(why)
            self.level = max(self.level, level)

    def status(self, name: str, hardware_id: str, values: dict[str, Any]) -> Status:
        text = {k: _text(v) for k, v in values.items()}
        return Status(name, hardware_id, self.level, "; ".join(self.why) if self.why else "OK", text)


class CpuShare:
    """The process's CPU time per wall-clock second (of one core) over each diagnostics period."""

    def __init__(self) -> None:
        self.cpu, self.wall = time.process_time(), time.monotonic()

    def __call__(self) -> tuple[float, float]:
        """(CPU share, period [s]) since the last call (or construction)."""
        cpu, wall = time.process_time(), time.monotonic()
        share, period = (cpu - self.cpu) / max(wall - self.wall, 1e-9), wall - self.wall
        self.cpu, self.wall = cpu, wall
        return share, period


def _text(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def pose_status(f: dict[str, Any], *, name: str, hardware_id: str, period_blocks: int | None = None,
                th: Thresholds = Thresholds()) -> Status:  # fmt: skip
    """The sensing node's status for one period.

    ``f``: ``updates`` and ``resets`` and ``lost_blocks`` in the period, ``min_p_eigenvalue``, ``last_nis``,
    optionally ``latency_p99_ms`` and ``cpu_share``; ``period_blocks``: the blocks the period should hold.
    """
    c = _Checks()
    if not f.get("updates"):
        c.add(STALE, "no pose update in the period")
    eig = f.get("min_p_eigenvalue")
    if eig is not None and f.get("updates"):
        if not (isinstance(eig, (int, float)) and math.isfinite(eig) and eig > 0):
            c.add(ERROR, f"P not positive definite (min eig {_text(float(eig))})")
        elif eig < th.min_p_eig_warn:
            c.add(WARN, f"P nearly singular (min eig {eig:.3g})")
    nis = f.get("last_nis")
    if isinstance(nis, (int, float)) and math.isfinite(nis):
        if nis > th.nis_error:
            c.add(ERROR, f"NIS {nis:.1f} above the gate {th.nis_error:g}")
        elif nis > th.nis_warn:
            c.add(WARN, f"NIS {nis:.1f} above {th.nis_warn:g}")
    if f.get("resets"):
        c.add(WARN, f"{f['resets']} estimator reset(s)")
    lost = int(f.get("lost_blocks") or 0)
    if lost:
        frac = lost / max(1, (period_blocks or lost))
        c.add(ERROR if frac > th.lost_error_fraction else WARN, f"{lost} amplifier block(s) lost")
    lat = f.get("latency_p99_ms")
    if isinstance(lat, (int, float)):
        if lat > th.latency_error_ms:
            c.add(ERROR, f"latency p99 {lat:.1f} ms")
        elif lat > th.latency_warn_ms:
            c.add(WARN, f"latency p99 {lat:.1f} ms")
    cpu = f.get("cpu_share")
    if isinstance(cpu, (int, float)) and cpu > th.cpu_warn:
        c.add(WARN, f"CPU {100 * cpu:.0f} % of a core")
    return c.status(name, hardware_id, f)


def hardware_status(f: dict[str, Any], *, name: str, hardware_id: str, th: Thresholds = Thresholds()) -> Status:
    """The hardware node's status for one period: ``blocks``, ``status_bits`` (OR), ``dropped_commands``,
    ``late_max_ms`` and ``cpu_share`` of the period; ``finished``: the scene is over (quiet, not stale)."""
    c = _Checks()
    if not f.get("blocks") and not f.get("finished"):
        c.add(STALE, "no amplifier block in the period")
    bits = int(f.get("status_bits") or 0)
    for bit, what in AMP_STATUS_TEXT.items():
        if bits & bit:
            c.add(WARN, what)
    if f.get("dropped_commands"):
        c.add(WARN, f"{f['dropped_commands']} voltage command(s) dropped (rate limit)")
    late = f.get("late_max_ms")
    if isinstance(late, (int, float)) and late > th.late_warn_ms:
        c.add(WARN, f"a block published {late:.1f} ms late")
    cpu = f.get("cpu_share")
    if isinstance(cpu, (int, float)) and cpu > th.cpu_warn:
        c.add(WARN, f"CPU {100 * cpu:.0f} % of a core")
    status = c.status(name, hardware_id, f)
    if f.get("finished") and not f.get("blocks") and status.level == OK:
        status.message = "scene finished"
    return status


def controller_status(f: dict[str, Any], *, name: str, hardware_id: str) -> Status:
    """The controller node's status: ``mode`` (and ``stop_reason``), and the period's ``stale_poses``,
    ``unsafe_commands_replaced`` and ``switch_aborts``."""
    c = _Checks()
    if f.get("mode") == "safe_stop":
        c.add(ERROR, f"safe stop: {f.get('stop_reason') or 'reason not given'}")
    if f.get("stale_poses"):
        c.add(WARN, f"{f['stale_poses']} stale pose(s)")
    if f.get("unsafe_commands_replaced"):
        c.add(WARN, f"{f['unsafe_commands_replaced']} unsafe command(s) replaced")
    if f.get("switch_aborts"):
        c.add(WARN, f"{f['switch_aborts']} well switch(es) aborted")
    return c.status(name, hardware_id, f)


#: what each DEA health bit means, in the words of the lengths node's status (CONVERGING is not a fault)
DEA_HEALTH_TEXT = {DeaHealth.LOW_EXCITATION: "sensing injection missing or weak (estimates held)",
                   DeaHealth.INVALID_SAMPLES: "NaN/Inf samples skipped", DeaHealth.SATURATED: "amplifier saturated"}  # fmt: skip


def actuator_status(f: dict[str, Any], *, name: str, hardware_id: str, period_blocks: int | None = None,
                    th: Thresholds = Thresholds()) -> Status:  # fmt: skip
    """The lengths node's status for one period: ``blocks``, ``lost_blocks`` and ``health_bits`` (OR over both
    DEAs) in the period, ``cpu_share``."""
    c = _Checks()
    if not f.get("blocks"):
        c.add(STALE, "no amplifier block in the period")
    lost = int(f.get("lost_blocks") or 0)
    if lost:
        frac = lost / max(1, (period_blocks or lost))
        c.add(ERROR if frac > th.lost_error_fraction else WARN, f"{lost} amplifier block(s) lost")
    bits = int(f.get("health_bits") or 0)
    for bit, what in DEA_HEALTH_TEXT.items():
        if bits & bit:
            c.add(WARN, what)
    cpu = f.get("cpu_share")
    if isinstance(cpu, (int, float)) and cpu > th.cpu_warn:
        c.add(WARN, f"CPU {100 * cpu:.0f} % of a core")
    return c.status(name, hardware_id, f)


def camera_status(f: dict[str, Any], *, name: str, hardware_id: str) -> Status:
    """The camera node's status for one period: ``frames`` published and ``truth`` messages received."""
    c = _Checks()
    if f.get("truth") and not f.get("frames"):
        c.add(STALE, "ground truth arrives but no camera frame was published")
    status = c.status(name, hardware_id, f)
    if not f.get("truth") and not f.get("frames"):
        status.message = "waiting for ground_truth/state"
    return status


def recorder_status(f: dict[str, Any], *, name: str, hardware_id: str) -> Status:
    """The recorder's status for one period: ``messages`` written, ``topics`` recorded, ``skipped_topics``
    (types it cannot record), ``error`` (the last write error, if any)."""
    c = _Checks()
    if f.get("error"):
        c.add(ERROR, f"write failed: {f['error']}")
    if f.get("topics") and not f.get("messages"):
        c.add(STALE, "nothing written in the period")
    if f.get("skipped_topics"):
        c.add(WARN, f"{f['skipped_topics']} topic(s) of a type it cannot record")
    return c.status(name, hardware_id, f)

"""Closed-loop control of the T-Platform on its estimated pose: well switching, angle regulation, safe stop.

No ROS: the controller node and the offline closed-loop simulation both drive
:class:`WellController`. Per update (the estimator's rate, 1 kHz) it takes the estimated
alpha and alpha_dot with the estimator's health and returns the DEA voltages.

* **Wells** (:class:`WellMap`): the static equilibria alpha(Delta v) of each 0-V well of the
  full model (4.27), followed by continuation in Delta v (4.29) on the estimator's
  parameters, and the Delta v range over which each well exists. A well's reachable angles
  are its alpha(Delta v) over that range, kept ``WELL_MARGIN_V`` inside its ends, so that
  regulation never empties the well (no uncommanded switch).
* **Regulation** within a well: feed-forward Delta v = alpha^-1(alpha_ref) from the map,
  plus PI feedback on the alpha error with a derivative term on alpha_dot; the PI's
  integrator stops when the command is at the well's Delta v limits (anti-windup).
* **Switching**: to reach the other well the controller applies the Delta v that empties the
  present well (``SWITCH_V``, at most 3 kV), until the estimated alpha has crossed 0 and
  settled in the new well; then it regulates there. No switch after ``SWITCH_TIMEOUT_S``:
  0 V for ``RETRY_PAUSE_S``, then again, at most ``MAX_SWITCH_ATTEMPTS`` times; then it
  aborts switching (reported) and regulates in the well it is in. A monostable robot (one
  0-V well) reports that switching is impossible.
* **Safe stop**: the pose older than ``STALE_S`` (20 ms), an estimator reset, the NIS (averaged
  over ``NIS_TAU_S``) above ``NIS_MAX``, or the alpha variance above ``ALPHA_VAR_MAX``: both DEAs ramp to 0 V
  (``STOP_RAMP_V_PER_S``) and the reason is reported; control resumes when the estimate is
  trusted again for ``RESUME_S``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.models.equilibria import dv_to_u, full_critical_points, full_equilibrium
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]

V_MAX = 3000.0  # [V] the amplifiers' range (VoltageCommand.msg)
WELL_MARGIN_V = 250.0  # [V] regulation stays this far inside a well's Delta v range
SWITCH_V = 3000.0  # [V] |Delta v| applied to leave a well
SWITCH_TIMEOUT_S = 3.0
RETRY_PAUSE_S = 1.0
MAX_SWITCH_ATTEMPTS = 3
SETTLE_S = 0.2  # a switch is achieved when alpha has stayed near the new well's equilibrium this long
ARRIVED_DEG = 3.0  # "near": within this of the map's equilibrium at the applied Delta v
STALE_S = 0.020
NIS_MAX = 30.0  # on the NIS averaged over NIS_TAU_S: one update's NIS (chi^2, 2 dof) is too noisy to stop on
NIS_TAU_S = 0.05
ALPHA_VAR_MAX = math.radians(2.0) ** 2
STOP_RAMP_V_PER_S = 30_000.0  # 3 kV to 0 in 0.1 s
RESUME_S = 0.2
DV_RATE_MAX = 10_000.0  # [V/s] slew limit of the command: a voltage step upsets the RLS (5.3)-(5.4) for a few ms


@dataclass
class Well:
    side: int  # +1 (alpha > 0) or -1
    dv: F64  # Delta v grid where the well exists [V]
    alpha: F64  # its equilibrium alpha there [rad]
    dalpha_ddv: F64 = field(init=False)  # the static gain d alpha / d Delta v on the grid [rad/V]

    def __post_init__(self) -> None:
        self.dalpha_ddv = np.gradient(self.alpha, self.dv) if len(self.dv) > 1 else np.zeros(len(self.dv))

    @property
    def dv_range(self) -> tuple[float, float]:
        return float(self.dv[0]), float(self.dv[-1])

    def usable(self) -> tuple[float, float]:
        """The Delta v range regulation may use: WELL_MARGIN_V inside the ends where the well vanishes."""
        lo, hi = self.dv_range
        lo = lo + (WELL_MARGIN_V if lo > -V_MAX else 0.0)
        hi = hi - (WELL_MARGIN_V if hi < V_MAX else 0.0)
        return lo, hi

    def reachable_alpha(self) -> tuple[float, float]:
        lo, hi = self.usable()
        a = np.interp([lo, hi], self.dv, self.alpha)
        return float(min(a)), float(max(a))

    def feed_forward(self, alpha_ref: float) -> float:
        """Delta v whose equilibrium in this well is alpha_ref (clipped to the usable range)."""
        lo, hi = self.usable()
        sel = (self.dv >= lo) & (self.dv <= hi)
        dv, a = self.dv[sel], self.alpha[sel]
        order = np.argsort(a)
        return float(np.interp(alpha_ref, a[order], dv[order]))

    def alpha_at(self, dv: float) -> float:
        return float(np.interp(dv, self.dv, self.alpha))


class WellMap:
    """alpha(Delta v) of each 0-V well by continuation of (4.27); the controller's model of the statics."""

    def __init__(self, params: TPlatformParams, step_v: float = 50.0) -> None:
        self.params = params
        p = params.to_vector()
        wells = sorted((e for e in full_critical_points(params, 0.0) if e.stable), key=lambda e: e.q[2])
        self.wells: dict[int, Well] = {}
        for w in wells:
            side = 1 if w.q[2] > 0 else -1
            if side in self.wells:
                continue
            pts = {0.0: float(w.q[2])}
            for sign in (1.0, -1.0):
                q = np.asarray(w.q, float)
                dv = 0.0
                while dv < V_MAX - 1e-9:
                    dv = min(dv + step_v, V_MAX)
                    qn, eig, ok = full_equilibrium(p, dv_to_u(sign * dv), q)
                    if not (ok and eig.min() > 0 and qn[2] * side > 0 and abs(qn[2] - q[2]) < math.radians(8.0)):
                        break
                    q = qn
                    pts[sign * dv] = float(qn[2])
            dvs = np.array(sorted(pts))
            self.wells[side] = Well(side, dvs, np.array([pts[d] for d in dvs]))

    @property
    def bistable(self) -> bool:
        return len(self.wells) == 2

    def describe(self) -> dict[str, Any]:
        return {str(s): {"dv_range_v": w.dv_range, "usable_dv_v": w.usable(),
                         "reachable_alpha_deg": [math.degrees(a) for a in w.reachable_alpha()]}
                for s, w in self.wells.items()}  # fmt: skip


def dv_to_voltages(dv: float) -> tuple[float, float]:
    """Delta v (4.29) -> (v_DE1, v_DE2): Delta v > 0 drives DEA 1."""
    dv = float(np.clip(dv, -V_MAX, V_MAX))
    return (dv, 0.0) if dv > 0 else (0.0, -dv)


@dataclass
class Estimate:
    """What the controller is told about the estimator at one update."""

    t: float  # [s] time of the estimate
    alpha: float  # [rad]
    alpha_dot: float  # [rad/s]
    alpha_var: float = 0.0  # [rad^2]
    nis: float = 0.0
    reset: bool = False  # the estimator restarted since the last estimate


@dataclass
class ControllerConfig:
    kp: float = 1.0  # feedback gain, in units of the well's static gain (d Delta v / d alpha)
    ki: float = 4.0  # [1/s] integral rate, same units
    kd: float = 0.0  # [s] derivative on alpha_dot, same units (off: the platform is well damped)


@dataclass
class ControllerState:
    mode: str = "regulate"  # regulate | switch | pause | stopped | aborted
    well: int = 0
    target_well: int = 0
    integral: float = 0.0
    attempts: int = 0
    mode_since: float = 0.0
    settled_since: float | None = None
    dv: float = 0.0
    saturated: bool = False
    stop_reason: str = ""
    trusted_since: float | None = None
    events: list[dict[str, Any]] = field(default_factory=list)


class WellController:
    """Switch wells, regulate alpha, stop safely (see the module docstring)."""

    def __init__(self, params: TPlatformParams, cfg: ControllerConfig | None = None, *, feedback: bool = True) -> None:
        self.map = WellMap(params)
        self.cfg = cfg or ControllerConfig()
        self.feedback = feedback
        self.state = ControllerState()
        self.last_t: float | None = None
        self.switch_impossible = not self.map.bistable
        self.nis_mean = 0.0
        self.started = False  # no safe stop before the first pose: the loop has not started yet

    def _event(self, t: float, kind: str, **info: Any) -> None:
        self.state.events.append({"t": t, "event": kind, **info})

    def _trusted(self, est: Estimate | None, t: float) -> str:
        if est is None or not (math.isfinite(est.alpha) and math.isfinite(est.alpha_dot)):
            return "no valid pose"
        if t - est.t > STALE_S:
            return f"pose stale for {1e3 * (t - est.t):.0f} ms"
        if est.reset:
            return "estimator reset"
        if not self.nis_mean <= NIS_MAX:
            return f"mean NIS {self.nis_mean:.0f} above {NIS_MAX:g}"
        if not est.alpha_var <= ALPHA_VAR_MAX:
            return f"alpha variance {math.degrees(math.sqrt(max(est.alpha_var, 0.0))):.1f} deg above 2 deg"
        return ""

    def update(self, t: float, est: Estimate | None, alpha_ref: float) -> tuple[float, float]:
        """One control step at time t [s] with the latest estimate; returns the DEA voltages [V].

        The command is slew-limited to DV_RATE_MAX (the safe-stop ramp has its own rate).
        """
        prev = self.state.dv
        h = 0.0 if self.last_t is None else max(0.0, t - self.last_t)
        self._step(t, est, alpha_ref, h)
        if self.state.mode != "stopped":
            lim = DV_RATE_MAX * h
            self.state.dv = min(max(self.state.dv, prev - lim), prev + lim)
        return dv_to_voltages(self.state.dv)

    def _step(self, t: float, est: Estimate | None, alpha_ref: float, h: float) -> tuple[float, float]:
        st = self.state
        self.last_t = t
        if est is not None and math.isfinite(est.nis):
            w = min(1.0, h / NIS_TAU_S) if h > 0 else 1.0
            self.nis_mean += w * (est.nis - self.nis_mean)
        why = self._trusted(est, t)
        if why and not self.started:
            st.dv = 0.0
            return dv_to_voltages(0.0)
        self.started = True
        if why:
            st.trusted_since = None
            if st.mode != "stopped":
                st.stop_reason = why
                self._event(t, "safe_stop", reason=why)
                st.mode, st.mode_since = "stopped", t
        elif st.mode == "stopped":
            st.trusted_since = t if st.trusted_since is None else st.trusted_since
            if t - st.trusted_since >= RESUME_S:
                self._event(t, "resume")
                st.mode, st.mode_since, st.integral = "regulate", t, 0.0
        if st.mode == "stopped":  # ramp both DEAs to 0 V
            step = STOP_RAMP_V_PER_S * h
            st.dv = math.copysign(max(0.0, abs(st.dv) - step), st.dv)
            return dv_to_voltages(st.dv)
        assert est is not None
        side_now = 1 if est.alpha > 0 else -1
        target = 1 if alpha_ref > 0 else -1
        if target not in self.map.wells:
            target = side_now if side_now in self.map.wells else next(iter(self.map.wells))
        st.well = side_now
        if st.target_well != target:
            st.target_well = target
            st.attempts = 0
            if st.mode == "aborted":
                st.mode = "regulate"
        if st.mode == "regulate" and side_now != target and not self.switch_impossible:
            st.mode, st.mode_since, st.attempts, st.settled_since = "switch", t, st.attempts + 1, None
            self._event(t, "switch_start", target=target, attempt=st.attempts)
        if st.mode == "switch":
            arrived = abs(est.alpha - self.map.wells[target].alpha_at(st.dv)) < math.radians(ARRIVED_DEG)
            if side_now == target and arrived:
                # crossed alpha = 0 and reached the new well's equilibrium: achieved once that held for SETTLE_S
                st.settled_since = t if st.settled_since is None else st.settled_since
                if t - st.settled_since >= SETTLE_S:
                    self._event(t, "switch_done", well=target, attempts=st.attempts)
                    st.mode, st.mode_since, st.integral = "regulate", t, 0.0
            else:
                st.settled_since = None
            if st.mode == "switch":
                if t - st.mode_since > SWITCH_TIMEOUT_S:
                    st.mode, st.mode_since = "pause", t
                    self._event(t, "switch_timeout", attempt=st.attempts)
                else:
                    # Delta v > 0 drives DEA 1; the well with alpha > 0 is emptied by the sign that moves
                    # its alpha towards 0 (from the map: the side of its Delta v range that ends inside 3 kV)
                    leave = self.map.wells[-target]
                    lo, hi = leave.dv_range
                    sign = 1.0 if hi < V_MAX and (lo <= -V_MAX or hi < -lo) else -1.0
                    st.dv = sign * SWITCH_V
                    return dv_to_voltages(st.dv)
        if st.mode == "pause":
            st.dv = 0.0
            if t - st.mode_since >= RETRY_PAUSE_S:
                if st.attempts >= MAX_SWITCH_ATTEMPTS:
                    st.mode = "aborted"
                    self._event(t, "switch_aborted", attempts=st.attempts, reason="no switch after retries")
                else:
                    st.mode = "regulate"
            return dv_to_voltages(0.0)
        # regulate in the present well (the target one, or the one we are in if switching is off)
        well = self.map.wells.get(side_now) or self.map.wells[target]
        lo_a, hi_a = well.reachable_alpha()
        ref = min(max(alpha_ref if (1 if alpha_ref > 0 else -1) == well.side else well.alpha_at(0.0), lo_a), hi_a)
        ff = well.feed_forward(ref)
        dv = ff
        if self.feedback:
            # static gain of the well at the reference: d Delta v / d alpha (the PI acts in volts)
            g = float(np.interp(ff, well.dv, well.dalpha_ddv))
            g = g if abs(g) > 1e-9 else 1e-9
            err = ref - est.alpha
            scale = 1.0 / g
            cand_int = st.integral + err * h
            dv_c = ff + scale * (self.cfg.kp * err + self.cfg.ki * cand_int - self.cfg.kd * est.alpha_dot)
            lo, hi = well.usable()
            st.saturated = not (lo <= dv_c <= hi)
            if not st.saturated:
                st.integral = cand_int  # anti-windup: integrate only while the command is inside the limits
            dv = min(max(dv_c, lo), hi)
        st.dv = dv
        return dv_to_voltages(dv)

    def status(self) -> dict[str, Any]:
        st = self.state
        return {"mode": st.mode, "well": st.well, "target_well": st.target_well, "dv_v": st.dv,
                "saturated": st.saturated, "stop_reason": st.stop_reason, "attempts": st.attempts,
                "switch_impossible": self.switch_impossible}  # fmt: skip

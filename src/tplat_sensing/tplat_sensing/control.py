"""Closed-loop control of the T-Platform on its estimated pose: well switching, angle regulation, safe stop.

No ROS: the controller node and the offline closed-loop simulation both drive
:class:`WellController`. Per update (the estimator's rate, 1 kHz) it takes the estimated
alpha and alpha_dot with the estimator's health and returns the DEA voltages.

* **Wells** (:class:`WellMap`): the static equilibria alpha(Delta v) of each 0-V well of the
  full model (4.27), followed by continuation in Delta v (4.29) on the estimator's
  parameters, and the Delta v range over which each well exists. A well's reachable angles
  are its alpha(Delta v) over that range, kept ``WELL_MARGIN_V`` inside its ends, so that
  regulation never empties the well (no uncommanded switch).
* **Measured statics** (:class:`~tplat_sensing.well_statics.WellStatics`, the calibration's ``statics``
  section): alpha(Delta v) of each well as the camera saw it on the calibration bag
  (:func:`tplat_sensing.well_statics.fit_well_statics`). Where the
  calibration has them, a well's feed-forward, static gain and reachable angles come from the
  measurement, over the part of the model's usable range that the measurement covers; the model
  keeps deciding where the well ends. A well that only the measurement has (the calibrated model lost it:
  monostable at 0 V on a bistable robot) enters the map with its measured range as the usable one and
  its angle guard (``source`` ``camera_only``). On the realistic rig the model's statics are off (BCM against
  the elastica backbone, no hysteresis: 0-V well 15.4 deg against 19.6, half the gain), and the
  measured map is what the platform does.
* **Angle guard** beyond the usable range: the hysteresis moves the Delta v at which a well ends by
  more than a kV (the reference robot on the realistic rig left its positive well from 2533 V when it
  had no history, from 1290 V after a cycle), the angle it leaves from by less than 1 deg (15.6
  against 14.8 deg, 1 s before). So the guard is an angle: ``GUARD_MARGIN_DEG`` inside the most
  cautious measured leave angle. The well's reachable angles end there on the leaving side (the
  reference is clipped to it), and on that side regulation may go beyond the usable range, up to the
  furthest Delta v the platform was measured to leave from; only if alpha passes the guard does the
  extra Delta v shrink, continuously, to 0 at the leave angle. (Until stop 25 the extra shrank to 0
  over the last 1 deg *before* the guard while the reachable angles went on past it: a robot whose
  platform, without history, needs more than the usable Delta v to reach the guard sat there, short
  of a reference it could not reach, 1.7 deg off on ``track_sine``.)
* **Regulation** within a well: feed-forward Delta v = alpha^-1(alpha_ref) from the map,
  plus PI feedback on the alpha error with a derivative term on alpha_dot; the PI's
  integrator stops when the command is at the well's Delta v limits (anti-windup).
* **Switching**: to reach the other well the controller applies the Delta v that empties the
  present well (``SWITCH_V``, at most 3 kV) until the estimated alpha has crossed 0 and is
  ``CAPTURE_FRACTION`` of the way to the reference; then it captures: it regulates on the
  reference in the new well (mode ``capture``), and the switch is achieved once alpha has
  stayed within ``ARRIVED_DEG`` of the reference for ``SETTLE_S`` (open loop: of the map's
  equilibrium), or has stayed in the new well for ``CAPTURE_MAX_S``. An attempt runs for at least
  ``SWITCH_TIMEOUT_S`` and goes on while it makes progress: it times out once alpha has not moved
  ``SWITCH_PROGRESS_DEG`` further towards the target well for ``SWITCH_STALL_S``, or after
  ``SWITCH_MAX_S`` (a robot whose well ends just inside 3 kV creeps past the saddle-node for
  seconds: robot 90 of the control study needs 4.2 s at 3 kV, 2850 V being its limit). Then
  0 V for ``RETRY_PAUSE_S``, and again, at most ``MAX_SWITCH_ATTEMPTS`` times; then it
  aborts switching (reported) and regulates in the well it is in. A monostable robot (one
  0-V well) reports that switching is impossible. Found in a well its map lacks (a calibrated map
  that is monostable on a bistable robot, after a push that flipped it), the controller reports
  ``unmapped_well`` and tries the way back as a switch, with the Delta v that empties that well;
  if that is aborted it holds 0 V there (it has no map of that well to regulate on).
* **Safe stop**: the pose older than ``STALE_S`` (20 ms), an estimator reset, the NIS (each clipped at
  ``NIS_CLIP``, averaged over ``NIS_TAU_S``) above ``NIS_MAX``, or the alpha variance above ``ALPHA_VAR_MAX``
  for ``ALPHA_VAR_HOLD_S``: both DEAs ramp to 0 V (``STOP_RAMP_V_PER_S``) and the reason is reported;
  control resumes when the estimate is trusted again for ``RESUME_S``. It starts at the first trusted estimate once its mean NIS has
  seen ``NIS_TAU_S`` of estimates (0 V and mode ``waiting`` until then; an estimator converging from
  its start state does not count as a safe stop).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.models.equilibria import dv_to_u, full_critical_points, full_equilibrium
from tplat_sensing.params import TPlatformParams
from tplat_sensing.well_statics import STATICS_MIN_SPAN_V, V_MAX, WellStatics

if TYPE_CHECKING:
    from tplat_sensing.calibration import Calibration

F64 = NDArray[np.float64]

WELL_MARGIN_V = 250.0  # [V] regulation stays this far inside a well's Delta v range
GUARD_MARGIN_DEG = 0.5  # the guard angle lies this far inside the most cautious measured leave angle
SWITCH_V = 3000.0  # [V] |Delta v| applied to leave a well
SWITCH_TIMEOUT_S = 3.0  # an attempt runs at least this long ...
SWITCH_STALL_S = 1.0  # ... and then until alpha has made no progress towards the target well for this long
SWITCH_PROGRESS_DEG = 0.25  # progress: alpha this much further towards the target well than its best so far
SWITCH_MAX_S = 12.0  # ... or at most this long
RETRY_PAUSE_S = 1.0
MAX_SWITCH_ATTEMPTS = 3
SETTLE_S = 0.2  # a switch is achieved when alpha has stayed near the reference in the new well this long
ARRIVED_DEG = 0.5  # "near": within this of the reference
# the switching voltage goes off once alpha has crossed 0 and gone this fraction of the way to the reference
CAPTURE_FRACTION = 0.5
CAPTURE_MAX_S = 1.5  # a capture that has stayed in the new well this long is achieved, settled or not
CONTROL_RATE_HZ = 200.0  # controller ticks per second: at each, it acts on the newest estimate (node and simulation)
STALE_S = 0.020
NIS_MAX = 60.0  # on the NIS averaged over NIS_TAU_S (one update's NIS, chi^2 with 2 dof, is too noisy to stop on)
#: The mean's time constant and each update's clip. A push that flips the platform makes the gate reject
#: updates for some 20-50 ms until the filter re-acquires: with 50 ms and no clip that burst stopped the loop
#: on robots 7 and 18 of the control study (mean NIS 78 and 138), in the middle of the flip it was about to
#: answer. With 0.2 s and each NIS at most 200 (4x the EKF's gate, as its own divergence test clips at 10x)
#: their peaks are 34 and 34. An estimator whose every update is rejected still stops the loop within 70 ms,
#: one whose NIS stays at 100 within 0.2 s.
NIS_TAU_S = 0.2
NIS_CLIP = 200.0
ALPHA_VAR_MAX = math.radians(2.0) ** 2
#: ... for this long: the filter's re-acquisition after a burst of rejections inflates P on purpose for a few
#: updates (robot 18 of the control study: 2.2 deg for 5 ms in a flip), a filter that has lost the pose keeps
#: it high (robot 12: 4.7 deg for the 6.3 s to the scene's end)
ALPHA_VAR_HOLD_S = 0.05
STOP_RAMP_V_PER_S = 30_000.0  # 3 kV to 0 in 0.1 s
RESUME_S = 0.2
DV_RATE_MAX = 20_000.0  # [V/s] slew limit of each DEA (controller and, in the control scenes, the amplifier)


@dataclass
class Well:
    side: int  # +1 (alpha > 0) or -1
    dv: F64  # Delta v grid where the well exists (model) or was measured [V]
    alpha: F64  # its equilibrium alpha there [rad]
    exists: tuple[float, float] | None = None  # the model's Delta v range of the well, where dv is measured
    limits: tuple[float, float] | None = None  # the usable Delta v range, where dv is measured
    source: str = "model"  # model | camera (a calibration's measured statics) | camera_only (no model well)
    guard: tuple[float, float] | None = None  # (guard angle [rad], the leaving-side Delta v limit beyond usable [V])
    dalpha_ddv: F64 = field(init=False)  # the static gain d alpha / d Delta v on the grid [rad/V]
    _ff: tuple[F64, F64] | None = field(default=None, init=False, repr=False)
    _reach: tuple[float, float] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.dalpha_ddv = np.gradient(self.alpha, self.dv) if len(self.dv) > 1 else np.zeros(len(self.dv))

    @property
    def dv_range(self) -> tuple[float, float]:
        """The Delta v range where the well exists (the model's: a measurement does not see its ends)."""
        return self.exists if self.exists is not None else (float(self.dv[0]), float(self.dv[-1]))

    def usable(self) -> tuple[float, float]:
        """The Delta v range regulation may use: WELL_MARGIN_V inside the ends where the well vanishes."""
        if self.limits is not None:
            return self.limits
        lo, hi = self.dv_range
        lo = lo + (WELL_MARGIN_V if lo > -V_MAX else 0.0)
        hi = hi - (WELL_MARGIN_V if hi < V_MAX else 0.0)
        return lo, hi

    def reachable_alpha(self) -> tuple[float, float]:
        """The angles regulation holds: the map's over the usable range, and with a guard, from the guard
        angle on the leaving side (the map's angles beyond it lie on another branch of the hysteresis)."""
        if self._reach is None:
            lo, hi = self.usable()
            a = np.interp([lo, hi], self.dv, self.alpha)
            lo_a, hi_a = float(min(a)), float(max(a))
            if self.guard is not None:
                if self.side > 0:
                    lo_a = min(max(lo_a, self.guard[0]), hi_a)
                else:
                    hi_a = max(min(hi_a, self.guard[0]), lo_a)
            self._reach = (lo_a, hi_a)
        return self._reach

    def feed_forward(self, alpha_ref: float) -> float:
        """Delta v whose equilibrium in this well is alpha_ref (clipped to the usable range)."""
        if self._ff is None:  # the inverse map over the usable range, sorted by alpha (built once)
            lo, hi = self.usable()
            sel = (self.dv >= lo) & (self.dv <= hi)
            order = np.argsort(self.alpha[sel])
            self._ff = (self.alpha[sel][order], self.dv[sel][order])
        return float(np.interp(alpha_ref, *self._ff))

    def alpha_at(self, dv: float) -> float:
        return float(np.interp(dv, self.dv, self.alpha))


class WellMap:
    """alpha(Delta v) of each 0-V well by continuation of (4.27); the controller's model of the statics.

    ``statics`` (measured, :class:`WellStatics`): a well the model and the measurement both have takes
    the measured alpha(Delta v) over the part of the model's usable range that the measurement covers
    (at least ``STATICS_MIN_SPAN_V`` of it, else the model's well stays). A well that only the
    measurement has (a calibrated model that is monostable at 0 V on a bistable robot) enters with its
    measured range as its usable one and its angle guard (source ``camera_only``).
    """

    def __init__(self, params: TPlatformParams, step_v: float = 50.0, statics: WellStatics | None = None) -> None:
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
        if statics is not None:
            for side in sorted(statics.wells):
                leave = statics.leave.get(side)
                if side in self.wells:
                    self.wells[side] = _measured_well(self.wells[side], *statics.wells[side], leave)
                else:  # a well only the measurement has (the calibrated model lost it): its measured range
                    self.wells[side] = _camera_only_well(side, *statics.wells[side], leave)

    @property
    def bistable(self) -> bool:
        return len(self.wells) == 2

    def describe(self) -> dict[str, Any]:
        return {str(s): {"dv_range_v": w.dv_range, "usable_dv_v": w.usable(), "statics": w.source,
                         "reachable_alpha_deg": [math.degrees(a) for a in w.reachable_alpha()]}
                for s, w in self.wells.items()}  # fmt: skip


def _measured_well(model: Well, dv: tuple[float, ...], alpha: tuple[float, ...],
                   leave: tuple[float, float] | None = None) -> Well:  # fmt: skip
    """The model's well with the measured alpha(Delta v) over the part of its usable range the measurement covers."""
    g, a = np.asarray(dv, float), np.asarray(alpha, float)
    lo, hi = max(model.usable()[0], float(g[0])), min(model.usable()[1], float(g[-1]))
    sel = (g >= lo - 1e-9) & (g <= hi + 1e-9)
    if hi - lo < STATICS_MIN_SPAN_V or sel.sum() < 3:
        return model
    return Well(model.side, g[sel], a[sel], exists=model.dv_range, limits=(lo, hi), source="camera",
                guard=_guard(model.side, leave))  # fmt: skip


def _camera_only_well(side: int, dv: tuple[float, ...], alpha: tuple[float, ...],
                      leave: tuple[float, float] | None = None) -> Well:  # fmt: skip
    """A well the model lacks, from its measured alpha(Delta v) alone: usable over the measured range (which
    ``fit_well_statics`` ends at the nearest Delta v the platform left from), guarded like a measured well."""
    g, a = np.asarray(dv, float), np.asarray(alpha, float)
    return Well(side, g, a, limits=(float(g[0]), float(g[-1])), source="camera_only", guard=_guard(side, leave))


def _guard(side: int, leave: tuple[float, float] | None) -> tuple[float, float] | None:
    """A measured well's angle guard from its leave pair (the most cautious leave angle, the furthest leave
    Delta v): beyond the usable range only while alpha stays GUARD_MARGIN_DEG inside that angle."""
    if leave is None:
        return None
    angle, v_far = leave
    return angle + side * math.radians(GUARD_MARGIN_DEG), v_far


def dv_to_voltages(dv: float) -> tuple[float, float]:
    """Delta v (4.29) -> (v_DE1, v_DE2): Delta v > 0 drives DEA 1."""
    dv = float(np.clip(dv, -V_MAX, V_MAX))
    return (dv, 0.0) if dv > 0 else (0.0, -dv)


def safe_voltages(v: tuple[float, float]) -> tuple[float, float]:
    """A command as it may leave the controller node: finite and within 0..3 kV (NaN/Inf -> 0 V)."""
    return tuple(min(max(x, 0.0), V_MAX) if math.isfinite(x) else 0.0 for x in v)  # type: ignore[return-value]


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
    kp: float = 3.0  # feedback gain, in units of the well's static gain (d Delta v / d alpha)
    ki: float = 8.0  # [1/s] integral rate, same units
    kd: float = 0.0  # [s] derivative on alpha_dot, same units (off: the platform is well damped)


@dataclass
class ControllerState:
    mode: str = "regulate"  # regulate | switch | capture | pause | stopped | aborted
    well: int = 0
    target_well: int = 0
    integral: float = 0.0
    attempts: int = 0
    mode_since: float = 0.0
    settled_since: float | None = None
    captured_since: float | None = None
    switch_best: float = 0.0  # [rad] the furthest alpha has come towards the target well (alpha * target) ...
    progress_since: float = 0.0  # ... and when it last got SWITCH_PROGRESS_DEG further
    unmapped_reported: bool = False  # the platform is in a well the map lacks, and that was reported
    dv: float = 0.0  # the Delta v the controller asks for [V]
    v: tuple[float, float] = (0.0, 0.0)  # the DEA voltages applied (slew-limited) [V]
    saturated: bool = False
    stop_reason: str = ""
    trusted_since: float | None = None
    events: list[dict[str, Any]] = field(default_factory=list)


class WellController:
    """Switch wells, regulate alpha, stop safely (see the module docstring)."""

    def __init__(self, params: TPlatformParams, cfg: ControllerConfig | None = None, *, feedback: bool = True,
                 statics: WellStatics | None = None) -> None:  # fmt: skip
        self.map = WellMap(params, statics=statics)
        self.cfg = cfg or ControllerConfig()
        self.feedback = feedback
        self.state = ControllerState()
        self.last_t: float | None = None
        self.switch_impossible = not self.map.bistable
        self.nis_mean = 0.0
        self.var_high_since: float | None = None  # since when the alpha variance has been above ALPHA_VAR_MAX
        self.started = False  # no safe stop before the first trusted estimate after NIS_TAU_S: the loop has not started
        self.first_estimate_t: float | None = None

    @classmethod
    def for_calibration(cls, calibration: Calibration, nominal: TPlatformParams, cfg: ControllerConfig | None = None,
                        *, feedback: bool = True) -> WellController:  # fmt: skip
        """The controller of a calibrated robot, as the node and ``tplat control sim`` build it: the statics of
        the calibrated model with the identified dynamics (with the nominal l_cr the reference robot's model has
        one 0-V well only), and the calibration's measured statics where it has them."""
        return cls(calibration.apply_to(nominal, use_dynamics=True), cfg, feedback=feedback,
                   statics=calibration.statics)  # fmt: skip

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
        if not math.isfinite(est.alpha_var):
            return "alpha variance not finite"
        if est.alpha_var > ALPHA_VAR_MAX:
            self.var_high_since = t if self.var_high_since is None else self.var_high_since
            if t - self.var_high_since >= ALPHA_VAR_HOLD_S:
                return (f"alpha variance {math.degrees(math.sqrt(est.alpha_var)):.1f} deg above "
                        f"{math.degrees(math.sqrt(ALPHA_VAR_MAX)):g} deg for {1e3 * (t - self.var_high_since):.0f} ms")  # fmt: skip
        else:
            self.var_high_since = None
        return ""

    def update(self, t: float, est: Estimate | None, alpha_ref: float) -> tuple[float, float]:
        """One control step at time t [s] with the latest estimate; returns the DEA voltages [V].

        Each DEA's voltage is slew-limited to DV_RATE_MAX, both at once (a move from one DEA to
        the other ramps one down while the other ramps up); the safe stop ramps at STOP_RAMP_V_PER_S.
        """
        h = 0.0 if self.last_t is None else max(0.0, t - self.last_t)
        self._step(t, est, alpha_ref, h)
        st = self.state
        lim = (STOP_RAMP_V_PER_S if st.mode == "stopped" else DV_RATE_MAX) * h
        st.v = tuple(min(max(target, prev - lim), prev + lim)
                     for target, prev in zip(dv_to_voltages(st.dv), st.v, strict=True))  # type: ignore[assignment]  # fmt: skip
        return st.v

    def _step(self, t: float, est: Estimate | None, alpha_ref: float, h: float) -> tuple[float, float]:
        st = self.state
        self.last_t = t
        if est is not None and math.isfinite(est.nis):
            w = min(1.0, h / NIS_TAU_S) if h > 0 else 1.0
            self.nis_mean += w * (min(est.nis, NIS_CLIP) - self.nis_mean)
        why = self._trusted(est, t)
        if not self.started:
            # the loop starts at the first trusted estimate once its mean NIS has seen NIS_TAU_S of estimates
            # (an estimator converging from its start state is not a reason to stop: it has not begun). Only
            # the first estimate's time counts, so gaps in the poses under load do not delay the start
            if est is not None and self.first_estimate_t is None:
                self.first_estimate_t = t
            if why or self.first_estimate_t is None or t - self.first_estimate_t < NIS_TAU_S:
                st.dv = 0.0
                return dv_to_voltages(0.0)
            self.started = True
            self._event(t, "start")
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
        if st.mode == "stopped":  # both DEAs to 0 V (update() ramps them)
            st.dv = 0.0
            return dv_to_voltages(0.0)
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
        unmapped = side_now not in self.map.wells  # in a well the map lacks (a monostable map, a flipping push)
        if unmapped and not st.unmapped_reported:
            self._event(t, "unmapped_well", side=side_now)
        st.unmapped_reported = unmapped
        # switching between wells needs a bistable map; the way back from a well the map lacks is always tried
        if st.mode == "regulate" and side_now != target and (unmapped or not self.switch_impossible):
            st.mode, st.mode_since, st.attempts, st.settled_since = "switch", t, st.attempts + 1, None
            st.switch_best, st.progress_since = est.alpha * target, t
            self._event(t, "switch_start", target=target, attempt=st.attempts)
        if st.mode == "capture" and side_now != target:
            # fell back before it settled: switch again (same attempt, same timeout)
            st.mode, st.settled_since, st.captured_since = "switch", None, None
        if st.mode == "switch":
            ref_new = self._reference_in(self.map.wells[target], alpha_ref)
            if side_now == target and abs(est.alpha) >= CAPTURE_FRACTION * abs(ref_new):
                st.mode, st.integral, st.settled_since, st.captured_since = "capture", 0.0, None, None
            elif self._switch_stalled(t, est.alpha * target):
                self._event(t, "switch_timeout", attempt=st.attempts, after_s=round(t - st.mode_since, 4))
                st.mode, st.mode_since = "pause", t
            else:
                st.dv = self._leave_sign(-target) * SWITCH_V
                return dv_to_voltages(st.dv)
        if st.mode == "capture":
            # regulating in the new well already; achieved once alpha has settled where the loop aims (the
            # reference; open loop: the map's equilibrium at the applied Delta v), or after CAPTURE_MAX_S in it
            well = self.map.wells[target]
            goal = self._reference_in(well, alpha_ref) if self.feedback else well.alpha_at(st.v[0] - st.v[1])
            if abs(est.alpha - goal) < math.radians(ARRIVED_DEG):
                st.settled_since = t if st.settled_since is None else st.settled_since
            else:
                st.settled_since = None
            st.captured_since = t if st.captured_since is None else st.captured_since
            settled = st.settled_since is not None and t - st.settled_since >= SETTLE_S
            if settled or t - st.captured_since >= CAPTURE_MAX_S:
                self._event(t, "switch_done", well=target, attempts=st.attempts, settled=settled)
                st.mode, st.mode_since, st.captured_since = "regulate", t, None
        if st.mode == "pause":
            st.dv = 0.0
            if t - st.mode_since >= RETRY_PAUSE_S:
                if st.attempts >= MAX_SWITCH_ATTEMPTS:
                    st.mode = "aborted"
                    self._event(t, "switch_aborted", attempts=st.attempts, reason="no switch after retries")
                else:
                    st.mode = "regulate"
            return dv_to_voltages(0.0)
        if unmapped:  # no map of this well to regulate on (the way back has timed out or aborted): hold 0 V
            st.dv = 0.0
            return dv_to_voltages(0.0)
        # regulate in the present well
        well = self.map.wells[side_now]
        ref = self._reference_in(well, alpha_ref)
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
            lo, hi = self._limits(well, est.alpha)
            st.saturated = not (lo <= dv_c <= hi)
            # anti-windup: integrate while the command is inside the limits, or when the error drives it back in
            inward = (dv_c > hi and scale * err < 0) or (dv_c < lo and scale * err > 0)
            if not st.saturated or inward:
                st.integral = cand_int
            dv = min(max(dv_c, lo), hi)
        st.dv = dv
        return dv_to_voltages(dv)

    def _limits(self, well: Well, alpha: float) -> tuple[float, float]:
        """The Delta v range of regulation: the usable one, and on the side that empties the well up to the
        furthest Delta v the platform was measured to leave from, while alpha is at the guard angle or inside;
        past the guard that extra shrinks linearly to 0 at the leave angle (a continuous limit, no chatter)."""
        lo, hi = well.usable()
        if well.guard is None:
            return lo, hi
        angle, v_far = well.guard
        # all of it at the guard angle and inside it; shrinking to 0 at the leave angle, GUARD_MARGIN_DEG past it
        inside = min(max(well.side * (alpha - angle) / math.radians(GUARD_MARGIN_DEG) + 1.0, 0.0), 1.0)
        if self._leave_sign(well.side) > 0:
            return lo, max(hi, hi + inside * (min(v_far, V_MAX) - hi))
        return min(lo, lo + inside * (max(v_far, -V_MAX) - lo)), hi

    def _leave_sign(self, side: int) -> float:
        """The sign of Delta v that empties the well on ``side``: from the map, the end of its Delta v range
        that lies inside 3 kV; for a well the map lacks or has from the camera only, ``side`` itself (Delta v > 0
        drives DEA 1, which pulls alpha negative: so it is on every robot of the control study's draw, and so
        ``fit_well_statics`` measures the leaving side)."""
        leave = self.map.wells.get(side)
        if leave is None or leave.source == "camera_only":  # the measurement left it that way (fit_well_statics)
            return float(side)
        lo, hi = leave.dv_range
        return 1.0 if hi < V_MAX and (lo <= -V_MAX or hi < -lo) else -1.0

    def _switch_stalled(self, t: float, toward: float) -> bool:
        """Has the switching attempt stopped making progress? ``toward``: alpha * target well (rising as it goes)."""
        st = self.state
        if toward >= st.switch_best + math.radians(SWITCH_PROGRESS_DEG):
            st.switch_best, st.progress_since = toward, t
        elapsed = t - st.mode_since
        return elapsed > SWITCH_MAX_S or (elapsed > SWITCH_TIMEOUT_S and t - st.progress_since > SWITCH_STALL_S)

    @staticmethod
    def _reference_in(well: Well, alpha_ref: float) -> float:
        """The reference as regulation in ``well`` uses it: clipped to the reachable range; the 0-V
        equilibrium if the reference lies in the other well."""
        lo_a, hi_a = well.reachable_alpha()
        return min(max(alpha_ref if (1 if alpha_ref > 0 else -1) == well.side else well.alpha_at(0.0), lo_a), hi_a)

    def status(self) -> dict[str, Any]:
        st = self.state
        return {"mode": st.mode, "well": st.well, "target_well": st.target_well, "dv_v": st.v[0] - st.v[1],
                "saturated": st.saturated, "stop_reason": st.stop_reason, "attempts": st.attempts,
                "switch_impossible": self.switch_impossible}  # fmt: skip


# ---- reference programs (the control scenes' references; the plant side adds their pushes) ----------


@dataclass(frozen=True)
class ControlScene:
    name: str
    duration: float
    # reference: list of (t_start, well side, fraction of the well's reachable alpha range, or None for a sine)
    segments: tuple[tuple[float, int, float], ...]
    pushes: tuple[dict[str, float], ...] = ()
    sine: tuple[float, float] | None = None  # (amplitude fraction, frequency) in the first segment's well


CONTROL_SCENES = {
    "track_steps": ControlScene(
        "track_steps",
        24.0,
        (
            (0.0, -1, 0.5),
            (3.0, -1, 0.2),
            (6.0, -1, 0.8),
            (9.0, 1, 0.5),
            (13.0, 1, 0.8),
            (16.0, 1, 0.2),
            (19.0, -1, 0.5),
        ),
    ),  # fmt: skip
    "track_sine": ControlScene("track_sine", 15.0, ((0.0, 1, 0.5),), sine=(0.35, 0.2)),
    "hold_under_push": ControlScene(
        "hold_under_push",
        16.0,
        ((0.0, 1, 0.5),),
        pushes=(
            {"start": 3.0, "duration": 1.0, "force_x": 0.03},
            {"start": 6.0, "duration": 1.0, "force_x": -0.03},
            {"start": 9.0, "duration": 1.5, "force_x": 0.2},
        ),
    ),  # fmt: skip
}
SUB_SWITCHING_PUSHES = 2  # in hold_under_push: the first two pushes must not flip it


class Reference:
    """alpha_ref(t) of a control scene on one robot's well map."""

    def __init__(self, scene: ControlScene, ctrl: WellController) -> None:
        self.scene = scene
        self.ranges = {s: w.reachable_alpha() for s, w in ctrl.map.wells.items()}
        self.fallback = next(iter(self.ranges))

    def _alpha(self, side: int, frac: float) -> float:
        lo, hi = self.ranges.get(side) or self.ranges[self.fallback]
        return lo + frac * (hi - lo)

    def __call__(self, t: float) -> float:
        seg = [s for s in self.scene.segments if s[0] <= t][-1]
        a = self._alpha(seg[1], seg[2])
        if self.scene.sine is not None:
            lo, hi = self.ranges.get(seg[1]) or self.ranges[self.fallback]
            a += self.scene.sine[0] * (hi - lo) * math.sin(2 * math.pi * self.scene.sine[1] * t)
        return a


# ---- the loop as the controller node runs it -----------------------------------------------------


def yaw_of(orientation: Any) -> float:
    """alpha [rad] of a flattened quaternion (x, y, z, w) that rotates about z only (REP 103: alpha is the yaw)."""
    return 2.0 * math.atan2(float(orientation[2]), float(orientation[3]))


def estimate_from_odometry(m: dict[str, Any], t0_ns: int, nis: float = 0.0, reset: bool = False) -> Estimate:
    """An :class:`Estimate` from a decoded nav_msgs/Odometry (flattened as :mod:`tplat_sensing.bag.cdr`
    lays it out): alpha is the yaw about z (REP 103), alpha_dot the angular z rate, the variance the
    pose covariance's yaw entry. ``t0_ns``: the stamp the loop counts its time from."""
    o = m["orientation"]
    return Estimate(t=(int(m["header"]["stamp_ns"]) - t0_ns) / 1e9, alpha=yaw_of(o),
                    alpha_dot=float(m["angular"][2]), alpha_var=float(m["pose_covariance"][35]),
                    nis=nis if math.isfinite(nis) else 0.0, reset=reset)  # fmt: skip


class CameraRate:
    """Estimates from camera frames (the ``camera`` controller): alpha_dot by finite differences."""

    def __init__(self) -> None:
        self.prev: tuple[float, float] | None = None

    def __call__(self, t_capture: float, alpha: float, t_arrival: float) -> Estimate:
        """The frame captured at ``t_capture`` [s] that arrived at ``t_arrival`` (its age counts from there)."""
        rate = 0.0 if self.prev is None else (alpha - self.prev[1]) / max(t_capture - self.prev[0], 1e-6)
        self.prev = (t_capture, alpha)
        return Estimate(t=t_arrival, alpha=alpha, alpha_dot=rate)


class ControlLoop:
    """One controller update per estimate, and a watchdog between estimates.

    The controller node and ``tplat control sim`` both drive this, so that the live loop's commands
    equal the offline loop's on the same estimates. Time is in seconds from the first estimate
    (``t0``) the loop received; the reference program runs on that clock.
    """

    def __init__(self, ctrl: WellController, reference: Callable[[float], float]) -> None:
        self.ctrl, self.reference = ctrl, reference
        self.last: Estimate | None = None
        self.voltages: tuple[float, float] = (0.0, 0.0)
        self.alpha_ref = math.nan
        self.updates = 0

    def on_estimate(self, est: Estimate, t: float | None = None) -> tuple[float, float]:
        """The command answering ``est`` (at ``t``, default the estimate's own time)."""
        self.last = est
        return self._update(est.t if t is None else t)

    def on_watchdog(self, t: float) -> tuple[float, float] | None:
        """At time ``t`` with no new estimate: a command only when the last one is stale (safe stop ramp)."""
        if self.last is None or t - self.last.t <= STALE_S:
            return None
        return self._update(t)

    def _update(self, t: float) -> tuple[float, float]:
        self.alpha_ref = self.reference(t)
        self.voltages = self.ctrl.update(t, self.last, self.alpha_ref)
        self.updates += 1
        return self.voltages

    def state_fields(self) -> dict[str, Any]:
        """tplat_msgs/ControllerState fields (without the header) of the last update."""
        c, st = self.ctrl, self.ctrl.state
        well = c.map.wells.get(st.well) or (c.map.wells.get(st.target_well) if st.target_well else None)
        ref = c._reference_in(well, self.alpha_ref) if well is not None and math.isfinite(self.alpha_ref) else math.nan
        err = ref - self.last.alpha if self.last is not None else math.nan
        return {"mode": st.mode if c.started else "waiting", "well": st.well, "target_well": st.target_well,
                "alpha_reference": ref, "alpha_error": err, "delta_v": st.v[0] - st.v[1], "saturated": st.saturated,
                "switch_impossible": c.switch_impossible, "attempts": st.attempts,
                "stop_reason": st.stop_reason}  # fmt: skip

"""Calibration of the system-level stage on a calibration bag (thesis sec. 4.3.3, 5.2.3-5.2.4).

* :func:`identify_dynamics`: the dynamic parameters that matter, from the tracked
  pose trajectory. tau_y from the reduced model's vertical coupling (4.21), which
  is linear in tau_y: q_y = nu^T Gamma(tau_y) nu + tau_y l_b/(E A) - b/2 (1 - cos
  alpha). l_cr1, l_cr2 and d_alpha by multiple shooting of the full model (4.19):
  short open-loop segments start at the camera's state and follow the recorded
  actuation voltages. The segment error at the camera frames is minimised by
  least squares. A long open-loop run would not do: the bistable model switches
  wells at the wrong moment under a small mismatch, and the error surface is flat
  or jumps.
* :func:`tune_noise`: diagonal S_f, S_h (5.5) by Nelder-Mead in log10 space. Cost:
  the squared pose error against the camera, per DoF relative to its target
  (0.25 mm, 0.1 mm, 0.3 deg), plus a weak term (log(mean NIS / 2))^2. The pose
  error depends only on the ratio of S_f to S_h. The NIS term fixes their absolute
  scale, which the gate needs. A second run starts from the reference calibrations'
  values (:data:`NOISE_STARTS`) where one of them beats the first run's optimum.

The real rig has no ground truth; like the thesis, everything here uses the
camera only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.estimators.identifiability import identifiability
from tplat_sensing.estimators.pose import EkfConfig, PoseEstimator, pose_errors
from tplat_sensing.jit import njit
from tplat_sensing.models.kernels import kernels
from tplat_sensing.models.stiff import STATE_SCALE, sdirk3_step
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]

POSE_TARGETS = {"q_x_mm": 0.25, "q_y_mm": 0.1, "alpha_deg": 0.3}  # issue targets: the cost's scale per DoF
#: the weight of the consistency term nis_weight log(mean NIS / 2)^2 in the tuning's cost. The camera terms alone
#: overfit the calibration bag: on the elastica reference robot a weight of 0.05 (until stop 29) let EKF2+moment
#: settle at a mean NIS of 8.5 with an alpha_dot noise of 560 rad^2/s^3, and it did 0.87 deg under pushes; at 2.0 the
#: tuning finds NIS 2.0, the same accuracy on sine and 0.45 deg under pushes (docs/design-notes.md sec. 12)
NIS_WEIGHT = 1.0
#: where else the noise tuning may start, per configuration (estimator, optional states): S_f, S_h as the committed
#: reference calibrations tuned them at stop 29 (the reference robot, plant seed 1, on the ideal and the realistic
#: rig). :func:`tune_noise` runs Nelder-Mead again from the cheapest of them where that start is already below the
#: cost it tuned to from the configuration's own values. From those alone the simplex settled in a poor region on
#: some drawn robots: robot 11's EKF3 at cost 22.2 (mean NIS 42; 25 resets on a new noise seed of its own
#: calibration scene), where the realistic reference's values as the start gave 3.07 and no reset. Starting from
#: the cheapest start instead of the given one lost elsewhere (robot 7's EKF2+moment: 16.0 against 11.5 and 2.2 deg
#: on a new noise seed), so the given start always runs (docs/design-notes.md sec. 14).
NOISE_STARTS: dict[tuple[str, tuple[str, ...]], dict[str, tuple[tuple[float, ...], tuple[float, float]]]] = {
    ("ekf2", ()): {"ideal reference": ((1.83e-8, 6.79e-4, 4.93e-3, 1.47), (1.32e-9, 5.32e-10)),
                   "realistic reference": ((2.11e-9, 2.01e-6, 1.79e-5, 5.63e3), (4.11e-8, 4.75e-8))},
    ("ekf2", ("moment",)): {
        "ideal reference": ((1.2e-8, 1.76e-8, 8.03e-4, 0.219, 0.0, 8.69e-12, 0.0, 0.0), (4.2e-9, 4.55e-10)),
        "realistic reference": ((1e-8, 4.03e-3, 0.256, 2.92e-3, 0.0, 1.55e-4, 0.0, 0.0), (6.87e-8, 4.88e-8))},
    ("ekf3", ()): {"ideal reference": ((1.16e-9, 6.28e-9, 7.93e-6, 2.13e-3, 3.64e-4, 81.4), (2.52e-9, 5.53e-10)),
                   "realistic reference": ((5.97e-8, 5.03e-10, 0.1, 7.18e-5, 1.42e-7, 26.0), (3.73e-8, 3.54e-8))},
}  # fmt: skip


@dataclass
class PoseProblem:
    """A calibration bag after the actuator stage: what the pose-level calibrations fit against."""

    params: TPlatformParams  # nominal + the calibration's kinematics (and dynamics)
    t_meas: NDArray[np.int64]
    lengths: F64
    voltages: F64
    valid: NDArray[np.bool_]
    cam_t: NDArray[np.int64]
    cam_q: F64
    duration: float

    def window(self, seconds: float | None) -> PoseProblem:
        """The first ``seconds`` of the data (all if None)."""
        if seconds is None or seconds >= self.duration:
            return self
        t_end = self.t_meas[0] + int(seconds * 1e9)
        m, c = self.t_meas <= t_end, self.cam_t <= t_end
        return PoseProblem(self.params, self.t_meas[m], self.lengths[m], self.voltages[m], self.valid[m],
                           self.cam_t[c], self.cam_q[c], seconds)  # fmt: skip


def evaluate_noise(problem: PoseProblem, cfg: EkfConfig, max_resets: int | None = 3) -> tuple[dict[str, Any], Any]:
    """Run the filter with ``cfg`` and score it against the camera."""
    track = PoseEstimator(problem.params, cfg).run(problem.t_meas, problem.lengths, problem.voltages, problem.valid,
                                                   max_resets=max_resets)  # fmt: skip
    err = pose_errors(track, problem.cam_t, problem.cam_q)
    err["aborted"] = track.aborted
    nis = track.nis[np.isfinite(track.nis)]
    err["mean_nis"] = float(np.mean(nis)) if len(nis) else math.nan
    err["resets"] = len(track.resets)
    return err, track


def pose_cost(err: dict[str, Any], nis_weight: float) -> float:
    """sum_DoF (RMS / target)^2 + nis_weight (log(mean NIS / 2))^2 + 10 per reset; 1e12 if the run aborted."""
    r = err["rms"]
    c = sum((r[k] / s) ** 2 for k, s in POSE_TARGETS.items())
    if not math.isfinite(c) or err.get("aborted"):
        return 1e12
    nis = err["mean_nis"]
    if math.isfinite(nis) and nis > 0:
        c += nis_weight * math.log(nis / 2.0) ** 2
    return c + 10.0 * err["resets"]


def tune_noise(problem: PoseProblem, base: EkfConfig, *, max_evals: int = 150, decades: float = 3.0,
               nis_weight: float = NIS_WEIGHT, starts: dict[str, tuple[tuple[float, ...], tuple[float, float]]]
               | None = None) -> dict[str, Any]:  # fmt: skip
    """Diagonal S_f and S_h of ``base``'s estimator minimising the camera pose error (sec. 5.2.4).

    Nelder-Mead runs from ``base``, within ``decades`` of it. Then each of ``starts`` (label -> (S_f,
    S_h); None: :data:`NOISE_STARTS` for ``base``'s configuration) costs one filter run; where the
    cheapest of them is already below the tuned cost, the optimum found is a poor local one, and
    Nelder-Mead runs again from that start. The lower tuned cost is returned, with its ``start``, every
    start's cost (``start_costs``) and each run's result (``tuned_costs``).
    """
    from scipy.optimize import minimize

    sf_all = np.asarray(base.s_f, float)
    on = base.active()  # an augmented filter's inactive states have no noise to tune
    sf0 = sf_all[on]
    sh0 = np.asarray(base.s_h, float)
    x0 = np.log10(np.r_[sf0, sh0])
    n_f = len(sf0)

    def cfg_of(x: F64) -> EkfConfig:
        v = [float(a) for a in 10.0 ** np.asarray(x, float)]
        key = "s_f2" if base.estimator == "ekf2" else "s_f3"
        if base.augment:  # S_f = [the model's 4 or 6, s_d (2), s_b (2)]: the active optional states' noise is tuned too
            m = base.n - 4
            full = sf_all.copy()
            full[on] = v[:n_f]
            full = np.where(on, full, np.r_[base.s_f2 if m == 4 else base.s_f3, base.s_d, base.s_b])
            return EkfConfig(**{**base.__dict__, key: tuple(full[:m]), "s_d": tuple(full[m : m + 2]),
                                "s_b": tuple(full[m + 2 :]), "s_h": tuple(v[n_f:])})  # fmt: skip
        return EkfConfig(**{**base.__dict__, key: tuple(v[:n_f]), "s_h": tuple(v[n_f:])})

    history: list[float] = []

    def objective(x: F64) -> float:
        c = pose_cost(evaluate_noise(problem, cfg_of(x))[0], nis_weight)
        history.append(c)
        return c

    def nelder_mead(x0: F64, first: dict[str, Any], first_cfg: EkfConfig) -> tuple[EkfConfig, dict[str, Any]]:
        simplex = np.vstack([x0] + [x0 + np.eye(len(x0))[i] for i in range(len(x0))])
        bounds = [(v - decades, v + decades) for v in x0]
        sol = minimize(objective, x0, method="Nelder-Mead", bounds=bounds,
                       options={"maxfev": max_evals, "initial_simplex": simplex, "xatol": 0.02, "fatol": 1e-4})  # fmt: skip
        best = cfg_of(sol.x)
        after, _ = evaluate_noise(problem, best)
        if pose_cost(after, nis_weight) > pose_cost(first, nis_weight):  # never worse than where it started
            return first_cfg, first
        return best, after

    t0 = time.perf_counter()
    before, _ = evaluate_noise(problem, base)
    best, after = nelder_mead(x0, before, base)
    start_costs, tuned_costs = {"given": pose_cost(before, nis_weight)}, {"given": pose_cost(after, nis_weight)}
    extra = NOISE_STARTS.get((base.estimator, tuple(base.augment)), {}) if starts is None else starts
    points, start_err = {}, {}
    for label, (sf, sh) in extra.items():
        if len(sf) != len(sf_all) or len(sh) != len(sh0):
            raise ValueError(f"noise start {label!r}: S_f needs {len(sf_all)} terms and S_h {len(sh0)}")
        x = np.log10(np.r_[np.asarray(sf, float)[on], np.asarray(sh, float)])
        points[label] = x
        start_err[label] = evaluate_noise(problem, cfg_of(x))[0]
        start_costs[label] = pose_cost(start_err[label], nis_weight)
    start = "given"
    other = min(points, key=lambda k: start_costs[k], default=None)
    if other is not None and start_costs[other] < tuned_costs["given"]:  # the optimum found is a poor local one
        cfg2, after2 = nelder_mead(points[other], start_err[other], cfg_of(points[other]))
        tuned_costs[other] = pose_cost(after2, nis_weight)
        if tuned_costs[other] < tuned_costs["given"]:
            best, after, start = cfg2, after2, other
    return {
        "estimator": base.estimator, "integrator": base.integrator, "rate_hz": float(base.rate_hz),
        **({"augment": list(base.augment)} if base.augment else {}),
        "s_f": [float(v) for v in best.s_f], "s_h": [float(v) for v in best.s_h],
        **({"moment_map": list(best.moment_map), "moment_map_range": list(best.moment_map_range)}
           if best.moment_map else {}),
        "rms_before": before["rms"], "rms_after": after["rms"],
        "mean_nis_after": after["mean_nis"], "cost_before": pose_cost(before, nis_weight),
        "cost_after": pose_cost(after, nis_weight), "evaluations": len(history),
        "start": start, "start_costs": start_costs, "tuned_costs": tuned_costs,
        "seconds": time.perf_counter() - t0, "data_seconds": problem.duration,
    }  # fmt: skip


# --------------------------------------------------------------------------- dynamics identification
def identify_tau_y(params: TPlatformParams, cam_q: F64) -> tuple[float, float]:
    """tau_y of (4.21) by linear least squares of the camera's q_y on (q_x, alpha); returns (tau_y, RMS [m])."""
    ok = np.all(np.isfinite(cam_q), axis=1)
    qx, qy, al = cam_q[ok, 0], cam_q[ok, 1], cam_q[ok, 2]
    qy_at = np.empty((2, len(qx)))
    out = np.empty(3)
    for i, tau in enumerate((0.0, 1.0)):
        p = params.replace(tau_y=tau).to_vector()
        for k in range(len(qx)):
            kernels.reduced_q(np.array([qx[k], al[k]]), p, out)
            qy_at[i, k] = out[1]
    slope = qy_at[1] - qy_at[0]  # q_y is affine in tau_y
    tau = float(np.dot(slope, qy - qy_at[0]) / np.dot(slope, slope))
    resid = qy - (qy_at[0] + tau * slope)
    return tau, float(np.sqrt(np.mean(resid**2)))


@njit(cache=True, error_model="numpy")
def _shoot(x0s: F64, k0s: NDArray[np.int64], n_steps: int, u: F64, p: F64, h: float, out_q: F64) -> int:
    """Open-loop full-model segments from each start state; out_q[s, k] = q after k+1 steps of h."""
    w = np.zeros(3)
    x = np.empty(6)
    fails = 0
    for s in range(x0s.shape[0]):
        x[:] = x0s[s]
        for k in range(n_steps):
            if sdirk3_step(x, u[k0s[s] + k], w, p, h, STATE_SCALE) < 0:
                fails += 1
                for kk in range(k, n_steps):
                    out_q[s, kk, 0] = out_q[s, kk, 1] = out_q[s, kk, 2] = math.nan
                break
            out_q[s, k, 0], out_q[s, k, 1], out_q[s, k, 2] = x[0], x[1], x[2]
    return fails


def _camera_states(cam_t: NDArray[np.int64], cam_q: F64, half: int = 5) -> tuple[F64, F64]:
    """Smoothed pose and rate at each camera frame (local quadratic fit over +-half frames)."""
    t = (cam_t - cam_t[0]) / 1e9
    q = np.full_like(cam_q, np.nan)
    qd = np.full_like(cam_q, np.nan)
    for k in range(half, len(t) - half):
        sl = slice(k - half, k + half + 1)
        tt = t[sl] - t[k]
        if not np.all(np.isfinite(cam_q[sl])):
            continue
        V = np.column_stack([np.ones_like(tt), tt, tt**2])
        coef, *_ = np.linalg.lstsq(V, cam_q[sl], rcond=None)
        q[k], qd[k] = coef[0], coef[1]
    return q, qd


def identify_dynamics(problem: PoseProblem, *, segment_s: float = 0.25, h: float = 1e-3,
                      max_segments: int = 120) -> dict[str, Any]:  # fmt: skip
    """l_cr1, l_cr2, d_alpha by multiple shooting of (4.19), and tau_y by (4.21), from the pose trajectory."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    p0 = problem.params
    tau_y, tau_rms = identify_tau_y(p0, problem.cam_q)
    cq, cqd = _camera_states(problem.cam_t, problem.cam_q)
    tm = (problem.t_meas - problem.t_meas[0]) / 1e9
    n_steps = int(round(segment_s / h))
    t_grid = np.arange(0.0, tm[-1], h)
    u = np.column_stack([np.interp(t_grid, tm, problem.voltages[:, j]) ** 2 for j in range(2)])
    tc = (problem.cam_t - problem.t_meas[0]) / 1e9
    starts = [k for k in range(len(tc)) if tc[k] > 0.5 and tc[k] + segment_s < tm[-1] and np.isfinite(cq[k]).all()]
    stride = max(1, int(math.ceil(len(starts) / max_segments)))
    starts = starts[::stride]
    k0s = np.array([int(round(tc[k] / h)) for k in starts], dtype=np.int64)
    x0s = np.array([np.r_[cq[k], cqd[k]] for k in starts])
    # camera frames inside each segment: (segment, step index, frame index)
    obs = []
    for s, k in enumerate(starts):
        for m in range(k + 1, len(tc)):
            step = int(round((tc[m] - tc[k]) / h)) - 1
            if step >= n_steps:
                break
            if step >= 0 and np.isfinite(problem.cam_q[m]).all():
                obs.append((s, step, m))
    obs_arr = np.array(obs, dtype=np.int64)
    scale = np.array(
        [POSE_TARGETS["q_x_mm"] * 1e-3, POSE_TARGETS["q_y_mm"] * 1e-3, POSE_TARGETS["alpha_deg"] * math.pi / 180]
    )
    out_q = np.empty((len(starts), n_steps, 3))

    def params_of(x: F64) -> TPlatformParams:
        return p0.replace(l_cr1=p0.l_cr1 + x[0] * 1e-3, l_cr2=p0.l_cr2 + x[1] * 1e-3, d_alpha=p0.d_alpha * 10 ** x[2])

    def residual(x: F64) -> F64:
        _shoot(x0s, k0s, n_steps, u, params_of(x).to_vector(), h, out_q)
        pred = out_q[obs_arr[:, 0], obs_arr[:, 1]]
        r = (pred - problem.cam_q[obs_arr[:, 2]]) / scale
        return np.nan_to_num(r, nan=100.0).ravel()

    r0 = residual(np.zeros(3))
    sol = least_squares(residual, np.zeros(3), diff_step=1e-3, x_scale=np.array([0.1, 0.1, 0.3]),
                        bounds=([-1.0, -1.0, -2.0], [1.0, 1.0, 2.0]), max_nfev=40)  # fmt: skip
    fitted = params_of(sol.x)
    # the residual is scaled by the DoF targets; J per optimiser unit: l_cr in mm, d_alpha in log10
    ident = identifiability(sol.jac, sol.fun, ("l_cr1", "l_cr2", "log10_d_alpha"), ("mm", "mm", "decades"))
    at_bounds = [n for n, v, lo, hi in zip(("l_cr1", "l_cr2", "d_alpha"), sol.x, (-1.0, -1.0, -2.0), (1.0, 1.0, 2.0),
                                           strict=True) if min(v - lo, hi - v) < 1e-3 * (hi - lo)]  # fmt: skip
    rms = lambda r: np.sqrt(np.mean(r.reshape(-1, 3) ** 2, axis=0)) * scale  # noqa: E731
    before, after = rms(r0), rms(sol.fun)
    return {
        "values_si": {"l_cr1": fitted.l_cr1, "l_cr2": fitted.l_cr2, "d_alpha": fitted.d_alpha, "tau_y": tau_y},
        "use_in_ekf": True,
        "fit": {
            "method": f"multiple shooting of (4.19), {len(starts)} segments of {segment_s:g} s; tau_y by (4.21)",
            "segment_rms_before": {
                "q_x_mm": float(before[0] * 1e3),
                "q_y_mm": float(before[1] * 1e3),
                "alpha_deg": float(np.degrees(before[2])),
            },
            "segment_rms_after": {
                "q_x_mm": float(after[0] * 1e3),
                "q_y_mm": float(after[1] * 1e3),
                "alpha_deg": float(np.degrees(after[2])),
            },
            "tau_y_q_y_rms_mm": tau_rms * 1e3,
            "identifiability": ident,
            "at_bounds": at_bounds,
            "nominal_si": {"l_cr1": p0.l_cr1, "l_cr2": p0.l_cr2, "d_alpha": p0.d_alpha, "tau_y": p0.tau_y},
            "seconds": time.perf_counter() - t0,
        },
    }

"""Numerical stress suite of the estimators: the node's streaming EKF under faults and bad settings.

``tplat stress estimators [--quick] [--json]``. For EKF2 and EKF3 with each integrator it runs the
streaming filter (:class:`~tplat_sensing.estimators.pose.StreamingEkf`, the sensing node's path)
on the actuator-level outputs of a simulated bag, once per scenario:

* ``nominal``; initial states far from the truth: alpha +-25 deg (the wrong well included) and
  q_x + 2 mm; P0 at 1e-12 and 1e3 of its default;
* S_f and S_h at 0.01x and 100x the tuned values; update rates 100 Hz and 25.6 kHz;
* a 0.5 s injection drop-out (measurements flagged invalid), stamps that jump 5 ms backwards
  and 0.5 s forwards, duplicated and reordered measurements, float32-quantised inputs;
* one DEA at the 3 kV clamp for the whole run (a simulated scene, ``clamp``).

Per run: whether it converged (RMS error against the ground truth over the last second: alpha
within 3 deg and q_x within 3 mm; on bags/steps the reference's default EKF2 has 0.13 deg and 0.13 mm, a
diverged filter is tens of degrees off; and no reset in the last 2 s), the time to
re-acquire after the fault (from then on the error within 0.25 deg / 0.25 mm of the nominal
run's at the same time), the smallest
eigenvalue and the largest condition number of P's correlation matrix (see :func:`p_health`),
the resets, and the invariants: no non-finite state or P ever returned
(what the node would publish), P symmetric positive definite at every accepted step, and a run
that does not converge has reported a divergence (a reset) within ``RESET_BOUND_S`` of the fault.
A mis-set filter (noise, rate) that neither converges nor resets passes only if its own P says it
does not know: its error over the last second within ``HONEST_SIGMAS`` standard deviations. With
100x S_f the realistic reference's EKF2 + moment is 3.2 deg and 6.1 mm off (the lengths alone resolve
q_x poorly) without a reset (stop 30; docs/design-notes.md sec. 14).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.bag.data import BagData
from tplat_sensing.calibration import Calibration
from tplat_sensing.estimators.actuator import ActuatorEstimator, DeaEstimates, run_actuator_stage
from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]

CONFIGS_FULL = tuple((e, i) for e in ("ekf2", "ekf3") for i in ("euler", "rk4", "rk45", "sdirk"))
CONFIGS_QUICK = (("ekf2", "rk4"), ("ekf3", "sdirk"))
CONVERGED_ALPHA_DEG = 3.0
CONVERGED_QX_MM = 3.0
REACQUIRED = (0.25, 0.25)  # [deg, mm] error above the nominal run's that counts as re-acquired
RESET_BOUND_S = 2.0  # a run that does not converge must have reset within this long after the fault
#: a mis-set filter (noise, rate) that neither converges nor resets must at least say it does not know: its
#: error over the last second within this many of its own standard deviations (RMS of error / sigma), per DoF
HONEST_SIGMAS = 3.0
FAULT_AT_S = 3.0  # faults start here (the filter has settled)


@dataclass(frozen=True)
class Scenario:
    name: str
    kind: str  # which perturbation
    value: float = 0.0


SCENARIOS = (
    Scenario("nominal", "none"),
    Scenario("alpha +25 deg", "x0_alpha", math.radians(25.0)),
    Scenario("alpha -25 deg", "x0_alpha", math.radians(-25.0)),
    Scenario("q_x +2 mm", "x0_qx", 2e-3),
    Scenario("P0 x1e-12", "p0", 1e-12),
    Scenario("P0 x1e3", "p0", 1e3),
    Scenario("S_f x0.01", "s_f", 0.01),
    Scenario("S_f x100", "s_f", 100.0),
    Scenario("S_h x0.01", "s_h", 0.01),
    Scenario("S_h x100", "s_h", 100.0),
    Scenario("rate 100 Hz", "rate", 100.0),
    Scenario("rate 25.6 kHz", "rate", 25600.0),
    Scenario("injection drop-out 0.5 s", "dropout", 0.5),
    Scenario("stamp -5 ms", "jump", -5e-3),
    Scenario("stamp +0.5 s", "jump", 0.5),
    Scenario("duplicated", "duplicate"),
    Scenario("reordered", "reorder"),
    Scenario("float32 inputs", "float32"),
)


@dataclass
class Stream:
    """The measurements one run feeds: stamps [ns], lengths [m], actuation voltages [V], validity."""

    t: NDArray[np.int64]
    z: F64
    v: F64
    ok: NDArray[np.bool_]
    t_true: NDArray[np.int64] | None = None  # when each measurement was really taken (stamps may be faulty)


def measurements(data: BagData, calib: Calibration, nominal: TPlatformParams) -> Stream:
    """The bag through the actuator stage (once per bag)."""
    dea: DeaEstimates = run_actuator_stage(data, ActuatorEstimator(calib.length_map_for(nominal)))[0]
    return Stream(dea.stamp_ns, dea.length, dea.actuation_voltage, (dea.health == 0).all(axis=1))


def _perturbed_stream(s: Stream, sc: Scenario) -> tuple[Stream, int]:
    """The stream a scenario feeds, and the index of the first faulty measurement (len if none)."""
    t, z, v, ok = s.t.copy(), s.z.copy(), s.v.copy(), s.ok.copy()
    t_true = s.t.copy()
    k0 = int(np.searchsorted(t, t[0] + int(FAULT_AT_S * 1e9)))
    if sc.kind == "dropout":
        k1 = int(np.searchsorted(t, t[k0] + int(sc.value * 1e9)))
        ok[k0:k1] = False
    elif sc.kind == "jump":
        t[k0:] += int(sc.value * 1e9)
    elif sc.kind == "duplicate":
        idx = np.r_[np.arange(k0), np.repeat(np.arange(k0, len(t)), 2)]
        t, z, v, ok, t_true = t[idx], z[idx], v[idx], ok[idx], t_true[idx]
    elif sc.kind == "reorder":
        idx = np.arange(len(t))
        pairs = idx[k0:-1:10]  # every 10th measurement swapped with its successor
        idx[pairs], idx[pairs + 1] = idx[pairs + 1], idx[pairs].copy()
        t, z, v, ok, t_true = t[idx], z[idx], v[idx], ok[idx], t_true[idx]
    elif sc.kind == "rate" and len(t) > 1:
        # below the measurement rate the streaming filter updates at every measurement it gets
        # (it predicts in round(dt * rate) >= 1 sub-steps): feed it every k-th one
        k = int(round(1e9 / np.median(np.diff(t)) / sc.value))
        if k > 1:
            t, z, v, ok, t_true = t[::k], z[::k], v[::k], ok[::k], t_true[::k]
    elif sc.kind == "float32":
        z, v = z.astype(np.float32).astype(float), v.astype(np.float32).astype(float)
        k0 = 0
    elif sc.kind not in ("none", "x0_alpha", "x0_qx", "p0", "s_f", "s_h", "rate"):
        raise ValueError(f"unknown scenario kind {sc.kind!r}")
    if sc.kind in ("none", "s_f", "s_h", "rate"):  # a setting, not a fault: nothing to re-acquire from
        k0 = len(t)
    if sc.kind in ("x0_alpha", "x0_qx", "p0"):
        k0 = 1
    return Stream(t, z, v, ok, t_true), k0


def _config(base: EkfConfig, sc: Scenario) -> EkfConfig:
    if sc.kind == "s_f":  # every term, an augmented filter's optional states' too (inactive ones have none)
        scaled = lambda terms: tuple(x * sc.value for x in terms)  # noqa: E731
        model = {"s_f2": scaled(base.s_f2)} if base.estimator == "ekf2" else {"s_f3": scaled(base.s_f3)}
        return replace(base, **model, s_d=scaled(base.s_d), s_b=scaled(base.s_b))
    if sc.kind == "s_h":
        return replace(base, s_h=tuple(x * sc.value for x in base.s_h))
    if sc.kind == "rate":
        return replace(base, rate_hz=sc.value)
    return base


def p_health(Ps: F64, active: NDArray[np.bool_] | None = None) -> tuple[float, float, int]:
    """Smallest eigenvalue and largest condition number of P's correlation matrix, and steps where P is not SPD.

    ``active``: the states the filter estimates (:meth:`EkfConfig.active`); an augmented EKF2's inactive
    states have zero variance by design and are left out.

    The SPD test and the condition number are taken on the correlation matrix
    D^-1/2 P D^-1/2 (D = diag P): definiteness does not depend on the states' units, but
    an eigenvalue test on P in SI does. With variances from 1e-14 m^2 (q_y) to 0.2
    rad^2/s^2 (alpha_dot), eigvalsh's round-off alone (1e-17) shows as a negative
    eigenvalue of a PD matrix. A step fails if P is asymmetric beyond 1e-12 relative, a
    variance is not positive, or the correlation matrix has no Cholesky factor.
    """
    if not len(Ps):
        return math.nan, math.nan, 0
    if active is not None:
        Ps = Ps[:, active][:, :, active]
    d = np.einsum("kii->ki", Ps)
    asym = np.max(np.abs(Ps - np.transpose(Ps, (0, 2, 1))), axis=(1, 2)) > 1e-12 * np.max(np.abs(d), axis=1)
    bad = asym | np.any(d <= 0, axis=1)
    sd = np.sqrt(np.where(d > 0, d, 1.0))
    R = Ps / (sd[:, :, None] * sd[:, None, :])
    R = 0.5 * (R + np.transpose(R, (0, 2, 1)))
    eig_r = np.linalg.eigvalsh(R)
    try:  # one stacked factorisation; per matrix only if some matrix has no factor
        np.linalg.cholesky(R[~bad])
    except np.linalg.LinAlgError:
        for k in np.flatnonzero(~bad):
            try:
                np.linalg.cholesky(R[k])
            except np.linalg.LinAlgError:
                bad[k] = True
    good = ~bad
    cond = float(np.max(eig_r[good, -1] / eig_r[good, 0])) if good.any() else math.inf
    min_eig = float(np.min(eig_r[good, 0])) if good.any() else math.nan
    return min_eig, cond, int(np.count_nonzero(bad))


def run_scenario(params: TPlatformParams, cfg: EkfConfig, stream: Stream, sc: Scenario, truth_t: NDArray[np.int64],
                 truth_q: F64, reference: tuple[F64, F64] | None = None) -> dict[str, Any]:  # fmt: skip
    """One run of the streaming filter; returns its figures and invariants.

    ``reference``: (stamps [ns], |error| (n, 3)) of the nominal run of the same configuration;
    the re-acquisition time is when the error comes back to within REACQUIRED of it and stays.
    """
    s, k_fault = _perturbed_stream(stream, sc)
    cfg = _config(cfg, sc)
    ekf = StreamingEkf(params, cfg)
    n = len(s.t)
    poses = np.full((n, 3), np.nan)
    accepted = np.zeros(n, bool)
    nonfinite = 0
    Ps = np.zeros((n, cfg.n, cfg.n))
    reset_steps: list[int] = []
    sigma = np.full((n, 2), np.nan)  # the filter's own standard deviation of q_x and alpha
    i_alpha = 1 if cfg.estimator == "ekf2" else 2
    t0 = time.perf_counter()
    for k in range(n):
        resets_before = ekf.resets
        out = ekf.step(int(s.t[k]), s.z[k], s.v[k], bool(s.ok[k]))
        if k == 0 and out is not None:  # perturb the start: state and covariance
            if sc.kind == "x0_alpha":
                ekf.x[1 if cfg.estimator == "ekf2" else 2] += sc.value
            elif sc.kind == "x0_qx":
                ekf.x[0] += sc.value
            elif sc.kind == "p0":
                ekf.P *= sc.value
            out = (ekf.x.copy(), ekf.P.copy())
        if ekf.resets > resets_before:
            reset_steps.append(k)
        if out is None:
            continue
        x, P = out
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            nonfinite += 1
            continue
        accepted[k] = True
        Ps[k] = P
        poses[k] = ekf.pose(x)
        sigma[k] = np.sqrt(np.abs([P[0, 0], P[i_alpha, i_alpha]]))
    wall = time.perf_counter() - t0
    min_eig, cond, non_spd = p_health(Ps[accepted], cfg.active())
    # errors against the ground truth at the accepted measurement times
    t_true = s.t if s.t_true is None else s.t_true
    tq = np.column_stack([np.interp(t_true, truth_t, truth_q[:, j]) for j in range(3)])
    err = poses - tq
    t_rel = (s.t - s.t[0]) / 1e9
    last = accepted & (t_rel >= t_rel[accepted].max() - 1.0) if accepted.any() else accepted
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    alpha_last = float(np.degrees(rms(err[last, 2]))) if last.any() else math.inf
    qx_last = rms(err[last, 0]) * 1e3 if last.any() else math.inf
    late_resets = [r for r in reset_steps if t_rel[r] >= t_rel[-1] - 2.0]  # a filter that keeps restarting has not
    converged = alpha_last <= CONVERGED_ALPHA_DEG and qx_last <= CONVERGED_QX_MM and not late_resets
    # re-acquisition: from the fault on, the first time after which the errors stay within the bounds
    reacquire = None
    if k_fault < n and converged:
        base = np.zeros((n, 3))
        if reference is not None:
            base = np.column_stack([np.interp(t_true, reference[0], reference[1][:, j]) for j in range(3)])
        excess = np.abs(err) - base
        good = accepted & (np.degrees(excess[:, 2]) <= REACQUIRED[0]) & (excess[:, 0] * 1e3 <= REACQUIRED[1])
        bad_after = np.flatnonzero(~good[k_fault:] & accepted[k_fault:])
        k_ok = k_fault + (int(bad_after[-1]) + 1 if len(bad_after) else 0)
        reacquire = float(max(0.0, (s.t[min(k_ok, n - 1)] - s.t[k_fault]) / 1e9))
    if k_fault < n:  # a fault: the divergence it causes must be reported (a reset) within RESET_BOUND_S
        fault_t = s.t[k_fault]
        reset_in_bound = any(0 <= (s.t[r] - fault_t) / 1e9 <= RESET_BOUND_S for r in reset_steps)
    else:  # a setting (noise, rate): a filter that does not converge must say so, by resetting or by its P
        reset_in_bound = bool(reset_steps)
    z_last = np.sqrt(np.nanmean((err[last][:, [0, 2]] / sigma[last]) ** 2, axis=0)) if last.any() else [math.inf] * 2
    honest = k_fault >= n and bool(np.all(np.asarray(z_last) <= HONEST_SIGMAS))
    return {
        "estimator": cfg.estimator, **({"augment": list(cfg.augment)} if cfg.augment else {}),
        "integrator": cfg.integrator, "rate_hz": cfg.rate_hz, "scenario": sc.name,
        "converged": converged, "final_rms_error": {"alpha_deg": alpha_last, "q_x_mm": qx_last},
        "reacquire_s": reacquire, "resets": ekf.resets, "rejected_out_of_order": ekf.rejected_order,
        "min_eig_p_correlation": min_eig, "max_cond_p_correlation": cond,
        "nonfinite_outputs": nonfinite, "non_spd_steps": non_spd, "accepted_steps": int(accepted.sum()),
        "reset_within_bound": reset_in_bound,
        "error_over_sigma_last_s": {"q_x": float(z_last[0]), "alpha": float(z_last[1])}, "honest_uncertainty": honest,
        "ok": nonfinite == 0 and non_spd == 0 and (converged or reset_in_bound or honest),
        "seconds": wall, "_abs_error": (t_true[accepted], np.abs(err[accepted])),
    }  # fmt: skip


def stress_estimators(data: BagData, calib: Calibration, nominal: TPlatformParams, *, quick: bool = False,
                      clamp_data: BagData | None = None, progress: Callable[[str], None] | None = None,
                      configs: tuple[tuple[str, str], ...] | None = None,
                      augment: tuple[str, ...] | str | None = None) -> dict[str, Any]:  # fmt: skip
    """The whole sweep; ``clamp_data``: a bag with one DEA at the clamp (the ``clamp`` scenario).

    ``configs``: (estimator, integrator) pairs to run (default: all, or EKF2/rk4 and EKF3/sdirk if ``quick``).
    EKF2 and EKF3 run with the calibration's optional states (:meth:`Calibration.states_for`), as the nodes
    do; ``augment``: EKF2's instead (``none``: plain EKF2).
    """
    params = calib.apply_to(nominal)
    stream = measurements(data, calib, nominal)
    if configs is None:
        configs = CONFIGS_QUICK if quick else CONFIGS_FULL
    runs = []
    for est, integ in configs:
        base = calib.config_with_noise(EkfConfig(estimator=est, integrator=integ,
                                                 augment=calib.states_for(est, augment if est == "ekf2" else None)))  # fmt: skip
        reference = None
        for sc in SCENARIOS:  # nominal first: the others' re-acquisition is measured against it
            r = run_scenario(params, base, stream, sc, data.truth_stamp, data.truth["q"], reference)
            reference = reference or r["_abs_error"]
            runs.append(r)
            if progress is not None:
                progress(f"{est}/{integ} {sc.name}: {'ok' if r['ok'] else 'FAILED'}")
        if clamp_data is not None:
            s2 = measurements(clamp_data, calib, nominal)
            r = run_scenario(params, base, s2, Scenario("one DEA at 3 kV", "none"), clamp_data.truth_stamp,
                             clamp_data.truth["q"])  # fmt: skip
            runs.append(r)
            if progress is not None:
                progress(f"{est}/{integ} one DEA at 3 kV: {'ok' if r['ok'] else 'FAILED'}")
    for r in runs:
        r.pop("_abs_error", None)
    by_cfg: dict[str, dict[str, Any]] = {}
    for r in runs:
        key = f"{r['estimator']}/{r['integrator']}"
        d = by_cfg.setdefault(key, {"runs": 0, "converged": 0, "ok": 0, "min_eig_p_correlation": math.inf,
                                    "max_cond_p_correlation": 0.0, "max_reacquire_s": 0.0})  # fmt: skip
        d["runs"] += 1
        d["converged"] += int(r["converged"])
        d["ok"] += int(r["ok"])
        d["min_eig_p_correlation"] = min(d["min_eig_p_correlation"], r["min_eig_p_correlation"])
        d["max_cond_p_correlation"] = max(d["max_cond_p_correlation"], r["max_cond_p_correlation"])
        if r["reacquire_s"] is not None:
            d["max_reacquire_s"] = max(d["max_reacquire_s"], r["reacquire_s"])
    for d in by_cfg.values():
        d["convergence_rate"] = d["converged"] / d["runs"]
    return {"quick": quick, "data_seconds": data.duration, "runs": runs, "by_config": by_cfg,
            "all_ok": all(r["ok"] for r in runs)}  # fmt: skip


def format_table(res: dict[str, Any]) -> str:
    """One line per run: converged, re-acquisition, P's smallest eigenvalue and condition, invariants."""
    lines = [f"{'configuration':14s} {'scenario':26s} {'conv':>4s} {'reacq s':>7s} {'resets':>6s} "
             f"{'min eig R':>10s} {'max cond R':>10s} {'NaN':>4s} {'!SPD':>4s}  result"]  # fmt: skip
    for r in res["runs"]:
        re = "-" if r["reacquire_s"] is None else f"{r['reacquire_s']:.2f}"
        label = "+".join((r["estimator"], *r.get("augment", ()))) + "/" + r["integrator"]
        lines.append(f"{label:14s} {r['scenario']:26s} "
                     f"{'yes' if r['converged'] else 'no':>4s} {re:>7s} {r['resets']:6d} "
                     f"{r['min_eig_p_correlation']:10.2e} {r['max_cond_p_correlation']:10.2e} {r['nonfinite_outputs']:4d} "
                     f"{r['non_spd_steps']:4d}  {'ok' if r['ok'] else 'FAILED'}")  # fmt: skip
    lines.append("")
    for k, d in res["by_config"].items():
        lines.append(f"{k:14s} converged {d['converged']}/{d['runs']} ({100 * d['convergence_rate']:.0f} %), "
                     f"invariants held in {d['ok']}/{d['runs']}, slowest re-acquisition {d['max_reacquire_s']:.2f} s")  # fmt: skip
    return "\n".join(lines)

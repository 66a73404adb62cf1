"""Dynamic properties of the T-Platform: well-switching time and the stiffness ratio (5.11).

* :func:`switching_time`: from a stable zero-voltage well, a 3 kV step on the DEA
  that pulls the platform to the other side; how long until alpha crosses zero
  and until it has covered 90 % of the way to its final value.
* :func:`stiffness_ratios`: s = max|Re lambda| / min|Re lambda| of A = df/dx (5.7)
  for EKF3 (full model, 6x6) and EKF2 (reduced model, 4x4) along a trajectory of
  the full model driven by a sine program like the thesis' calibration experiment.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tplat_sensing.models.equilibria import full_from_reduced, reduced_critical_points
from tplat_sensing.models.kernels import kernels
from tplat_sensing.params import TPlatformParams
from tplat_sim.mechanics import simulate, voltage_step


def switching_time(params: TPlatformParams, step_voltage: float = 3000.0, duration: float = 10.0) -> dict[str, Any]:
    """Full-model response to a step of ``step_voltage`` from each stable zero-voltage well."""
    wells = [e for e in reduced_critical_points(params, 0.0) if e.stable]
    results = []
    t = np.linspace(0.0, duration, int(duration * 500) + 1)
    for well in wells:
        full = full_from_reduced(params, well)
        if full is None:
            continue
        # push towards the opposite side: DEA 1 (Delta v > 0) drives alpha negative
        volts = (step_voltage, 0.0) if full.q[2] > 0 else (0.0, step_voltage)
        tr = simulate(params, np.r_[full.q, 0.0, 0.0, 0.0], t, voltage_step(0.0, (0.0, 0.0), volts))
        al = tr.x[:, 2]
        a0, a1 = al[0], al[-1]
        frac = (al - a0) / (a1 - a0) if abs(a1 - a0) > 1e-9 else np.zeros_like(al)
        crossed = np.flatnonzero(np.sign(al) != np.sign(a0))
        results.append({
            "start_alpha_deg": math.degrees(a0),
            "final_alpha_deg": math.degrees(a1),
            "dea_stepped": 1 if volts[0] > 0 else 2,
            "switched_well": bool(np.sign(a1) != np.sign(a0)),
            "t_zero_crossing_s": float(t[crossed[0]]) if len(crossed) else None,
            "t_90_percent_s": float(t[np.argmax(frac >= 0.9)]) if (frac >= 0.9).any() else None,
            "integrator": "Radau (scipy), exact Jacobian",
            "rhs_evaluations": tr.nfev,
        })  # fmt: skip
    return {"params": params.name, "step_kv": step_voltage / 1e3, "responses": results}


def stiffness_ratios(
    params: TPlatformParams, duration: float = 20.0, freq: float = 0.1, amplitude: float = 3000.0, n_samples: int = 400
) -> dict[str, Any]:
    """Averaged stiffness ratio (5.11) of EKF3's and EKF2's A along a sine trajectory."""

    def voltage(tt: float) -> tuple[float, float]:
        dv = amplitude * math.sin(2 * math.pi * freq * tt)
        return (dv, 0.0) if dv > 0 else (0.0, -dv)

    wells = [e for e in reduced_critical_points(params, 0.0) if e.stable]
    start = full_from_reduced(params, max(wells, key=lambda e: e.q[2]))
    assert start is not None
    t = np.linspace(0.0, duration, n_samples + 1)
    tr = simulate(params, np.r_[start.q, 0.0, 0.0, 0.0], t, voltage)
    p = params.to_vector()
    f6, A6, f4, A4 = np.empty(6), np.empty((6, 6)), np.empty(4), np.empty((4, 4))
    w = np.zeros(3)
    s_full, s_red = [], []
    for tt, x in zip(tr.t, tr.x, strict=True):
        v = voltage(float(tt))
        u = np.array([v[0] ** 2, v[1] ** 2])
        kernels.full_rhs_jacobian(x, u, w, p, f6, A6)
        xi = np.array([x[0], x[2], x[3], x[5]])
        kernels.reduced_rhs_jacobian(xi, u, w, p, f4, A4)
        for A, acc in ((A6, s_full), (A4, s_red)):
            re = np.abs(np.linalg.eigvals(A).real)
            acc.append(re.max() / re.min())
    return {
        "params": params.name,
        "trajectory": f"full model, Delta v = {amplitude / 1e3:.1f} kV sin(2 pi {freq} Hz t), {duration:.0f} s",
        "ekf3_full_mean": float(np.mean(s_full)),
        "ekf3_full_median": float(np.median(s_full)),
        "ekf2_reduced_mean": float(np.mean(s_red)),
        "ekf2_reduced_median": float(np.median(s_red)),
        "thesis": {"ekf3": 10600, "ekf2": 70},
    }

"""Filter consistency in simulation: mean NIS and NEES against their chi-square bounds (issue 10, part 2).

NIS (normalised innovation squared, 2 dof: the two DEA lengths) needs no truth; NEES
(normalised estimation error squared) compares the filter's base state, EKF2's [q_x, alpha, q_x_dot,
alpha_dot] (4 dof) or EKF3's [q, q_dot] (6 dof), with the simulator's ground truth, e^T P^-1 e over
that block of P (an augmented filter's optional states have no truth and are left out).
For a consistent filter the mean over N steps of a chi^2(k) quantity lies within
chi2.ppf([0.025, 0.975], k N) / N. The samples of a filter at 1 kHz are strongly
correlated in time, so these bounds (which assume independent samples) are far tighter
than the test deserves: a mean that is off by a factor is a finding, one just outside the
bounds is not. The full P of every step comes from the streaming filter (the node's
path, :class:`~tplat_sensing.estimators.pose.StreamingEkf`), about 30 us per step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf
from tplat_sensing.flags import EkfFlag
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]


def chi2_mean_bounds(dof: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided ``level`` bounds of the mean of n independent chi^2(dof) samples."""
    from scipy.stats import chi2

    a = (1.0 - level) / 2.0
    return float(chi2.ppf(a, dof * n) / n), float(chi2.ppf(1.0 - a, dof * n) / n)


def consistency(params: TPlatformParams, cfg: EkfConfig, stamp_ns: NDArray[np.int64], length: F64, voltage: F64,
                valid: NDArray[np.bool_], truth_t: NDArray[np.int64], truth_q: F64, truth_qd: F64,
                skip_s: float = 0.5) -> dict[str, Any]:  # fmt: skip
    """Mean NIS (accepted updates) and mean NEES (the filter's base state) after the first ``skip_s``."""
    ekf = StreamingEkf(params, cfg)
    if cfg.estimator == "ekf2":
        truth = np.column_stack([truth_q[:, 0], truth_q[:, 2], truth_qd[:, 0], truth_qd[:, 2]])
    else:
        truth = np.column_stack([truth_q, truth_qd])
    m = truth.shape[1]
    t_truth = (truth_t - truth_t[0]).astype(float)
    nis, nees = [], []
    t_skip = int(stamp_ns[0]) + int(skip_s * 1e9)
    for k in range(len(stamp_ns)):
        out = ekf.step(int(stamp_ns[k]), length[k], voltage[k], bool(valid[k]))
        if out is None or stamp_ns[k] < t_skip:
            continue
        x, P = out
        if math.isfinite(ekf.last_nis) and ekf.last_nis <= cfg.gate and not ekf.last_flags & EkfFlag.REJECTED:
            nis.append(ekf.last_nis)
        tk = float(stamp_ns[k] - truth_t[0])
        if not t_truth[0] <= tk <= t_truth[-1]:
            continue
        e = x[:m] - np.array([np.interp(tk, t_truth, truth[:, i]) for i in range(m)])
        try:
            nees.append(float(e @ np.linalg.solve(P[:m, :m], e)))
        except np.linalg.LinAlgError:
            continue
    res: dict[str, Any] = {"filter": cfg.label, "steps": len(stamp_ns)}
    for name, vals, dof in (("nis", nis, 2), ("nees", nees, m)):
        lo, hi = chi2_mean_bounds(dof, max(len(vals), 1))
        mean = float(np.mean(vals)) if vals else math.nan
        res[name] = {"mean": mean, "median": float(np.median(vals)) if vals else math.nan, "dof": dof,
                     "n": len(vals), "bounds_95": [lo, hi], "within": bool(lo <= mean <= hi)}  # fmt: skip
    return res

"""Measured statics of the T-Platform's wells: alpha(Delta v) per well from a calibration scene's camera frames.

What the controller's well map (:mod:`tplat_sensing.control`) takes over the model's statics (4.27)-(4.29) where
a calibration has them (its ``statics`` section, :mod:`tplat_sensing.calibration`). numpy only: the calibration
imports it without the controller's equilibrium solvers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

V_MAX = 3000.0  # [V] the amplifiers' range (VoltageCommand.msg)

STATICS_SETTLE_S = 1.0  # frames this long after the platform entered a well are left out (its transient) ...
STATICS_LEAVE_S = 1.0  # ... and this long before it left (past the saddle-node it creeps, then falls)
STATICS_BIN_V = 100.0  # Delta v bins of the medians
STATICS_MIN_FRAMES = 3  # frames a bin needs
STATICS_MIN_SPAN_V = 500.0  # a well's measured map spans at least this much Delta v (and contains 0 V)
STATICS_DEGREE = 3  # the polynomial in Delta v fitted to the bins' medians


@dataclass(frozen=True)
class WellStatics:
    """alpha(Delta v) of each well, measured: side -> (Delta v grid [V], alpha [rad]); ``info``: how and how well."""

    wells: dict[int, tuple[tuple[float, ...], tuple[float, ...]]]
    info: dict[str, Any] = field(default_factory=dict, compare=False)
    # side -> (the most cautious angle [rad] and the furthest Delta v [V] it left the well from)
    leave: dict[int, tuple[float, float]] = field(default_factory=dict)


def fit_well_statics(t: F64, dv: F64, alpha: F64) -> WellStatics:
    """The measured statics from camera frames (times [s], Delta v [V], alpha [rad]) of a calibration scene.

    The frames are cut into stays in one well (alpha's sign); a stay loses its first ``STATICS_SETTLE_S``
    (the switch's transient) and, if the platform left the well, its last ``STATICS_LEAVE_S`` (the creep and
    fall after the saddle-node, which at the sine's sweep rate the platform passes about 1 s before alpha
    crosses 0). Per well, the medians of alpha in ``STATICS_BIN_V`` bins of Delta v, over the contiguous
    bins around 0 V; on the side where the platform left the well, up to the nearest Delta v it left
    from (the most cautious of its stays). A polynomial through the medians smooths them: of degree
    ``STATICS_DEGREE``, or lower until it is monotone (alpha falls with Delta v in both wells: Delta v > 0
    drives DEA 1; the hysteresis can bend the medians where stays of different histories overlap). A well
    is left out (the model's stays) where the measurement spans less than ``STATICS_MIN_SPAN_V``, lacks
    0 V, or even a line through it does not fall. The sweep's lag makes the map a little steeper than the static one near the
    well's end; the feedback corrects it.
    """
    t, dv, alpha = (np.asarray(x, float) for x in (t, dv, alpha))
    ok = np.isfinite(t) & np.isfinite(dv) & np.isfinite(alpha)
    # the RLS's actuation voltages are estimates: at 3 kV they scatter a little beyond the amplifiers' range
    t, dv, alpha = t[ok], np.clip(dv[ok], -V_MAX, V_MAX), alpha[ok]
    side = np.where(alpha > 0, 1, -1)
    cuts = np.nonzero(side[1:] != side[:-1])[0] + 1
    starts, ends = np.r_[0, cuts], np.r_[cuts, len(alpha)]
    keep = np.zeros(len(alpha), bool)
    left_from: dict[int, list[float]] = {1: [], -1: []}
    left_at: dict[int, list[float]] = {1: [], -1: []}
    for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
        t_in = t[a] if i > 0 else t[0] - STATICS_SETTLE_S  # the first stay began before the recording
        t_out = t[b - 1] if b < len(alpha) else math.inf
        k = (t[a:b] >= t_in + STATICS_SETTLE_S) & (t[a:b] <= t_out - STATICS_LEAVE_S)
        keep[a:b] = k
        if b < len(alpha) and k.any():  # it left this well: from the Delta v it had reached (leaving side)
            dvk = dv[a:b][k]
            left_from[int(side[a])].append(float(dvk.max() if side[a] > 0 else dvk.min()))
            left_at[int(side[a])].append(float(alpha[a:b][k][-1]))
    grid = np.arange(-V_MAX, V_MAX + 1e-9, STATICS_BIN_V)
    wells: dict[int, tuple[tuple[float, ...], tuple[float, ...]]] = {}
    info: dict[str, Any] = {"frames": int(len(alpha)), "kept_frames": int(keep.sum()), "wells": {}}
    for sd in (1, -1):
        sel = keep & (side == sd)
        med = np.full(len(grid), np.nan)
        for j, g in enumerate(grid):
            s = sel & (np.abs(dv - g) <= STATICS_BIN_V / 2)
            if s.sum() >= STATICS_MIN_FRAMES:
                med[j] = np.median(alpha[s])
        i0 = int(np.argmin(np.abs(grid)))
        why = ""
        if not np.isfinite(med[i0]):
            why = "no frames at 0 V"
        else:
            lo = hi = i0
            while lo > 0 and np.isfinite(med[lo - 1]):
                lo -= 1
            while hi < len(grid) - 1 and np.isfinite(med[hi + 1]):
                hi += 1
            g, m = grid[lo : hi + 1], med[lo : hi + 1]
            if left_from[sd]:  # the well's leaving side: Delta v > 0 empties the positive well
                g_end = min(left_from[sd]) if sd > 0 else max(left_from[sd])
                inside = g <= g_end + 1e-9 if sd > 0 else g >= g_end - 1e-9
                g, m = g[inside], m[inside]
            if len(g) < 3 or g[-1] - g[0] < STATICS_MIN_SPAN_V:
                why = f"measured over {g[-1] - g[0] if len(g) else 0:.0f} V only (at least {STATICS_MIN_SPAN_V:.0f} V)"
            elif not (g[0] <= 0.0 <= g[-1]):  # a stay left the well from the far side of 0 V (the leaving cut)
                why = f"measured on {g[0]:+.0f}..{g[-1]:+.0f} V, without 0 V (a stay left the well beyond it)"
            else:
                for degree in range(min(STATICS_DEGREE, len(g) - 1), 0, -1):  # the highest that is monotone
                    c = np.polyfit(g / 1000.0, m, degree)
                    if np.all(np.polyval(np.polyder(c), g / 1000.0) < 0):
                        break
                else:
                    why = "alpha does not fall with Delta v"
                if not why:
                    fit = np.polyval(c, g / 1000.0)
                    wells[sd] = (tuple(float(x) for x in g), tuple(float(x) for x in fit))
                    info["wells"][str(sd)] = {"dv_v": [float(g[0]), float(g[-1])], "bins": int(len(g)),
                                              "degree": degree,
                                              "rms_residual_deg": float(np.degrees(np.sqrt(np.mean((fit - m) ** 2)))),
                                              "left_from_v": left_from[sd]}  # fmt: skip
        if why:
            info["wells"][str(sd)] = {"left_out": why}
    leave = {sd: (sd * max(sd * x for x in left_at[sd]), sd * max(sd * x for x in left_from[sd]))
             for sd in wells if left_at[sd]}  # fmt: skip
    return WellStatics(wells, info, leave)

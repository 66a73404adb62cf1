"""Robots as built: manufacturing tolerances, assembly adjustment and acceptance of a drawn T-Platform.

A realistic rig (``fidelity: realistic``) draws every Table B.2 parameter that the calibration
does not identify within a manufacturing tolerance (:data:`TOLERANCES`), on top of the
:class:`~tplat_sim.rig_config.MismatchConfig` draw. Table B.2 itself is only marginally
bistable (min Hessian eigenvalue -0.0084 at the neutral point), so such a draw often gives a
robot that does not switch. A lab adjusts it at assembly or rejects it; so does
:func:`tplat_sim.plant.draw_plant` with these functions:

1. **Acceptance** (:func:`acceptance`): two stable wells at 0 V, and each well left (a
   saddle-node, found by continuation of the full model's equilibrium (4.27)) within
   ``ACCEPT_V`` = 2.7 kV, a 10 % margin below the amplifiers' 3 kV, but not below
   ``MIN_SWITCH_V`` = 600 V (a well that a few hundred volts empty is no bistable robot).
   With hysteresis on, the verdict is an actuated sweep of the realistic mechanics
   (:func:`switching_sweep`).
2. **Assembly** (:func:`assemble`): the builder sets how far each DEA is clamped, i.e. its
   passive length l_cr,j (4.7). Offsets of l_cr1, l_cr2 on a 0.05 mm grid up to +-0.5 mm
   are tried in order of size until the robot passes; the first that passes is kept.
3. A robot that no adjustment brings there is rejected; the next draw of the same plant
   seed is taken (``attempt`` 1, 2, ...), at most ``MAX_ATTEMPTS``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from tplat_sensing.models.equilibria import dv_to_u, full_critical_points, full_equilibrium
from tplat_sensing.params import TPlatformParams

#: the amplifiers' range minus a 10 % margin: both switches must happen within it
ACCEPT_V = 2700.0
#: and neither below 20 % of the range: a well that a few hundred volts (or noise, or a light
#: touch) empties is not a bistable robot a lab would keep
MIN_SWITCH_V = 600.0
ADJUST_STEP = 0.05e-3  # [m] resolution of the l_cr adjustment (a shim / clamp mark)
ADJUST_MAX = 0.5e-3  # [m] largest l_cr adjustment a builder makes per DEA
MAX_ATTEMPTS = 20
#: the acceptance sweeps run on the BCM backbone (advance_sampled without a strip)
_BCM = np.empty(0)
_NO_STRIP_STATE = np.zeros(0)
_UNIT = np.ones(3)


@dataclass(frozen=True)
class Tolerance:
    name: str
    kind: str  # "abs" [SI units] or "rel"
    value: float
    source: str


#: uniform +- tolerances of the realistic draw (assumptions where the thesis gives none:
#: docs/design-notes.md sec. 12 discusses each). The Yeoh coefficients C_jh keep the
#: MismatchConfig draw (+-5 %), the mounting offsets a, b, v, w theirs (+-0.2 mm).
TOLERANCES = (
    Tolerance("l_cr1", "abs", 0.3e-3, "hand-clamped passive end of each roll"),
    Tolerance("l_cr2", "abs", 0.3e-3, "hand-clamped passive end of each roll"),
    Tolerance("b_top", "abs", 0.1e-3, "machined top plate"),
    Tolerance("l_b", "abs", 0.2e-3, "cut length and clamping of the steel strip"),
    Tolerance("E", "rel", 0.03, "spring-steel modulus spread"),
    Tolerance("I", "rel", 0.06, "strip thickness +-2 % (I ~ t^3)"),
    Tolerance("A", "rel", 0.02, "strip thickness +-2 % (A ~ t)"),
    Tolerance("m_H", "rel", 0.03, "top plate and glue"),
    Tolerance("J_H", "rel", 0.05, "top plate and glue"),
    Tolerance("L_1", "abs", 0.3e-3, "hand-rolled DEA length, per DEA"),
    Tolerance("L_3", "rel", 0.05, "elastomer film thickness, per DEA"),
    Tolerance("R_o", "rel", 0.03, "roll diameter, per DEA"),
    Tolerance("alpha_e", "rel", 0.03, "electrode coverage (printing), per DEA"),
    Tolerance("eta_b", "rel", 0.03, "electrode coverage (printing)"),
)


def tolerance_draw(
    params: TPlatformParams, plant_seed: int, attempt: int = 0
) -> tuple[TPlatformParams, dict[str, Any]]:
    """``params`` with each :data:`TOLERANCES` entry drawn uniformly; returns them and the drawn values (SI)."""
    rng = np.random.default_rng([plant_seed, 0x7A2, attempt])
    changes: dict[str, Any] = {}
    for tol in TOLERANCES:
        cur = getattr(params, tol.name)
        vals = np.atleast_1d(np.asarray(cur, float))
        u = rng.uniform(-1.0, 1.0, len(vals))
        new = vals + tol.value * u if tol.kind == "abs" else vals * (1.0 + tol.value * u)
        changes[tol.name] = tuple(float(x) for x in new) if isinstance(cur, tuple) else float(new[0])
    return params.replace(**changes), {k: list(v) if isinstance(v, tuple) else v for k, v in changes.items()}


def _switch_voltage(params: TPlatformParams, q_well: np.ndarray, v_max: float = 3000.0) -> tuple[float | None, float]:
    """|Delta v| at which the well at q_well disappears, by continuation of (4.27); and the sign that leaves it.

    The direction that moves alpha towards the other well is the one that can leave it.
    Steps of 150 V while the equilibrium stays a minimum on the same side (no jump), then
    bisection to 5 V. None when the well survives up to v_max.
    """
    p = params.to_vector()
    side = math.copysign(1.0, q_well[2])
    q_probe, _e, _ok = full_equilibrium(p, dv_to_u(300.0), q_well)
    sign = 1.0 if (q_probe[2] - q_well[2]) * side < 0 else -1.0

    def alive(dv: float, q0: np.ndarray) -> tuple[bool, np.ndarray]:
        q, eig, ok = full_equilibrium(p, dv_to_u(sign * dv), q0)
        good = bool(ok and eig.min() > 0 and q[2] * side > 0 and abs(q[2] - q0[2]) < math.radians(8.0))
        return good, q

    return first_loss(alive, np.asarray(q_well, float), 150.0, v_max, 5.0), sign


def first_loss(alive: Callable[[float, Any], tuple[bool, Any]], start: Any, step: float, v_max: float,
               tol: float) -> float | None:  # fmt: skip
    """The |Delta v| at which a well is lost: ``alive(dv, state)`` -> (still there, its state) marched in
    ``step`` from 0, each from the last good state, then bisected to ``tol``; None if it holds up to v_max."""
    lo, s_lo, hi = 0.0, start, None
    dv = step
    while dv <= v_max + 1e-9:
        good, s = alive(dv, s_lo)
        if not good:
            hi = dv
            break
        lo, s_lo = dv, s
        dv += step
    if hi is None:
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        good, s = alive(mid, s_lo)
        if good:
            lo, s_lo = mid, s
        else:
            hi = mid
    return hi


def acceptance(
    params: TPlatformParams, hysteresis_scale: float | None = None, accept_v: float = ACCEPT_V
) -> dict[str, Any]:
    """The acceptance test: bistable at 0 V, each well left within ``accept_v`` and not below MIN_SWITCH_V.

    Elastic (``hysteresis_scale`` None): the switching voltages are the saddle-nodes of (4.27).
    With hysteresis the elastic test is a pre-test (a well must at least vanish within
    ``accept_v``, at any voltage above 300 V), and the verdict comes from actuating the
    realistic mechanics (:func:`switching_sweep` up to ``accept_v``, 2 s hold): both switches
    must happen, each at >= MIN_SWITCH_V, and the platform must stay in each new well at 0 V.
    """
    wells = sorted((e for e in full_critical_points(params, 0.0) if e.stable), key=lambda e: e.q[2])
    out: dict[str, Any] = {"wells_deg": [math.degrees(e.q[2]) for e in wells], "bistable": False,
                           "switch_from_positive_v": None, "switch_from_negative_v": None, "accepted": False}  # fmt: skip
    if len(wells) < 2 or not (wells[0].q[2] < 0 < wells[-1].q[2]):
        return out
    out["bistable"] = True
    v_pos, s_pos = _switch_voltage(params, np.asarray(wells[-1].q))
    v_neg, s_neg = _switch_voltage(params, np.asarray(wells[0].q))
    out["switch_from_positive_v"] = None if v_pos is None else s_pos * v_pos
    out["switch_from_negative_v"] = None if v_neg is None else s_neg * v_neg
    elastic_ok = v_pos is not None and v_neg is not None and max(v_pos, v_neg) <= accept_v
    if hysteresis_scale is None:
        out["accepted"] = elastic_ok and min(v_pos, v_neg) >= MIN_SWITCH_V  # type: ignore[type-var]
        return out
    if not (elastic_ok and min(v_pos, v_neg) >= 300.0):  # type: ignore[type-var]
        return out
    sweep = switching_sweep(params, hysteresis_scale, v_max=accept_v, start=(np.asarray(wells[-1].q), s_pos))
    out["sweep"] = sweep
    sv = sweep["switch_v"]
    out["accepted"] = None not in sv and min(sv) >= MIN_SWITCH_V and all(sweep["holds_at_0v"])
    return out


def assemble(
    params: TPlatformParams, hysteresis_scale: float | None = None
) -> tuple[TPlatformParams, dict[str, Any] | None, tuple[float, float]]:
    """Adjust l_cr1, l_cr2 (smallest adjustment first) until :func:`acceptance` passes; None if none does."""
    n = int(round(ADJUST_MAX / ADJUST_STEP))
    grid = [(i * ADJUST_STEP, k * ADJUST_STEP) for i in range(-n, n + 1) for k in range(-n, n + 1)]
    grid.sort(key=lambda d: (max(abs(d[0]), abs(d[1])), abs(d[0]) + abs(d[1]), d))
    tried = 0
    for d1, d2 in grid:
        cand = params.replace(l_cr1=params.l_cr1 + d1, l_cr2=params.l_cr2 + d2)
        tried += 1
        # cheap pre-test: two wells at 0 V
        wells = [e for e in full_critical_points(cand, 0.0, n_grid=25) if e.stable]
        if len(wells) < 2:
            continue
        acc = acceptance(cand, hysteresis_scale)
        if acc["accepted"]:
            acc["adjustments_tried"] = tried
            return cand, acc, (d1, d2)
    return params, None, (0.0, 0.0)


def switching_sweep(params: TPlatformParams, hysteresis_scale: float = 1.0, *, ramp_s: float = 6.0,
                    hold_s: float = 2.0, v_max: float = 3000.0,
                    start: tuple[np.ndarray, float] | None = None) -> dict[str, Any]:  # fmt: skip
    """Actuate the robot as a builder would, hysteresis on: Delta v 0 -> +-v_max (hold) -> 0 (hold), then back.

    The mechanics of the realistic rig (:func:`tplat_sim.plant.advance_sampled` on the simulator's
    0.5 ms grid, sampled at 10 kHz, hysteresis on) start at rest in the positive 0-V well; the
    first ramp goes the way that leaves it. Each
    ramp takes ``ramp_s`` and is followed by a ``hold_s`` dwell (a switch takes about 1.5 s).
    Returns, per direction, the |Delta v| at which alpha changed sign (None: no switch up to
    v_max) and whether the platform stayed in the new well back at 0 V. ``start``: the positive
    0-V well and the sign of Delta v that leaves it, when the caller has them (:func:`acceptance`).
    """
    from tplat_sensing.models.kernels import kernels
    from tplat_sensing.models.stiff import STATE_SCALE
    from tplat_sim.plant import MECHANICS_SUBSTEPS, advance_sampled, hysteresis_parameters

    out: dict[str, Any] = {"switch_v": [None, None], "holds_at_0v": [False, False]}
    if start is None:
        wells = sorted((e for e in full_critical_points(params, 0.0) if e.stable), key=lambda e: e.q[2])
        if len(wells) < 2:
            return out
        q_well = np.asarray(wells[-1].q, float)
        start = (q_well, _switch_voltage(params, q_well, v_max)[1])
    q0, sign = np.asarray(start[0], float), start[1]
    p = params.to_vector()
    hyst, _info = hysteresis_parameters(params, hysteresis_scale)
    x = np.array([*q0, 0.0, 0.0, 0.0])
    l = np.empty(2)
    kernels.full_lengths(x[:3], p, l)
    L1 = np.array(params.L_1, float)
    xi = np.column_stack([l / L1, l / L1])
    h = 1e-4
    n_r, n_h = int(round(ramp_s / h)), int(round(hold_s / h))
    up = np.r_[np.linspace(0.0, 1.0, n_r, endpoint=False), np.ones(n_h)]
    down = np.r_[np.linspace(1.0, 0.0, n_r, endpoint=False), np.zeros(n_h)]
    side = 1.0
    for leg, s in enumerate((sign, -sign)):
        for part in (up, down):
            dv = s * v_max * part
            n = len(dv)
            u = np.ascontiguousarray(np.column_stack([np.maximum(dv, 0.0) ** 2, np.maximum(-dv, 0.0) ** 2]))
            states, lens, rates, forces = np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
            if advance_sampled(x, u, np.zeros((n, 3)), p, h, MECHANICS_SUBSTEPS, STATE_SCALE, hyst, xi, L1, states,
                               lens, rates, forces, _BCM, _NO_STRIP_STATE, _UNIT) < 0:  # fmt: skip
                return out
            flipped = np.flatnonzero(np.sign(states[:, 2]) == -side)
            if part is up and len(flipped):
                out["switch_v"][leg] = float(abs(dv[flipped[0]]))
        if out["switch_v"][leg] is None:
            break
        out["holds_at_0v"][leg] = bool(np.sign(x[2]) == -side)
        side = -side
    return out

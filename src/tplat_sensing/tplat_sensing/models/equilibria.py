"""Equilibria and stability of the T-Platform, thesis sec. 4.2 (eqs. (4.27)-(4.41)).

* :func:`dv_to_u` maps the scalar input Delta v_DE of (4.29) to u = [v_1^2, v_2^2].
* :func:`full_equilibrium` solves dV/dq = 0 (4.27) by Newton's method on the exact
  Hessian (4.31); :func:`neutral_equilibrium` is the zero-voltage point of (4.41),
  and :func:`neutral_qy_symmetric` the scalar condition (4.40) of a symmetric system.
* :func:`reduced_critical_points` finds all critical points of the reduced landscape
  V(q(r)) (4.28) in a box: sign changes of the gradient on a grid seed Newton
  iterations, duplicates are merged, each point is classified by its Hessian.
* :func:`equilibrium_map` sweeps Delta v (Fig. 4.4) and :func:`switching_voltages`
  locates the saddle-node bifurcations where a stable branch ends.
* :func:`hessian_criterion` is the bistability criterion (4.30)/(4.41): the smallest
  eigenvalue of H_V at the neutral equilibrium (negative = bistable), Fig. 4.6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.models.kernels import kernels
from tplat_sensing.params import PARAM_NAMES, TPlatformParams

__all__ = [
    "Equilibrium",
    "dv_to_u",
    "full_equilibrium",
    "neutral_equilibrium",
    "neutral_qy_symmetric",
    "reduced_critical_points",
    "equilibrium_map",
    "switching_voltages",
    "hessian_criterion",
    "full_from_reduced",
    "full_critical_points",
    "condensed_gradient_hessian",
    "reduced_gradient_grid",
    "reduced_potential_grid",
    "with_param",
]

F64 = NDArray[np.float64]

#: Default search box of the reduced landscape: q_x [m], alpha [rad].
DEFAULT_BOX = ((-25e-3, 25e-3), (math.radians(-60.0), math.radians(60.0)))


@dataclass(frozen=True)
class Equilibrium:
    """A critical point of V. ``kind`` is 'min', 'saddle' or 'max' (by Hessian eigenvalues)."""

    model: str  # "full" or "reduced"
    dv: float  # Delta v_DE [V], (4.29)
    q: tuple[float, float, float]  # [q_x, q_y, alpha] (m, m, rad)
    hessian_eigenvalues: tuple[float, ...]
    kind: str

    @property
    def stable(self) -> bool:
        return self.kind == "min"

    def as_dict(self) -> dict[str, object]:
        return {
            "model": self.model,
            "dv_kv": self.dv / 1e3,
            "q_x_mm": self.q[0] * 1e3,
            "q_y_mm": self.q[1] * 1e3,
            "alpha_deg": math.degrees(self.q[2]),
            "stable": self.stable,
            "kind": self.kind,
            "min_hessian_eig": min(self.hessian_eigenvalues),
        }


def dv_to_u(dv: float) -> F64:
    """Scalar input Delta v_DE (4.29) -> u = [v_DE1^2, v_DE2^2] [V^2]."""
    return np.array([dv**2, 0.0]) if dv > 0 else np.array([0.0, dv**2])


def _classify(eigs: F64) -> str:
    if np.all(eigs > 0):
        return "min"
    if np.all(eigs < 0):
        return "max"
    return "saddle"


def _condensed_py(p: F64, u: F64, q: F64, g2: F64, S2: F64, H: F64) -> bool:
    """Balance q_y in place (dV/dq_y = 0, 1-D Newton), then condensed gradient g2 and Hessian S2."""
    g = np.empty(3)
    ok = False
    for _ in range(60):
        _full_gradient(q, u, p, g)
        _full_hessian(q, u, p, H)
        if not H[1, 1] > 0.0:
            return False
        dq = -g[1] / H[1, 1]
        q[1] += dq
        if abs(dq) < 1e-15:
            ok = True
            break
    _full_gradient(q, u, p, g)
    _full_hessian(q, u, p, H)
    g2[0], g2[1] = g[0], g[2]
    S2[0, 0] = H[0, 0] - H[0, 1] * H[1, 0] / H[1, 1]
    S2[0, 1] = H[0, 2] - H[0, 1] * H[1, 2] / H[1, 1]
    S2[1, 0] = H[2, 0] - H[2, 1] * H[1, 0] / H[1, 1]
    S2[1, 1] = H[2, 2] - H[2, 1] * H[1, 2] / H[1, 1]
    return ok or abs(g[1]) < 1e-9


def _condensed_newton_py(p: F64, u: F64, q: F64, max_iter: int) -> bool:
    """Newton in (q_x, alpha) on the condensed system, q updated in place; True if converged."""
    g2, S2, H = np.empty(2), np.empty((2, 2)), np.empty((3, 3))
    gn, Sn = np.empty(2), np.empty((2, 2))
    qn = q.copy()
    if not _condensed(p, u, q, g2, S2, H):
        return False
    for _ in range(max_iter):
        m0 = math.hypot(g2[0], 1e2 * g2[1])
        if m0 < 1e-11:
            return True
        det = S2[0, 0] * S2[1, 1] - S2[0, 1] * S2[1, 0]
        if det == 0.0 or not math.isfinite(det):
            return False
        s0 = -(S2[1, 1] * g2[0] - S2[0, 1] * g2[1]) / det
        s1 = -(-S2[1, 0] * g2[0] + S2[0, 0] * g2[1]) / det
        t = 1.0
        accepted = False
        while t > 1e-6:
            qn[0], qn[1], qn[2] = q[0] + t * s0, q[1], q[2] + t * s1
            if _condensed(p, u, qn, gn, Sn, H):
                mn = math.hypot(gn[0], 1e2 * gn[1])
                if mn < m0:
                    accepted = True
                    break
            t *= 0.5
        if not accepted:
            return m0 < 1e-8
        q[0], q[1], q[2] = qn[0], qn[1], qn[2]
        g2[0], g2[1] = gn[0], gn[1]
        S2[:, :] = Sn
        if abs(t * s0) < 1e-14 and abs(t * s1) < 1e-12:
            return math.hypot(g2[0], 1e2 * g2[1]) < 1e-8
    return math.hypot(g2[0], 1e2 * g2[1]) < 1e-8


# Globals the compiled functions resolve (numba cannot look into a namespace object).
_full_gradient = kernels.full_gradient
_full_hessian = kernels.full_hessian
if kernels.jitted:
    from tplat_sensing.jit import njit

    _condensed = njit(cache=True, error_model="numpy")(_condensed_py)
    _condensed_newton = njit(cache=True, error_model="numpy")(_condensed_newton_py)
else:
    _condensed, _condensed_newton = _condensed_py, _condensed_newton_py


def condensed_gradient_hessian(p: F64, u: F64, q: F64) -> tuple[F64, F64, F64, bool]:
    """Full-model gradient and Hessian in r = (q_x, alpha) with q_y at its exact balance.

    With q_y*(r) solving dV/dq_y = 0, the condensed energy V*(r) = V(q_x, q_y*, alpha)
    has gradient dV/dr (envelope theorem) and Hessian equal to the Schur complement
    H_rr - H_ry H_yy^-1 H_yr. Since H_yy > 0, the inertia of the full Hessian H_V is that
    of the Schur complement plus one positive eigenvalue (Haynsworth), so stability by
    (4.30)/(4.41) is decided exactly. ``q`` is updated in place.
    Returns (gradient (2,), condensed Hessian (2, 2), full Hessian (3, 3), converged).
    """
    g2, S2, H = np.empty(2), np.empty((2, 2)), np.empty((3, 3))
    ok = _condensed(p, u, q, g2, S2, H)
    return g2, S2, H, bool(ok)


def full_equilibrium(params: TPlatformParams | F64, u: F64, q0: F64, *, max_iter: int = 100) -> tuple[F64, F64, bool]:
    """Solve dV/dq = 0, eq. (4.27), exactly: Newton in (q_x, alpha) on the condensed system.

    q_y is kept at its exact balance dV/dq_y = 0 (:func:`condensed_gradient_hessian`),
    so the stiff axial direction never dominates the step. Steps are halved until the
    scaled gradient norm decreases; the iteration stops when no step decreases it.
    Converges to saddles as well as minima (compiled with numba).
    Returns (q, eigenvalues of the full Hessian H_V, converged).
    """
    p = params.to_vector() if isinstance(params, TPlatformParams) else params
    q = np.asarray(q0, float).copy()
    ok = bool(_condensed_newton(p, np.asarray(u, float), q, max_iter))
    H = np.empty((3, 3))
    kernels.full_hessian(q, np.asarray(u, float), p, H)
    return q, np.linalg.eigvalsh(0.5 * (H + H.T)), ok


def neutral_qy_symmetric(params: TPlatformParams) -> float:
    """q_y of the zero-voltage equilibrium at q_x = alpha = 0, eq. (4.40), symmetric system.

    m_H g + (EA / l_b) q_y + 2 F_DE0 (b_top - b_1 + l_b + q_y - v_1) / d_0 = 0, with the
    pivot distance d_0 = l_DE0 + 2 l_cr1 in the denominator (the exact derivative of
    (4.36); the printed (4.38)-(4.40) divide by l_DE0).
    """
    p = params

    def residual(qy: float) -> float:
        h = p.b_top - p.b_1 + p.l_b + qy - p.v_1
        d0 = math.hypot(p.a_1 - p.w_1, h)
        l0 = d0 - 2 * p.l_cr1
        L1, C = p.L_1[0], p.C_1h
        inv = 2 * L1 / l0 + l0**2 / L1**2 - 3
        f0 = p.dea_area(0) * L1 * (C[0] + 2 * C[1] * inv + 3 * C[2] * inv**2) * (2 * l0 / L1**2 - 2 * L1 / l0**2)
        return p.m_H * p.g + p.E * p.A / p.l_b * qy + 2 * f0 * h / d0

    from scipy import optimize  # here: an import of scipy.optimize costs 0.2 s of every replay's start

    return float(optimize.brentq(residual, -1e-3, 1e-3, xtol=1e-16))


def neutral_equilibrium(params: TPlatformParams) -> tuple[F64, F64, bool]:
    """Zero-voltage equilibrium q-bar of (4.41) near q = 0 (shifted when asymmetric)."""
    p = params.to_vector()
    q0 = np.array([0.0, 0.0, 0.0])
    return full_equilibrium(p, np.zeros(2), q0)


def _reduced_newton(p: F64, u: F64, r0: F64, max_iter: int = 60) -> tuple[F64, bool]:
    """Damped Newton on the reduced gradient from r0 (2x2 solve and norms written out: it runs per EKF reset)."""
    r = r0.copy()
    g, H = np.empty(2), np.empty((2, 2))
    scale = 1e2  # N vs N m: alpha-gradient in N m times 100 ~ N per cm

    def size() -> float:
        return math.hypot(g[0], g[1] * scale)

    for _ in range(max_iter):
        kernels.reduced_gradient(r, u, p, g)
        kernels.reduced_hessian(r, u, p, H)
        det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
        if det == 0.0 or not math.isfinite(det):
            return r, False
        step = np.array([(H[0, 1] * g[1] - H[1, 1] * g[0]) / det, (H[1, 0] * g[0] - H[0, 0] * g[1]) / det])
        m0 = size()
        t = 1.0
        while t > 1e-6:
            rn = r + t * step
            kernels.reduced_gradient(rn, u, p, g)
            m = size()
            if m < m0 or m < 1e-12:
                break
            t *= 0.5
        r = rn
        if abs(step[0] * t) < 1e-13 and abs(step[1] * t) < 1e-11:
            kernels.reduced_gradient(r, u, p, g)
            return r, bool(size() < 1e-7)
    kernels.reduced_gradient(r, u, p, g)
    return r, bool(size() < 1e-7)


def reduced_gradient_grid(p: F64, u: F64, qx: F64, alpha: F64) -> F64:
    """Gradient of the reduced landscape on a grid, shape (len(alpha), len(qx), 2)."""
    out = np.empty((len(alpha), len(qx), 2))
    g = np.empty(2)
    r = np.empty(2)
    for i, a in enumerate(alpha):
        r[1] = a
        for k, x in enumerate(qx):
            r[0] = x
            kernels.reduced_gradient(r, u, p, g)
            out[i, k] = g
    return out


def reduced_potential_grid(p: F64, u: F64, qx: F64, alpha: F64) -> F64:
    """Reduced landscape V(q(r)) on a grid, shape (len(alpha), len(qx)) [J]."""
    out = np.empty((len(alpha), len(qx)))
    r = np.empty(2)
    for i, a in enumerate(alpha):
        r[1] = a
        for k, x in enumerate(qx):
            r[0] = x
            out[i, k] = kernels.reduced_potential(r, u, p)
    return out


def reduced_critical_points(
    params: TPlatformParams | F64,
    dv: float,
    *,
    box: tuple[tuple[float, float], tuple[float, float]] = DEFAULT_BOX,
    n_grid: int = 61,
) -> list[Equilibrium]:
    """All critical points of the reduced landscape V(q(r), u(dv)) inside ``box``, eq. (4.28).

    Every grid cell in which both gradient components change sign seeds a Newton
    iteration on the exact reduced Hessian; converged points inside the box are
    merged when closer than 1e-6 m / 1e-5 rad and sorted by alpha.
    """
    p = params.to_vector() if isinstance(params, TPlatformParams) else params
    u = dv_to_u(dv)
    qx = np.linspace(*box[0], n_grid)
    al = np.linspace(*box[1], n_grid)
    G = reduced_gradient_grid(p, u, qx, al)
    seeds = []
    for i in range(n_grid - 1):
        for k in range(n_grid - 1):
            cell = G[i : i + 2, k : k + 2]
            if (cell[..., 0].min() <= 0 <= cell[..., 0].max()) and (cell[..., 1].min() <= 0 <= cell[..., 1].max()):
                seeds.append(np.array([0.5 * (qx[k] + qx[k + 1]), 0.5 * (al[i] + al[i + 1])]))
    found: list[F64] = []
    H = np.empty((2, 2))
    q = np.empty(3)
    result = []
    for s in seeds:
        r, ok = _reduced_newton(p, u, s)
        if not ok or not (box[0][0] <= r[0] <= box[0][1] and box[1][0] <= r[1] <= box[1][1]):
            continue
        if any(abs(r[0] - f[0]) < 1e-6 and abs(r[1] - f[1]) < 1e-5 for f in found):
            continue
        found.append(r)
        kernels.reduced_hessian(r, u, p, H)
        eigs = np.linalg.eigvalsh(0.5 * (H + H.T))
        kernels.reduced_q(r, p, q)
        result.append(
            Equilibrium(
                "reduced", dv, (float(q[0]), float(q[1]), float(q[2])), tuple(map(float, eigs)), _classify(eigs)
            )
        )
    result.sort(key=lambda e: e.q[2])
    return result


def full_from_reduced(params: TPlatformParams | F64, eq: Equilibrium) -> Equilibrium | None:
    """The full-model (4.27) equilibrium found by Newton from a reduced one (Fig. 4.4 check)."""
    p = params.to_vector() if isinstance(params, TPlatformParams) else params
    q, eigs, ok = full_equilibrium(p, dv_to_u(eq.dv), np.array(eq.q))
    if not ok:
        return None
    return Equilibrium("full", eq.dv, (float(q[0]), float(q[1]), float(q[2])), tuple(map(float, eigs)), _classify(eigs))


def equilibrium_map(
    params: TPlatformParams, dv_grid: F64, *, with_full: bool = True, n_grid: int = 41
) -> list[Equilibrium]:
    """Equilibria of the reduced (4.28) and full (4.27) model over Delta v (Fig. 4.4 / 4.5).

    Both are searched independently on the same box, so their agreement is a check.
    """
    p = params.to_vector()
    out: list[Equilibrium] = []
    for dv in dv_grid:
        out.extend(reduced_critical_points(p, float(dv), n_grid=n_grid))
        if with_full:
            out.extend(full_critical_points(p, float(dv), n_grid=n_grid))
    return out


def switching_voltages(params: TPlatformParams, *, dv_max: float = 3000.0, n: int = 121) -> dict[str, float | None]:
    """Delta v at which each stable well of the reduced model disappears (saddle-node).

    Sweeps Delta v on a grid, counts the stable minima, and refines each change of
    the count by bisection. Returns {"to_negative_alpha": dv, "to_positive_alpha": dv}
    (None when no switch happens within +-dv_max) and "bistable_at_zero".
    """
    p = params.to_vector()

    def minima(dv: float) -> list[Equilibrium]:
        return [e for e in reduced_critical_points(p, dv, n_grid=41) if e.stable]

    zero = minima(0.0)
    out: dict[str, float | None] = {"to_negative_alpha": None, "to_positive_alpha": None}
    out["bistable_at_zero"] = float(len(zero) >= 2)
    if len(zero) < 2:
        return out
    for sign in (+1.0, -1.0):
        lo, hi = 0.0, None
        for dv in np.linspace(0, dv_max, n)[1:]:
            if len(minima(sign * dv)) < 2:
                hi = float(dv)
                break
            lo = float(dv)
        if hi is None:
            continue
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            if len(minima(sign * mid)) < 2:
                hi = mid
            else:
                lo = mid
        remaining = minima(sign * hi)
        key = "to_negative_alpha" if remaining and remaining[0].q[2] < 0 else "to_positive_alpha"
        out[key] = sign * hi
    return out


def hessian_criterion(params: TPlatformParams | F64, q_guess: F64 | None = None) -> tuple[float, F64, bool]:
    """Bistability criterion (4.30)/(4.41): min eigenvalue of H_V at the neutral equilibrium.

    The neutral equilibrium is the zero-voltage critical point of the full model nearest
    the origin: Newton from ``q_guess`` (default q = 0) first; if that fails or leaves
    |alpha| < 10 deg, the critical points of the condensed full model in a small box
    around the origin are searched and the saddle nearest the origin taken (else the
    nearest point). Returns (min eigenvalue, q-bar, found). Negative: bistable.
    """
    p = params.to_vector() if isinstance(params, TPlatformParams) else params
    u = np.zeros(2)
    q, eigs, ok = full_equilibrium(p, u, np.zeros(3) if q_guess is None else q_guess)
    if ok and abs(q[2]) < math.radians(30.0):
        return float(eigs[0]), q, True
    box = ((-6e-3, 6e-3), (math.radians(-12.0), math.radians(12.0)))
    pts = full_critical_points(p, 0.0, box=box, n_grid=15) or full_critical_points(p, 0.0, n_grid=21)
    if not pts:
        return float(eigs[0]), q, False
    saddles = [e for e in pts if not e.stable]
    best = min(saddles or pts, key=lambda e: abs(e.q[2]))
    return min(best.hessian_eigenvalues), np.array(best.q), True


def full_critical_points(
    params: TPlatformParams | F64,
    dv: float,
    *,
    box: tuple[tuple[float, float], tuple[float, float]] = DEFAULT_BOX,
    n_grid: int = 41,
) -> list[Equilibrium]:
    """All critical points of the full model's V(q, u(dv)) with (q_x, alpha) in ``box``, eq. (4.27).

    Same grid-seeded search as :func:`reduced_critical_points`, on the condensed
    gradient (q_y at its exact balance), refined by :func:`full_equilibrium`.
    """
    p = params.to_vector() if isinstance(params, TPlatformParams) else params
    u = dv_to_u(dv)
    qx = np.linspace(*box[0], n_grid)
    al = np.linspace(*box[1], n_grid)
    G = np.full((n_grid, n_grid, 2), np.nan)
    q = np.zeros(3)
    for i, a in enumerate(al):
        q[1] = 0.0
        for k, x in enumerate(qx):
            q[0], q[2] = x, a
            g, _S, _H, ok = condensed_gradient_hessian(p, u, q)
            if ok:
                G[i, k] = g
    seeds = []
    for i in range(n_grid - 1):
        for k in range(n_grid - 1):
            cell = G[i : i + 2, k : k + 2]
            if np.isnan(cell).any():
                continue
            if (cell[..., 0].min() <= 0 <= cell[..., 0].max()) and (cell[..., 1].min() <= 0 <= cell[..., 1].max()):
                seeds.append(np.array([0.5 * (qx[k] + qx[k + 1]), 0.0, 0.5 * (al[i] + al[i + 1])]))
    result: list[Equilibrium] = []
    for s0 in seeds:
        qs, eigs, ok = full_equilibrium(p, u, s0)
        if not ok or not (box[0][0] <= qs[0] <= box[0][1] and box[1][0] <= qs[2] <= box[1][1]):
            continue
        if any(abs(qs[0] - e.q[0]) < 1e-6 and abs(qs[2] - e.q[2]) < 1e-5 for e in result):
            continue
        result.append(
            Equilibrium(
                "full", dv, (float(qs[0]), float(qs[1]), float(qs[2])), tuple(map(float, eigs)), _classify(eigs)
            )
        )
    result.sort(key=lambda e: e.q[2])
    return result


def with_param(p: F64, **values: float) -> F64:
    """Copy of a parameter vector with entries replaced by name (see PARAM_NAMES)."""
    out = p.copy()
    for k, v in values.items():
        out[PARAM_NAMES.index(k)] = v
    return out

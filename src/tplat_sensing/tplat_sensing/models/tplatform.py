"""T-Platform model of thesis chapter 4: the readable reference implementation.

Plain numpy, one function per equation, hand-derived gradients. The compiled
kernels in :mod:`tplat_sensing.models.kernels` are generated symbolically from
the same equations (:mod:`tplat_sensing.models.codegen`); tests check that both
agree and that every gradient equals finite differences of its energy.

Coordinates q = [q_x, q_y, alpha] (m, m, rad) of the top-plate centre of mass,
eq. (4.3); full state x = [q, q_dot] (4.19); reduced configuration
r = [q_x, alpha] and state xi = [r, r_dot] (4.22)-(4.26). Inputs
u = [v_DE1^2, v_DE2^2] in V^2 (4.13). An optional external generalized force
w = [F_x, F_y, M_z] (N, N, N m) acts on the top plate's centre of mass.

Readings of printed inconsistencies (details in docs/design-notes.md):
* (4.13): the electrical term is taken once per DEA, outside the sum over h, and
  the Yeoh term carries L_1j (as (3.62) with (3.59) corrected).
* (4.18): gamma_ej includes eta_b, as (4.13)/(3.62) do: gamma_ej = C_0j / (2 L_1j).
* (4.17) vs (4.19): dV_DE/dq = J^T (F_DE - Gamma_e u); (4.19)'s sign and J^T are right.
* (4.15): eta_1 = eta_2 = eta_h of Table B.2.
* (4.38)-(4.40): the derivative of a length ||p - d|| - 2 l_cr divides by the pivot
  distance ||p - d||, not by the effective length l_DE0; the exact form is used.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tplat_sensing.params import TPlatformParams

__all__ = [
    "G_BCM",
    "P_BCM",
    "Q_BCM",
    "rotation",
    "pivot_vectors",
    "dea_lengths",
    "pivot_distances",
    "dea_length_jacobian",
    "dea_mechanical_force",
    "dea_capacitance",
    "beam_energy",
    "beam_gradient",
    "dea_potential",
    "potential",
    "potential_gradient",
    "damping_matrix",
    "full_rhs",
    "reduced_qy",
    "reduced_qy_derivatives",
    "q_of_r",
    "reduced_potential",
    "reduced_potential_gradient",
    "reduced_rhs",
    "reduced_lengths",
    "total_energy",
]

F64 = NDArray[np.float64]

# Beam constraint model matrices, eq. (4.12) (Awtar et al. 2010).
G_BCM = np.array([[12.0, -6.0], [-6.0, 4.0]])
P_BCM = np.array([[6.0 / 5.0, -1.0 / 10.0], [-1.0 / 10.0, 2.0 / 15.0]])
Q_BCM = np.array([[-1.0 / 700.0, 1.0 / 1400.0], [1.0 / 1400.0, -11.0 / 6300.0]])


def rotation(alpha: float) -> F64:
    """Planar rotation matrix R(alpha), eq. (4.2)."""
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[c, -s], [s, c]])


def pivot_vectors(q: ArrayLike, p: TPlatformParams) -> tuple[F64, F64]:
    """Vectors p_j - d_j from lower to upper DEA pivot, eqs. (4.4)-(4.6), as in (4.8)-(4.9) [m]."""
    qx, qy, alpha = np.asarray(q, float)
    R = rotation(alpha)
    e1 = np.array([qx + p.a_1, qy - p.b_1 + p.l_b + p.b_top / 2]) + R @ np.array([-p.w_1, p.b_top / 2 - p.v_1])
    e2 = np.array([qx - p.a_2, qy - p.b_2 + p.l_b + p.b_top / 2]) + R @ np.array([p.w_2, p.b_top / 2 - p.v_2])
    return e1, e2


def pivot_distances(q: ArrayLike, p: TPlatformParams) -> F64:
    """||p_j - d_j|| of :func:`pivot_vectors` for many poses at once: q (m, 3) -> (m, 2) [m].

    Rows equal ``np.hypot(*pivot_vectors(q_i, p)[j])`` to rounding (1e-17 m; the rotation is
    written out instead of a matrix product). The camera stub and the kinematic calibration use it.
    """
    q = np.asarray(q, float).reshape(-1, 3)
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    out = np.empty((len(q), 2))
    for j, (dx, dy, sx, sy) in enumerate(((p.a_1, -p.b_1, -p.w_1, p.b_top / 2 - p.v_1),
                                          (-p.a_2, -p.b_2, p.w_2, p.b_top / 2 - p.v_2))):  # fmt: skip
        ex = q[:, 0] + dx + c * sx - s * sy
        ey = q[:, 1] + dy + p.l_b + p.b_top / 2 + s * sx + c * sy
        out[:, j] = np.hypot(ex, ey)
    return out


def dea_lengths(q: ArrayLike, p: TPlatformParams) -> F64:
    """Effective DEA lengths l_DE(q) = ||p_j - d_j|| - 2 l_crj, eq. (4.7) [m]."""
    e1, e2 = pivot_vectors(q, p)
    return np.array([np.hypot(*e1) - 2 * p.l_cr1, np.hypot(*e2) - 2 * p.l_cr2])


def dea_length_jacobian(q: ArrayLike, p: TPlatformParams) -> F64:
    """J(q) = d l_DE / d q, eq. (4.16), shape (2, 3) [-, -, m/rad]."""
    alpha = float(np.asarray(q, float)[2])
    e1, e2 = pivot_vectors(q, p)
    dR = np.array([[-math.sin(alpha), -math.cos(alpha)], [math.cos(alpha), -math.sin(alpha)]])
    s1 = np.array([-p.w_1, p.b_top / 2 - p.v_1])
    s2 = np.array([p.w_2, p.b_top / 2 - p.v_2])
    J = np.empty((2, 3))
    for j, (e, s) in enumerate(((e1, s1), (e2, s2))):
        n = e / np.hypot(*e)
        J[j] = [n[0], n[1], n @ (dR @ s)]
    return J


def _yeoh_terms(l: float, j: int, p: TPlatformParams) -> tuple[float, float]:
    """(mechanical energy, mechanical force) of DEA j at length l; (4.13), (3.60)."""
    L1 = p.L_1[j]
    C = p.yeoh[j]
    inv = 2 * L1 / l + l**2 / L1**2 - 3
    area = p.dea_area(j)
    energy = area * L1 * (C[0] * inv + C[1] * inv**2 + C[2] * inv**3)
    dinv = 2 * l / L1**2 - 2 * L1 / l**2
    force = area * L1 * (C[0] + 2 * C[1] * inv + 3 * C[2] * inv**2) * dinv
    return energy, force


def dea_mechanical_force(l_de: ArrayLike, p: TPlatformParams) -> F64:
    """Hyperelastic DEA forces F_DE(l) = d/dl of the Yeoh term of (4.13), (3.60) [N]."""
    l = np.asarray(l_de, float)
    return np.array([_yeoh_terms(float(l[j]), j, p)[1] for j in range(2)])


def dea_capacitance(l_de: ArrayLike, p: TPlatformParams) -> F64:
    """SU capacitances C_j(l_j) = C_0j l_j / L_1j, eq. (3.57) [F]."""
    l = np.asarray(l_de, float)
    return np.array([p.dea_c0(j) * l[j] / p.L_1[j] for j in range(2)])


def _beam_coords(q: ArrayLike, p: TPlatformParams) -> tuple[float, F64]:
    qx, qy, alpha = np.asarray(q, float)
    ux = p.b_top / (2 * p.l_b) * (1 - math.cos(alpha)) + qy / p.l_b
    nu = np.array([-p.b_top / (2 * p.l_b) * math.sin(alpha) - qx / p.l_b, alpha])
    return ux, nu


def beam_energy(q: ArrayLike, p: TPlatformParams) -> float:
    """Beam constraint model energy V_b(q), eq. (4.12) [J]."""
    ux, nu = _beam_coords(q, p)
    den = p.I / (p.A * p.l_b**2) - nu @ Q_BCM @ nu
    return p.E * p.I / (2 * p.l_b) * (nu @ G_BCM @ nu + (ux + 0.5 * nu @ P_BCM @ nu) ** 2 / den)


def beam_gradient(q: ArrayLike, p: TPlatformParams) -> F64:
    """dV_b/dq by the chain rule through (u_x, nu) of (4.12), shape (3,) [N, N, N m]."""
    alpha = float(np.asarray(q, float)[2])
    ux, nu = _beam_coords(q, p)
    k = p.E * p.I / (2 * p.l_b)
    den = p.I / (p.A * p.l_b**2) - nu @ Q_BCM @ nu
    num = ux + 0.5 * nu @ P_BCM @ nu
    dV_dux = k * 2 * num / den
    dV_dnu = k * (2 * G_BCM @ nu + 2 * num / den * (P_BCM @ nu) + num**2 / den**2 * 2 * (Q_BCM @ nu))
    # d(ux)/dq and d(nu)/dq
    dux = np.array([0.0, 1 / p.l_b, p.b_top / (2 * p.l_b) * math.sin(alpha)])
    dnu = np.array([[-1 / p.l_b, 0.0, -p.b_top / (2 * p.l_b) * math.cos(alpha)], [0.0, 0.0, 1.0]])
    return dV_dux * dux + dV_dnu @ dnu


def dea_potential(q: ArrayLike, u: ArrayLike, p: TPlatformParams) -> float:
    """DEA potential (co)energy V_DE(q, u), eq. (4.13) read as (3.62) per DEA [J]."""
    l = dea_lengths(q, p)
    uu = np.asarray(u, float)
    total = 0.0
    for j in range(2):
        mech, _ = _yeoh_terms(float(l[j]), j, p)
        total += mech - p.gamma_e(j) * l[j] * uu[j]
    return total


def potential(q: ArrayLike, u: ArrayLike, p: TPlatformParams) -> float:
    """Total potential V(q, u) = m g q_y + V_b + V_DE, eq. (4.11) [J]."""
    return p.m_H * p.g * float(np.asarray(q, float)[1]) + beam_energy(q, p) + dea_potential(q, u, p)


def potential_gradient(q: ArrayLike, u: ArrayLike, p: TPlatformParams) -> F64:
    """dV/dq = [0, m g, 0] + dV_b/dq + J^T (F_DE - Gamma_e u), eqs. (4.17)-(4.19) [N, N, N m]."""
    l = dea_lengths(q, p)
    J = dea_length_jacobian(q, p)
    uu = np.asarray(u, float)
    f_dea = dea_mechanical_force(l, p) - np.array([p.gamma_e(0) * uu[0], p.gamma_e(1) * uu[1]])
    return np.array([0.0, p.m_H * p.g, 0.0]) + beam_gradient(q, p) + J.T @ f_dea


def damping_matrix(q: ArrayLike, p: TPlatformParams) -> F64:
    """D(q) = diag(d_x, d_y, d_alpha) + J^T diag(eta_j A_j / l_j) J, eq. (4.15)."""
    l = dea_lengths(q, p)
    J = dea_length_jacobian(q, p)
    visc = np.diag([p.eta_h[j] * p.dea_area(j) / l[j] for j in range(2)])
    return np.diag([p.d_x, p.d_y, p.d_alpha]) + J.T @ visc @ J


def mass_matrix(p: TPlatformParams) -> F64:
    """Constant inertia matrix M = diag(m_H, m_H, J_H), eq. (4.10)."""
    return np.diag([p.m_H, p.m_H, p.J_H])


def full_rhs(x: ArrayLike, u: ArrayLike, p: TPlatformParams, w: ArrayLike | None = None) -> F64:
    """Full 3-DoF dynamics x_dot = f_x(x, u), eq. (4.19), with optional external force w."""
    xx = np.asarray(x, float)
    q, qd = xx[:3], xx[3:]
    force = -potential_gradient(q, u, p) - damping_matrix(q, p) @ qd
    if w is not None:
        force = force + np.asarray(w, float)
    return np.concatenate([qd, force / np.array([p.m_H, p.m_H, p.J_H])])


def total_energy(x: ArrayLike, u: ArrayLike, p: TPlatformParams) -> float:
    """Kinetic + potential energy of the full model, (4.10)-(4.11) [J]."""
    xx = np.asarray(x, float)
    qd = xx[3:]
    return 0.5 * (p.m_H * (qd[0] ** 2 + qd[1] ** 2) + p.J_H * qd[2] ** 2) + potential(xx[:3], u, p)


# --------------------------------------------------------------------------- reduced model
def _reduced_gamma(p: TPlatformParams) -> F64:
    """Gamma = -l_b/2 P - tau_y l_b^3 / (E I) Q of eq. (4.21)."""
    return -p.l_b / 2 * P_BCM - p.tau_y * p.l_b**3 / (p.E * p.I) * Q_BCM


def reduced_qy(r: ArrayLike, p: TPlatformParams) -> float:
    """Vertical coupling q_y(q_x, alpha) at constant beam force tau_y, eq. (4.21) [m]."""
    qx, alpha = np.asarray(r, float)
    nu = np.array([-p.b_top / (2 * p.l_b) * math.sin(alpha) - qx / p.l_b, alpha])
    return float(nu @ _reduced_gamma(p) @ nu + p.tau_y * p.l_b / (p.E * p.A) - p.b_top / 2 * (1 - math.cos(alpha)))


def reduced_qy_derivatives(r: ArrayLike, p: TPlatformParams) -> tuple[float, F64, F64]:
    """q_y(r), its gradient (2,) and Hessian (2, 2) with respect to r = [q_x, alpha]."""
    qx, alpha = np.asarray(r, float)
    s, c = math.sin(alpha), math.cos(alpha)
    k = p.b_top / (2 * p.l_b)
    nu = np.array([-k * s - qx / p.l_b, alpha])
    Gam = _reduced_gamma(p)
    dnu = np.array([[-1 / p.l_b, -k * c], [0.0, 1.0]])  # d nu / d r
    qy = float(nu @ Gam @ nu + p.tau_y * p.l_b / (p.E * p.A) - p.b_top / 2 * (1 - c))
    grad = 2 * dnu.T @ Gam @ nu + np.array([0.0, -p.b_top / 2 * s])
    hess = 2 * dnu.T @ Gam @ dnu
    hess[1, 1] += 2 * (Gam @ nu)[0] * (k * s) - p.b_top / 2 * c  # d^2 nu_1 / d alpha^2 = k sin(alpha)
    return qy, grad, hess


def _coupling_jacobian(grad_qy: F64) -> F64:
    """J_qr = d q / d r of q(r) = [q_x, q_y(q_x, alpha), alpha], eq. (4.22), shape (3, 2), from grad q_y."""
    return np.array([[1.0, 0.0], [grad_qy[0], grad_qy[1]], [0.0, 1.0]])


def q_of_r(r: ArrayLike, p: TPlatformParams) -> F64:
    """q(r) = [q_x, q_y(q_x, alpha), alpha], eq. (4.22)."""
    qx, alpha = np.asarray(r, float)
    return np.array([qx, reduced_qy(r, p), alpha])


def reduced_potential(r: ArrayLike, u: ArrayLike, p: TPlatformParams) -> float:
    """Reduced potential V(q(r), u), the landscape of Fig. 4.2/4.3 and eq. (4.28) [J]."""
    return potential(q_of_r(r, p), u, p)


def reduced_potential_gradient(r: ArrayLike, u: ArrayLike, p: TPlatformParams) -> F64:
    """dV(q(r))/dr = J_qr^T dV/dq, eq. (4.28) [N, N m]."""
    _qy, grad_qy, _h = reduced_qy_derivatives(r, p)
    Jqr = _coupling_jacobian(grad_qy)
    return Jqr.T @ potential_gradient(q_of_r(r, p), u, p)


def reduced_rhs(xi: ArrayLike, u: ArrayLike, p: TPlatformParams, w: ArrayLike | None = None) -> F64:
    """Reduced 2-DoF dynamics xi_dot = f_xi(xi, u), eqs. (4.22)-(4.26).

    M_r = J_qr^T M J_qr (4.24), D_r = J_qr^T D J_qr (4.25), and the Coriolis term
    C_r r_dot = J_qr^T M (dJ_qr/dt) r_dot = m_H grad(q_y) (r_dot^T H_qy r_dot), which
    equals M_r_dot r_dot - 1/2 d(r_dot^T M_r r_dot)/dr of (4.23) for this M_r.
    """
    xx = np.asarray(xi, float)
    r, rd = xx[:2], xx[2:]
    _qy, grad_qy, hess_qy = reduced_qy_derivatives(r, p)
    Jqr = _coupling_jacobian(grad_qy)
    q = q_of_r(r, p)
    M = mass_matrix(p)
    Mr = Jqr.T @ M @ Jqr
    Dr = Jqr.T @ damping_matrix(q, p) @ Jqr
    coriolis = p.m_H * grad_qy * (rd @ hess_qy @ rd)
    gen_force = -Jqr.T @ potential_gradient(q, u, p)
    if w is not None:
        gen_force = gen_force + Jqr.T @ np.asarray(w, float)
    rdd = np.linalg.solve(Mr, gen_force - coriolis - Dr @ rd)
    return np.concatenate([rd, rdd])


def reduced_lengths(r: ArrayLike, p: TPlatformParams) -> F64:
    """Reduced measurement model zeta = h_xi(xi) = l_DE(q(r)), eq. (4.26) [m]."""
    return dea_lengths(q_of_r(r, p), p)


def reduced_length_jacobian(r: ArrayLike, p: TPlatformParams) -> F64:
    """d zeta / d r = J(q(r)) J_qr of eqs. (4.16), (4.22) and (4.26), shape (2, 2) [-, m/rad]."""
    _qy, grad_qy, _h = reduced_qy_derivatives(r, p)
    Jqr = _coupling_jacobian(grad_qy)
    return dea_length_jacobian(q_of_r(r, p), p) @ Jqr


def length_observability(r: ArrayLike, p: TPlatformParams, length_sigma: float = 35e-6) -> dict[str, Any]:
    """How well the two lengths (4.26) alone fix the pose r = [q_x, alpha]: the SVD of their Jacobian.

    ``weak_direction`` is the unit pose change [m, rad] the lengths see least. ``pose_sigma`` is the
    standard deviation of (q_x [m], alpha [rad]) from one sample of both lengths, each with noise
    ``length_sigma`` [m]: ``length_sigma sqrt(diag((J^T J)^-1))``. Where it is large, the pose along the
    weak direction comes from the model, not from the lengths: from the equilibrium that the dynamics
    (4.23) pull the state to. A disturbance the model lacks (a push) moves the platform along it unseen
    (docs/design-notes.md sec. 14, "the pushing floor").
    """
    J = reduced_length_jacobian(r, p)
    _u, s, vt = np.linalg.svd(J)
    weak = vt[1] * (1.0 if vt[1][0] >= 0 else -1.0)
    return {"singular_values": s, "condition": float(s[0] / s[1]) if s[1] > 0 else math.inf,
            "weak_direction": weak, "pose_sigma": length_sigma * np.sqrt(np.diag(np.linalg.inv(J.T @ J)))}  # fmt: skip

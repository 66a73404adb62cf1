"""An independent backbone model: the buckled steel strip as a discretised large-deflection (elastica) beam.

Written from beam mechanics, not from the beam constraint model (4.12) or the generated kernels.
The strip of length l_b, bending stiffness EI and axial stiffness EA is clamped at the base
(pointing up) and clamped to the top plate. It is cut into N segments of length h = l_b / N
with nodal tangent angles phi_0 .. phi_N (measured counter-clockwise from vertical, tangent
(-sin phi, cos phi)), phi_0 = 0 (base clamp) and phi_N = alpha (the plate's rotation); segment
k runs at the mean angle (phi_{k-1} + phi_k) / 2 and is stretched by a uniform axial strain
eps (the axial force varies along the buckled strip, but its strain is ~4e-5: second order).

    U_beam = EI / (2 h) sum_k (phi_k - phi_{k-1})^2 + EA l_b eps^2 / 2

The beam's tip carries the plate: with the plate centre b_top / 2 above the tip (as in the
model's geometry, sec. 4.1.1), q_x = x_tip - b_top/2 sin alpha, q_y = y_tip - l_b -
b_top/2 (1 - cos alpha). The total potential U_beam + m_H g q_y + V_DE(q, u) (4.13, the DEA
model of the estimators: kinematics (4.7) and coenergy (3.62)) is minimised over the free
angles, alpha and eps: a static equilibrium of the whole platform on the elastica backbone.
Newton on the gradient with a finite-difference Hessian; a solution is stable if the Hessian
is positive definite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.models import tplatform as tp
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]
EPS_SCALE = 1e-4  # the axial-strain unknown is eps / EPS_SCALE (conditioning)


def dea_and_gravity_gradient(q: F64, u: F64, p: TPlatformParams) -> F64:
    """d/dq of m_H g q_y + V_DE(q, u): gravity and the DEA forces J^T (F_DE - Gamma_e u), (4.16)-(4.18)."""
    l = tp.dea_lengths(q, p)
    J = tp.dea_length_jacobian(q, p)
    f = tp.dea_mechanical_force(l, p) - np.array([p.gamma_e(0) * u[0], p.gamma_e(1) * u[1]])
    return np.array([0.0, p.m_H * p.g, 0.0]) + J.T @ f


def dea_and_gravity_potential(q: F64, u: F64, p: TPlatformParams) -> float:
    return p.m_H * p.g * float(q[1]) + tp.dea_potential(q, u, p)


@dataclass
class ElasticaSolution:
    q: F64  # plate pose (q_x, q_y, alpha)
    phi: F64  # nodal angles phi_0 .. phi_N
    eps: float  # axial strain
    stable: bool
    converged: bool
    min_eig: float  # of the scaled Hessian
    axial_load: float  # [N] compressive force along the strip at the base, EA (-eps) ... from the tip force
    iterations: int


class ElasticaBackbone:
    """The platform on an N-segment elastica strip; :meth:`equilibrium` solves the statics."""

    def __init__(self, params: TPlatformParams, n: int = 40) -> None:
        if n < 2:
            raise ValueError("need at least 2 segments")
        self.p = params
        self.n = n
        self.h = params.l_b / n
        self.EI = params.E * params.I
        self.EA = params.E * params.A

    # z = [phi_1 .. phi_{N-1}, alpha, eps / EPS_SCALE]
    def _unpack(self, z: F64) -> tuple[F64, float]:
        phi = np.concatenate([[0.0], z[: self.n]])
        return phi, float(z[self.n]) * EPS_SCALE

    def pose(self, z: F64) -> F64:
        phi, eps = self._unpack(z)
        m = 0.5 * (phi[1:] + phi[:-1])
        s = self.h * (1.0 + eps)
        x_tip, y_tip = -s * np.sum(np.sin(m)), s * np.sum(np.cos(m))
        a, b = phi[-1], self.p.b_top / 2
        return np.array([x_tip - b * math.sin(a), y_tip - self.p.l_b - b * (1 - math.cos(a)), a])

    def load_potential(self, q: F64, u: F64) -> float:
        """What loads the strip through the plate: gravity and the DEAs (a subclass may apply other loads)."""
        return dea_and_gravity_potential(q, u, self.p)

    def load_gradient(self, q: F64, u: F64) -> F64:
        return dea_and_gravity_gradient(q, u, self.p)

    def energy(self, z: F64, u: F64) -> float:
        phi, eps = self._unpack(z)
        bend = self.EI / (2 * self.h) * float(np.sum(np.diff(phi) ** 2))
        return bend + 0.5 * self.EA * self.p.l_b * eps**2 + self.load_potential(self.pose(z), u)

    def gradient(self, z: F64, u: F64) -> F64:
        n, h = self.n, self.h
        phi, eps = self._unpack(z)
        m = 0.5 * (phi[1:] + phi[:-1])
        s = h * (1.0 + eps)
        q = self.pose(z)
        gq = self.load_gradient(q, u)
        dphi = np.diff(phi)
        g = np.zeros(n + 1)
        # bending: d/dphi_j of EI/(2h) sum (phi_k - phi_{k-1})^2, j = 1..N
        gb = np.zeros(n + 1)
        gb[:-1] += dphi
        gb[1:] -= dphi
        g_bend = -self.EI / h * gb[1:]  # d/dphi_1..phi_N (phi_0 fixed)
        # d(x_tip, y_tip)/dphi_j: phi_j enters m_j and m_{j+1} with weight 1/2
        cm, sm = np.cos(m), np.sin(m)
        dx = -0.5 * s * (cm + np.r_[cm[1:], 0.0])  # j = 1..N (for j = N only m_N)
        dy = -0.5 * s * (sm + np.r_[sm[1:], 0.0])
        a, b = phi[-1], self.p.b_top / 2
        dqx, dqy = dx.copy(), dy.copy()
        dqx[-1] -= b * math.cos(a)
        dqy[-1] -= b * math.sin(a)
        g[:n] = g_bend + gq[0] * dqx + gq[1] * dqy
        g[n - 1] += gq[2]  # q_alpha = phi_N
        # axial strain
        x_tip, y_tip = -s * np.sum(sm), s * np.sum(cm)
        g[n] = (self.EA * self.p.l_b * eps + (gq[0] * x_tip + gq[1] * y_tip) / (1.0 + eps)) * EPS_SCALE
        return g

    def _hessian(self, z: F64, u: F64) -> F64:
        k = len(z)
        H = np.empty((k, k))
        step = 1e-7
        for i in range(k):
            dz = np.zeros(k)
            dz[i] = step
            H[:, i] = (self.gradient(z + dz, u) - self.gradient(z - dz, u)) / (2 * step)
        return 0.5 * (H + H.T)

    def initial_guess(self, q: F64) -> F64:
        """A strip shape whose tip carries the plate near pose q: phi(s) = alpha s/l + c sin(pi s/l), c fitted."""
        alpha = float(q[2])
        s_nodes = np.linspace(0.0, 1.0, self.n + 1)
        target = float(q[0]) + self.p.b_top / 2 * math.sin(alpha)  # x_tip wanted

        def tip_x(c: float) -> float:
            phi = alpha * s_nodes + c * np.sin(math.pi * s_nodes)
            m = 0.5 * (phi[1:] + phi[:-1])
            return -self.h * float(np.sum(np.sin(m)))

        lo, hi = -3.0, 3.0
        f_lo = tip_x(lo) - target
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            f_mid = tip_x(mid) - target
            if (f_mid > 0) == (f_lo > 0):
                lo, f_lo = mid, f_mid
            else:
                hi = mid
        c = 0.5 * (lo + hi)
        phi = alpha * s_nodes + c * np.sin(math.pi * s_nodes)
        return np.concatenate([phi[1:], [0.0]])

    def equilibrium(self, u: F64, z0: F64, *, max_iter: int = 200, tol: float = 1e-9) -> tuple[ElasticaSolution, F64]:
        """A local minimum of the total potential from z0; returns the solution and its z.

        Modified Newton: the (finite-difference) Hessian with its eigenvalues made positive
        (|lambda|, at least 1e-8 of the largest) gives a descent direction even near a saddle,
        and an Armijo line search on the energy keeps every step downhill, so the iteration
        ends in a minimum (a well), not at the saddle between wells, as plain Newton on the
        gradient does. Variables are scaled by the Hessian's diagonal.
        """
        z = np.asarray(z0, float).copy()
        u = np.asarray(u, float)
        e = self.energy(z, u)
        g = self.gradient(z, u)
        scale = max(self.EI / self.p.l_b, 1e-30)
        it = 0
        converged = False
        while it < max_iter:
            it += 1
            if np.linalg.norm(g) / scale < tol:
                converged = True
                break
            H = self._hessian(z, u)
            d = np.sqrt(np.abs(np.diag(H))) + 1e-30
            Hs = H / d[:, None] / d[None, :]
            lam, V = np.linalg.eigh(Hs)
            lam = np.maximum(np.abs(lam), 1e-8 * np.max(np.abs(lam)))
            dz = -(V @ ((V.T @ (g / d)) / lam)) / d
            t = 1.0
            slope = float(g @ dz)
            while t > 1e-10:
                z_new = z + t * dz
                e_new = self.energy(z_new, u)
                if e_new <= e + 1e-4 * t * slope:
                    break
                t *= 0.5
            else:  # no decrease left at round-off: converged if the gradient is small
                converged = np.linalg.norm(g) / scale < 1e3 * tol
                break
            step = float(np.max(np.abs(t * dz * d))) / max(float(np.max(np.abs(z * d))), 1e-300)
            z, e = z_new, e_new
            g = self.gradient(z, u)
            if step < 1e-13:
                converged = np.linalg.norm(g) / scale < 1e3 * tol
                break
        H = self._hessian(z, u)
        d = np.sqrt(np.abs(np.diag(H))) + 1e-300
        eig = np.linalg.eigvalsh(H / d[:, None] / d[None, :])
        phi, eps = self._unpack(z)
        sol = ElasticaSolution(q=self.pose(z), phi=phi, eps=eps, stable=bool(eig.min() > 0), converged=converged,
                               min_eig=float(eig.min()), axial_load=float(-self.EA * eps), iterations=it)  # fmt: skip
        return sol, z


def refine(z: F64, n_from: int, n_to: int) -> F64:
    """The nodal angles of an n_from-segment solution interpolated onto n_to segments (a warm start)."""
    phi = np.concatenate([[0.0], z[:n_from]])
    s_from, s_to = np.linspace(0, 1, n_from + 1), np.linspace(0, 1, n_to + 1)
    return np.concatenate([np.interp(s_to, s_from, phi)[1:], [z[n_from]]])

"""Readable reference of the continuous-discrete EKF (5.5)-(5.9), for checking the compiled kernel.

Plain numpy, one step at a time, on the readable models of
:mod:`tplat_sensing.models.tplatform`: f from ``reduced_rhs`` (4.26) or ``full_rhs``
(4.19), h from ``reduced_lengths`` / ``dea_lengths`` (4.7). The exact Jacobians A (5.7)
and C (5.9) come from the symbolic derivation (:mod:`tplat_sensing.models._generated`,
run as plain Python here). ``tests/test_pose.py`` checks that
:func:`tplat_sensing.estimators.ekf.run` gives the same states and covariances.
About 1000 times slower than the kernel. Euler and RK4 (P through the RK4
transition of the linearisation at the step's start, as in the kernel; EKF2's RK4 step split
where it is beyond RK4's stability, by the kernel's rule with numpy's eigenvalues) only.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.estimators.ekf import RK4_STIFF_LIMIT
from tplat_sensing.models import _generated as gen
from tplat_sensing.models import tplatform as tp
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]


def rk4_transition(A: F64, t: float) -> F64:
    """Phi = R(tA), R the RK4 stability polynomial: RK4 applied to Phi_dot = A Phi over t."""
    return sum(np.linalg.matrix_power(t * A, k) / math.factorial(k) for k in range(5))


class ReferenceEkf:
    """x, P of EKF2 (state [q_x, alpha, q_x_dot, alpha_dot]) or EKF3 (state [q, q_dot]).

    ``augment``: the state goes on with d = [d_x, d_alpha], an external generalised force that enters
    (4.26) as J_qr^T [d_x, 0, d_alpha] (EKF2) or (4.19) as [d_x, 0, d_alpha] (EKF3), and b, a bias of
    each DEA's length (z = l_DE + b), all random walks (:data:`tplat_sensing.estimators.ekf.EKF2_AUGMENTED`,
    :data:`~tplat_sensing.estimators.ekf.EKF3_AUGMENTED`).
    ``moment_map`` (c_0, c_1, ..) and ``moment_map_range``: the beam-error moment g(alpha) = sum_k c_k a^k,
    a = alpha clipped to the range, added to d_alpha (:data:`tplat_sensing.estimators.ekf.N_PARAMS`).
    """

    def __init__(self, params: TPlatformParams, estimator: str, s_f: F64, s_h: F64, gate: float = np.inf,
                 augment: bool = False, moment_map: tuple[float, ...] = (),
                 moment_map_range: tuple[float, float] = (-1.5, 1.5)) -> None:  # fmt: skip
        self.params, self.p = params, params.to_vector()
        self.reduced = estimator == "ekf2"
        self.augment = augment
        self.m = 4 if self.reduced else 6  # the model's own states
        self.n = self.m + 4 if augment else self.m
        self.S_f, self.S_h = np.diag(np.asarray(s_f, float)), np.diag(np.asarray(s_h, float))
        self.gate = gate
        self.g = np.polynomial.Polynomial(moment_map if moment_map else [0.0])
        self.g_range = moment_map_range

    def _g(self, alpha: float) -> tuple[float, float]:
        """g(alpha) and dg/dalpha: constant beyond the map's range."""
        lo, hi = self.g_range
        a = min(max(alpha, lo), hi)
        return float(self.g(a)), (float(self.g.deriv()(a)) if lo <= alpha <= hi else 0.0)

    def _w(self, x: F64) -> F64:
        if not self.augment:
            return np.zeros(3)
        m = self.m
        return np.array([x[m], 0.0, x[m + 1] + (self._g(x[1])[0] if self.reduced else 0.0)])

    def f(self, x: F64, u: F64) -> F64:
        """State derivative (5.6a): the reduced (4.26) or full (4.19) model; d and b are constant."""
        if self.augment:
            model = tp.reduced_rhs if self.reduced else tp.full_rhs
            return np.r_[model(x[: self.m], u, self.params, self._w(x)), np.zeros(4)]
        return tp.reduced_rhs(x, u, self.params) if self.reduced else tp.full_rhs(x, u, self.params)

    def A(self, x: F64, u: F64) -> F64:
        """A = df/dx (5.7), exact; augmented, df/dd = [0; M_r^-1] with M_r = J_qr^T M J_qr (4.24), or
        [0; M^-1 E] with E = [e_x, e_alpha] for the full model."""
        if self.augment and not self.reduced:
            f6, A6 = np.empty(6), np.empty((6, 6))
            gen.full_rhs_jacobian(x[:6], u, self._w(x), self.p, f6, A6)
            A = np.zeros((10, 10))
            A[:6, :6] = A6
            A[3:6, 6:8] = np.linalg.inv(tp.mass_matrix(self.params)) @ np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
            return A
        if self.augment:
            f4, A4 = np.empty(4), np.empty((4, 4))
            gen.reduced_rhs_jacobian(x[:4], u, self._w(x), self.p, f4, A4)
            _qy, grad_qy, _hess = tp.reduced_qy_derivatives(x[:2], self.params)
            Jqr = np.array([[1.0, 0.0], [grad_qy[0], grad_qy[1]], [0.0, 1.0]])
            A = np.zeros((8, 8))
            A[:4, :4] = A4
            A[2:4, 4:6] = np.linalg.inv(Jqr.T @ tp.mass_matrix(self.params) @ Jqr)
            A[:4, 1] += A[:4, 5] * self._g(x[1])[1]  # the moment map: df/dalpha += df/dd_alpha g'(alpha)
            return A
        f, A = np.empty(self.n), np.empty((self.n, self.n))
        (gen.reduced_rhs_jacobian if self.reduced else gen.full_rhs_jacobian)(x, u, np.zeros(3), self.p, f, A)
        return A

    def h(self, x: F64) -> F64:
        """Measurement model: DEA lengths (4.7) at q(r) (4.22) or q (plus the bias when augmented)."""
        if self.augment:
            q_lengths = tp.reduced_lengths(x[:2], self.params) if self.reduced else tp.dea_lengths(x[:3], self.params)
            return q_lengths + x[self.m + 2 : self.m + 4]
        return tp.reduced_lengths(x[:2], self.params) if self.reduced else tp.dea_lengths(x[:3], self.params)

    def C(self, x: F64) -> F64:
        """C = dh/dx (5.9), exact; zero on the rates (and the force), the identity on the bias."""
        C = np.zeros((2, self.n))
        if self.reduced:
            J = np.empty((2, 2))
            gen.reduced_length_jacobian(x[:2], self.p, J)
            C[:, :2] = J
            if self.augment:
                C[:, 6:8] = np.eye(2)
        else:
            C[:, :3] = tp.dea_length_jacobian(x[:3], self.params)
            if self.augment:
                C[:, 8:10] = np.eye(2)
        return C

    def pdot(self, A: F64, P: F64) -> F64:
        """Covariance derivative (5.6b): A P + P A^T + S_f."""
        return A @ P + P @ A.T + self.S_f

    def predict(self, x: F64, P: F64, u: F64, h: float, integrator: str) -> tuple[F64, F64]:
        A = self.A(x, u)
        if integrator == "euler":
            return x + h * self.f(x, u), P + h * self.pdot(A, P)
        if self.reduced:  # EKF2's RK4 beyond its stability (the DEAs' fast damping mode): k equal sub-steps
            lam_h = float(np.max(np.abs(np.linalg.eigvals(A[2:4, 2:4])))) * h
            if lam_h > RK4_STIFF_LIMIT:
                k = math.ceil(2.0 * lam_h / RK4_STIFF_LIMIT)
                for _ in range(k):
                    x, P = self._rk4(x, P, u, h / k, self.A(x, u))
                return x, P
        return self._rk4(x, P, u, h, A)

    def _rk4(self, x: F64, P: F64, u: F64, h: float, A: F64) -> tuple[F64, F64]:
        """One RK4 step on x; P through the RK4 transition of A, the linearisation at the step's start."""
        k1 = self.f(x, u)
        k2 = self.f(x + h / 2 * k1, u)
        k3 = self.f(x + h / 2 * k2, u)
        k4 = self.f(x + h * k3, u)
        # P through the RK4 transition of the linearisation; Q_d = int Phi(s) S_f Phi(s)^T ds by Simpson's rule
        Phi, Phh = rk4_transition(A, h), rk4_transition(A, h / 2)
        Q = h / 6 * (self.S_f + 4 * Phh @ self.S_f @ Phh.T + Phi @ self.S_f @ Phi.T)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), Phi @ P @ Phi.T + Q

    def update(self, x: F64, P: F64, z: F64) -> tuple[F64, F64, float]:
        """Kalman gain (5.8a-b) and the Joseph form (5.8c); a measurement beyond the gate changes nothing."""
        C = self.C(x)
        y = z - self.h(x)
        S = C @ P @ C.T + self.S_h
        nis = float(y @ np.linalg.solve(S, y))
        if not nis <= self.gate:
            return x, P, nis
        K = P @ C.T @ np.linalg.inv(S)
        IKC = np.eye(self.n) - K @ C
        return x + K @ y, IKC @ P @ IKC.T + K @ self.S_h @ K.T, nis

    def run(self, x: F64, P: F64, z: F64, u: F64, h: float, integrator: str) -> tuple[F64, F64]:
        """Predict then update at each step; returns the posterior states and covariances."""
        xs, Ps = np.empty((len(z), self.n)), np.empty((len(z), self.n, self.n))
        for k in range(len(z)):
            x, P = self.predict(x, P, u[k], h, integrator)
            x, P, _nis = self.update(x, P, z[k])
            xs[k], Ps[k] = x, P
        return xs, Ps

"""The elastica backbone in the dynamic plant: the strip's wrench on the plate, and the plant's step with it.

:mod:`tplat_sim.elastica` solves the statics of the whole platform on a discretised strip. The
dynamic plant needs something else: at every mechanics step, the force and moment that the strip
exerts on the plate for a *given* plate pose q (both ends clamped), and their Jacobian. Written
from rod mechanics (Kirchhoff's extensible elastica, no shear), not from (4.12) or the generated
model:

    x' = -(1 + eps) sin phi,  y' = (1 + eps) cos phi,  EI phi' = m,  m' = (1 + eps)(n_x cos phi + n_y sin phi),
    eps = (-n_x sin phi + n_y cos phi) / EA,

along the strip's reference arc length s in [0, l_b], phi the tangent angle from vertical (tangent
(-sin phi, cos phi), as in :mod:`tplat_sim.elastica`). n is the force that the part beyond s exerts
on the part before it: constant along the strip (its weight is neglected, as in the BCM), and at
the tip the force of the plate on the strip; m is the bending moment of the same pair. Clamped at
the base (x = y = phi = 0), the unknowns are theta = (n_x, n_y, m(0)); shooting with Newton matches
the tip to the plate's clamp: r_tip = (q_x + b sin alpha, q_y + l_b + b (1 - cos alpha)) with
b = b_top / 2, and phi(l_b) = alpha. The tangent (variational) equations integrated alongside give
the 3 x 3 sensitivity S = d(tip)/d theta, hence Newton's steps and the stiffness. On the plate the
strip acts with F = -n at the tip and the moment -m(l_b); as generalised forces on (q_x, q_y, alpha):

    Q = (-n_x, -n_y, -m(l_b) - b (n_x cos alpha + n_y sin alpha)),  K = dQ/dq from S^-1 d(tip)/dq.

Q is -dU/dq of the strip's strain energy U = int m^2 / (2 EI) + T^2 / (2 EA) ds at its equilibrium
shape (tested). RK4 with ``segments`` steps along s.

In the plant (:func:`tplat_sim.plant.advance_sampled` with a strip), the generated full model
(4.19) runs with E = 0, which removes the BCM's energy (4.12) and nothing else, and the strip's
wrench enters as an external generalised force: a Taylor model Q + K (q - q_l), re-solved at the
step's predicted midpoint when that has moved by more than :data:`RELINEARISE` from q_l
(:func:`step_with_strip`), and taken implicitly in the SDIRK3 step (:func:`sdirk3_step_affine`): the
strip's axial stiffness is as stiff as the BCM's (|lambda| ~ 1e4 1/s), which an explicit force would
not survive at 0.5 ms.

Table B.2 was identified with the BCM on the real robot (sec. 4.3.3), so its EI and l_cr are effective
BCM values; on the elastica they put the wells at +-36 deg instead of the BCM's +21 / -14 deg
(``tplat analyze backbone``). The elastica plant therefore uses EI x :data:`EI_SCALE` (the least-squares
fit of EI and both l_cr to the nominal robot's BCM wells and switching voltages, :func:`fit_backbone`),
and each robot's l_cr re-identified so that it switches where its BCM twin does
(:func:`elastica_robot`; docs/design-notes.md sec. 12).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.jit import njit
from tplat_sensing.models.kernels import kernels as _kernels
from tplat_sensing.models.stiff import external_force, lu_factor, lu_solve, sdirk3_step_linearised
from tplat_sensing.params import PARAM_NAMES, TPlatformParams
from tplat_sim.rig_config import ELASTICA_EI_SCALE

F64 = NDArray[np.float64]

#: integration steps along the strip (RK4): 20 -> 40 moves the 0-V wells by 0.005 deg (tested < 0.01)
SEGMENTS = 20
#: EI of the elastica plant = EI_SCALE x Table B.2's EI (the BCM-identified value); :func:`fit_backbone`
EI_SCALE = ELASTICA_EI_SCALE
#: [m] the l_cr1, l_cr2 shifts of that fit (nominal Gen. B); the start of each robot's own (:func:`elastica_robot`)
NOMINAL_L_CR_SHIFT = (-0.167e-3, -0.131e-3)
#: [m, m, rad] the plant re-solves the strip when a step's midpoint is this far from the last linearisation point
#: (per coordinate), else it keeps that Taylor model: its force error is ~ Q'' d^2 / 2, below 1e-5 N (tested against 0)
RELINEARISE = (1e-6, 2e-7, 1e-4)
#: length of the plant's strip state: the shooting's (15, :func:`strip_wrench`) and the last linearisation (16)
STATE_SIZE = 31
#: index of E in TPlatformParams.to_vector (the BCM's stiffness; 0 removes (4.12) from the generated model)
_E_INDEX = PARAM_NAMES.index("E")
_NEWTON_MAX = 30
#: [m, m, rad] a tip residual below which one more Newton step is the last: its error is ~|r|^2 / l_b, < 1e-12 m
_ACCEPT_TOL = np.array([1e-7, 1e-7, 1e-6])

_full_rhs = _kernels.full_rhs
_full_rhs_jacobian = _kernels.full_rhs_jacobian
_full_gradient = _kernels.full_gradient
_full_hessian = _kernels.full_hessian


def strip_constants(params: TPlatformParams, ei_scale: float = EI_SCALE, segments: int = SEGMENTS,
                    relinearise: tuple[float, float, float] = RELINEARISE) -> F64:  # fmt: skip
    """The strip's constants for the kernels: [EI, EA, l_b, b_top / 2, segments, relinearise (3)]."""
    if segments < 2:
        raise ValueError("need at least 2 segments")
    return np.array([params.E * params.I * ei_scale, params.E * params.A, params.l_b, params.b_top / 2,
                     float(segments), *relinearise])  # fmt: skip


def mechanics_vector(params: TPlatformParams) -> F64:
    """The kernels' parameter vector with E = 0: the full model (4.19) without the BCM's energy (4.12)."""
    p = params.to_vector()
    p[_E_INDEX] = 0.0
    return p


@njit(cache=True, error_model="numpy")
def _strip_rhs(z: F64, Z: F64, nx: float, ny: float, EI: float, EA: float, dz: F64, dZ: F64) -> None:
    """d/ds of the strip's state z = (x, y, phi, m, U) and of its tangents Z (4, 3) w.r.t. (n_x, n_y, m_0)."""
    s = math.sin(z[2])
    c = math.cos(z[2])
    T = -nx * s + ny * c  # tension
    e1 = 1.0 + T / EA
    g = nx * c + ny * s
    dz[0] = -e1 * s
    dz[1] = e1 * c
    dz[2] = z[3] / EI
    dz[3] = e1 * g
    dz[4] = z[3] * z[3] / (2.0 * EI) + T * T / (2.0 * EA)
    de_dphi = (-nx * c - ny * s) / EA
    x_phi = -de_dphi * s - e1 * c
    y_phi = de_dphi * c - e1 * s
    m_phi = de_dphi * g + e1 * (ny * c - nx * s)
    for k in range(3):
        dp = Z[2, k]
        dZ[0, k] = x_phi * dp
        dZ[1, k] = y_phi * dp
        dZ[2, k] = Z[3, k] / EI
        dZ[3, k] = m_phi * dp
    dZ[0, 0] += s * s / EA
    dZ[1, 0] += -s * c / EA
    dZ[3, 0] += -s / EA * g + e1 * c
    dZ[0, 1] += -s * c / EA
    dZ[1, 1] += c * c / EA
    dZ[3, 1] += c / EA * g + e1 * s


@njit(cache=True, error_model="numpy")
def strip_shoot(theta: F64, const: F64, z: F64, Z: F64) -> None:
    """Integrate the strip from its clamped base with theta = (n_x, n_y, m_0): z = (x, y, phi, m, U) and Z at the tip.

    Classical RK4 in ``const[4]`` steps; z and Z (4, 3) are written in place (no allocation per step).
    """
    EI, EA, lb = const[0], const[1], const[2]
    n = int(const[4])
    h = lb / n
    nx, ny = theta[0], theta[1]
    z[:] = 0.0
    z[3] = theta[2]
    Z[:, :] = 0.0
    Z[3, 2] = 1.0
    k = np.empty((4, 5))
    K = np.empty((4, 4, 3))
    zt = np.empty(5)
    Zt = np.empty((4, 3))
    c_in = (0.0, 0.5, 0.5, 1.0)
    w_out = (h / 6.0, h / 3.0, h / 3.0, h / 6.0)
    for _ in range(n):
        for st in range(4):
            if st == 0:
                _strip_rhs(z, Z, nx, ny, EI, EA, k[0], K[0])
            else:
                a = c_in[st] * h
                for i in range(5):
                    zt[i] = z[i] + a * k[st - 1, i]
                for i in range(4):
                    for j in range(3):
                        Zt[i, j] = Z[i, j] + a * K[st - 1, i, j]
                _strip_rhs(zt, Zt, nx, ny, EI, EA, k[st], K[st])
        for i in range(5):
            z[i] += w_out[0] * k[0, i] + w_out[1] * k[1, i] + w_out[2] * k[2, i] + w_out[3] * k[3, i]
        for i in range(4):
            for j in range(3):
                Z[i, j] += w_out[0] * K[0, i, j] + w_out[1] * K[1, i, j] + w_out[2] * K[2, i, j] + w_out[3] * K[3, i, j]


@njit(cache=True, error_model="numpy")
def strip_wrench(q: F64, state: F64, const: F64, Q: F64, K: F64) -> int:
    """The strip's generalised force Q (3,) on the plate at pose q and K = dQ/dq (3, 3).

    ``state`` (>= 15,): the shooting unknowns theta = (n_x, n_y, m_0), the pose they were solved for
    and d theta/dq there (row-major). Newton starts from theta + d theta/dq (q - q_prev), a guess
    second order in the pose's change, and the state holds the new solution afterwards. A fresh
    state (:func:`new_state`) has d theta/dq = 0. Returns Newton's iterations, or -1 if it did not converge.
    """
    lb, b = const[2], const[3]
    ca, sa = math.cos(q[2]), math.sin(q[2])
    tip = np.array([q[0] + b * sa, q[1] + lb + b * (1.0 - ca), q[2]])
    theta = state[:3]
    for i in range(3):
        theta[i] += (state[6 + 3 * i] * (q[0] - state[3]) + state[7 + 3 * i] * (q[1] - state[4])
                     + state[8 + 3 * i] * (q[2] - state[5]))  # fmt: skip
    z = np.empty(5)
    Z = np.empty((4, 3))
    S = np.empty((3, 3))
    piv = np.zeros(3, dtype=np.int64)
    r = np.empty(3)
    it = 0
    while True:
        strip_shoot(theta, const, z, Z)
        small = True
        for i in range(3):
            r[i] = tip[i] - z[i]
            if not abs(r[i]) <= _ACCEPT_TOL[i]:  # NaN is not converged
                small = False
        for i in range(3):
            for j in range(3):
                S[i, j] = Z[i, j]
        if not lu_factor(S, piv):
            return -1
        lu_solve(S, piv, r)  # r is now Newton's step
        for i in range(3):
            theta[i] += r[i]
        it += 1
        if small:  # the step left an error of order |r|^2: take the tip moment to first order in the step
            z[3] += Z[3, 0] * r[0] + Z[3, 1] * r[1] + Z[3, 2] * r[2]
            break
        if it >= _NEWTON_MAX:
            return -1
    # dtheta/dq = S^-1 d(tip)/dq, column by column
    D = np.empty((3, 3))
    col = np.empty(3)
    Eq = np.array([[1.0, 0.0, b * ca], [0.0, 1.0, b * sa], [0.0, 0.0, 1.0]])
    for j in range(3):
        for i in range(3):
            col[i] = Eq[i, j]
        lu_solve(S, piv, col)
        for i in range(3):
            D[i, j] = col[i]
    for i in range(3):
        state[3 + i] = q[i]
        for j in range(3):
            state[6 + 3 * i + j] = D[i, j]
    nx, ny, ml = theta[0], theta[1], z[3]
    Q[0] = -nx
    Q[1] = -ny
    Q[2] = -ml - b * (nx * ca + ny * sa)
    for j in range(3):
        dml = Z[3, 0] * D[0, j] + Z[3, 1] * D[1, j] + Z[3, 2] * D[2, j]
        K[0, j] = -D[0, j]
        K[1, j] = -D[1, j]
        K[2, j] = -dml - b * (D[0, j] * ca + D[1, j] * sa)
    K[2, 2] += -b * (-nx * sa + ny * ca)
    return it


def new_state(theta: F64, q: F64) -> F64:
    """A strip state (:data:`STATE_SIZE`) from shooting unknowns theta solved at pose q (no sensitivity or
    linearisation yet)."""
    st = np.zeros(STATE_SIZE)
    st[:3] = theta
    st[3:6] = q
    return st


# --------------------------------------------------------------------------- the plant's step
@njit(cache=True, error_model="numpy")
def sdirk3_step_affine(x: F64, u: F64, w0: F64, K: F64, p: F64, h: float, scale: F64, minv: F64) -> int:
    """One step of :func:`tplat_sensing.models.stiff.sdirk3_step` with the external force w0 + K q, implicit in q.

    The Jacobian of the simplified Newton iterations gets K's term (dq_ddot/dq += M^-1 K), so a
    stiff external force (the elastica strip's) is as stable as the model's own; the step itself is
    the shared :func:`~tplat_sensing.models.stiff.sdirk3_step_linearised`. Returns Newton iterations, or -1.
    """
    f = np.empty(6)
    A = np.empty((6, 6))
    w = np.empty(3)
    external_force(x, w0, K, w)
    _full_rhs_jacobian(x, u, w, p, f, A)
    for i in range(3):
        for j in range(3):
            A[3 + i, j] += minv[i] * K[i, j]
    return sdirk3_step_linearised(x, u, w0, K, p, h, scale, f, A)


@njit(cache=True, error_model="numpy")
def step_with_strip(x: F64, u: F64, w: F64, p: F64, h: float, scale: F64, strip: F64, state: F64, minv: F64,
                    w0: F64, K: F64, xs: F64) -> int:  # fmt: skip
    """One plant step of h with the strip's wrench linearised near the step's predicted midpoint.

    q_m = q + h/2 q_dot. The strip's force over the step is the Taylor model Q(q_l) + K(q_l)(q - q_l)
    of the last linearisation point q_l, re-solved at q_l = q_m (:func:`strip_wrench`) when q_m is
    farther from q_l than ``strip[5:8]`` in any coordinate (0: every step); ``state`` (:data:`STATE_SIZE`)
    carries the shooting's warm start and q_l, Q, K. w0, K hold the affine force w0 + K q
    afterwards, with ``w`` added. If Newton fails, 4 steps of h/4 with the same force. Returns 0,
    1 (retried) or -1 (the strip or the step failed).
    """
    qm = np.empty(3)
    for i in range(3):
        qm[i] = x[i] + 0.5 * h * x[3 + i]
    fresh = state[15] != 1.0
    for i in range(3):
        if not abs(qm[i] - state[16 + i]) <= strip[5 + i]:
            fresh = True
    if fresh:
        Q = np.empty(3)
        if strip_wrench(qm, state, strip, Q, K) < 0:
            return -1
        state[15] = 1.0
        for i in range(3):
            state[16 + i] = qm[i]
            state[19 + i] = Q[i]
            for j in range(3):
                state[22 + 3 * i + j] = K[i, j]
    for i in range(3):
        for j in range(3):
            K[i, j] = state[22 + 3 * i + j]
    for i in range(3):
        w0[i] = w[i] + state[19 + i] - (K[i, 0] * state[16] + K[i, 1] * state[17] + K[i, 2] * state[18])
    xs[:] = x
    if sdirk3_step_affine(x, u, w0, K, p, h, scale, minv) >= 0:
        return 0
    x[:] = xs
    for _ in range(4):
        if sdirk3_step_affine(x, u, w0, K, p, h / 4.0, scale, minv) < 0:
            return -1
    return 1


# --------------------------------------------------------------------------- statics on the strip
@njit(cache=True, error_model="numpy")
def platform_newton(q: F64, u: F64, p_mech: F64, state: F64, const: F64, H: F64) -> int:
    """Newton in place on the platform's statics on the strip: Q_strip(q) = d(m g q_y + V_DE(q, u))/dq.

    The load's gradient and Hessian come from the generated full model with E = 0 (``p_mech``), the
    strip's wrench and stiffness from :func:`strip_wrench`. Steps are limited to 0.2 mm / 0.02 rad.
    H holds d(Q_strip - grad)/dq at the end (minus the total stiffness). Returns the iterations
    (> 0), -(iterations) if it did not converge in 400, or -2 if the shooting failed.
    """
    Q = np.empty(3)
    K = np.empty((3, 3))
    g = np.empty(3)
    Hl = np.empty((3, 3))
    lim = np.array([2e-4, 2e-4, 0.02])
    tol = np.array([1e-12, 1e-12, 1e-10])
    piv = np.zeros(3, dtype=np.int64)
    r = np.empty(3)
    for it in range(1, 401):
        if strip_wrench(q, state, const, Q, K) < 0:
            return -2
        _full_gradient(q, u, p_mech, g)
        _full_hessian(q, u, p_mech, Hl)
        for i in range(3):
            r[i] = -(Q[i] - g[i])
            for j in range(3):
                H[i, j] = K[i, j] - Hl[i, j]
        lu = H.copy()
        if not lu_factor(lu, piv):
            return -2
        lu_solve(lu, piv, r)
        t = 1.0
        for i in range(3):
            if abs(r[i]) * t > lim[i]:
                t = lim[i] / abs(r[i])
        done = t == 1.0
        for i in range(3):
            q[i] += t * r[i]
            if not abs(r[i]) < tol[i]:
                done = False
        if done:
            if strip_wrench(q, state, const, Q, K) < 0:
                return -2
            _full_hessian(q, u, p_mech, Hl)
            for i in range(3):
                for j in range(3):
                    H[i, j] = K[i, j] - Hl[i, j]
            return it
    return -400


@dataclass
class StripWell:
    q: F64  # plate pose (q_x, q_y, alpha) of the equilibrium
    state: F64  # the strip's shooting state there (:func:`strip_wrench`)
    stable: bool  # the total stiffness (strip + DEAs + gravity) is positive definite
    converged: bool
    iterations: int


_STATE_CACHE: dict[tuple, F64] = {}


class ElasticaStrip:
    """The strip of a parameter set with both ends clamped: wrench, energy and the platform's equilibria on it."""

    def __init__(self, params: TPlatformParams, ei_scale: float = EI_SCALE, segments: int = SEGMENTS) -> None:
        self.params = params
        self.const = strip_constants(params, ei_scale, segments)
        self.p_mech = mechanics_vector(params)  # gravity and the DEAs of the generated model, without (4.12)

    def initial_state(self, q: F64) -> F64:
        """A :func:`strip_wrench` state solved at pose q, robust far from any warm start.

        The discrete strip of :mod:`tplat_sim.elastica` (an energy minimisation, which does not need
        a good start) is held near q by stiff springs on the plate; its tip force and first
        segment's moment start the shooting at the pose it reached, which then moves to q by
        continuation (a step that fails is halved).
        """
        key = (tuple(self.const), self.params.b_top, tuple(np.asarray(q, float)))
        if key in _STATE_CACHE:  # the strip's state depends on the strip and q only (not on the DEAs)
            return _STATE_CACHE[key].copy()
        state = self._initial_state(np.asarray(q, float))
        if len(_STATE_CACHE) > 256:
            _STATE_CACHE.clear()
        _STATE_CACHE[key] = state.copy()
        return state

    def _initial_state(self, target: F64) -> F64:
        from tplat_sim.elastica import ElasticaBackbone

        p = self.params.replace(I=self.const[0] / self.params.E)
        k_spring = np.array([1e6, 1e7, 1e3])

        class _Held(ElasticaBackbone):
            def load_potential(self, qq: F64, u: F64) -> float:
                d = qq - target
                return 0.5 * float(k_spring @ (d * d))

            def load_gradient(self, qq: F64, u: F64) -> F64:
                return k_spring * (qq - target)

        eb = _Held(p, 40)
        sol, _z = eb.equilibrium(np.zeros(2), eb.initial_guess(target))
        F = -eb.load_gradient(sol.q, np.zeros(2))  # the springs' force on the plate = minus the strip's
        start = np.array(sol.q, float)
        state = new_state(np.array([F[0], F[1], p.E * p.I * (sol.phi[1] - sol.phi[0]) / eb.h]), start)
        Q, K = np.empty(3), np.empty((3, 3))
        t, dt = 0.0, 1.0
        while True:
            st = state.copy()
            t_new = min(1.0, t + dt)
            if strip_wrench(start + t_new * (target - start), st, self.const, Q, K) >= 0:
                state, t = st, t_new
                if t >= 1.0:
                    return state
                dt = min(1.0, 2.0 * dt)
            else:
                dt *= 0.5
                if dt < 1e-3:
                    raise RuntimeError(f"elastica strip: no shape found for q = {target}")

    def wrench(self, q: F64, state: F64 | None = None) -> tuple[F64, F64, F64]:
        """(Q, K, state) at pose q (``state``: a warm start, not changed); raises if the shooting does not converge."""
        q = np.ascontiguousarray(q, dtype=float)
        st = self.initial_state(q) if state is None else np.array(state, float)
        Q, K = np.empty(3), np.empty((3, 3))
        if strip_wrench(q, st, self.const, Q, K) < 0:
            raise RuntimeError(f"elastica strip: shooting did not converge at q = {q}")
        return Q, K, st

    def energy(self, q: F64, state: F64) -> float:
        """Strain energy U of the strip's equilibrium shape at q (``state``: a warm start)."""
        _Q, _K, st = self.wrench(q, state)
        z, Z = np.empty(5), np.empty((4, 3))
        strip_shoot(st[:3], self.const, z, Z)
        return float(z[4])

    def platform_equilibrium(self, u: F64, q0: F64, state0: F64 | None = None) -> StripWell:
        """Newton on Q_strip(q) - d(m g q_y + V_DE)/dq = 0 from q0 (:func:`platform_newton`); stable if the total
        stiffness is positive definite."""
        q = np.array(q0, float)
        state = self.initial_state(q) if state0 is None else np.array(state0, float)
        H = np.empty((3, 3))
        it = platform_newton(q, np.asarray(u, float), self.p_mech, state, self.const, H)
        if it == -2:
            raise RuntimeError(f"elastica strip: shooting did not converge near q = {q}")
        stable = it > 0 and bool(np.all(np.linalg.eigvalsh(-0.5 * (H + H.T)) > 0))
        return StripWell(q=q, state=state, stable=stable, converged=it > 0, iterations=abs(it))

    def wells(self, u: F64) -> list[StripWell]:
        """The platform's stable equilibria on the strip at u, from seeds across alpha = -40..40 deg."""
        found: list[StripWell] = []
        for a_deg in (-40.0, -25.0, -12.0, 12.0, 25.0, 40.0):
            q0 = np.array([-0.5e-3 * a_deg, -0.05e-3 * abs(a_deg), math.radians(a_deg)])
            try:
                w = self.platform_equilibrium(u, q0)
            except (RuntimeError, np.linalg.LinAlgError):
                continue
            if w.stable and w.converged and all(abs(w.q[2] - f.q[2]) > math.radians(0.5) for f in found):
                found.append(w)
        return sorted(found, key=lambda f: float(f.q[2]))

    def switch_voltage(self, well: StripWell, sign: float, v_max: float = 6000.0, step: float = 100.0) -> float | None:
        """The |Delta v| (sign ``sign``) at which ``well`` vanishes, by continuation and bisection to 2 V; None up to v_max.

        A well counts as gone when Newton loses it, it turns unstable, alpha changes sign, or it
        jumps by more than 8 deg in one step (as ``robot_build._switch_voltage`` on the BCM).
        """
        from tplat_sensing.models.equilibria import dv_to_u
        from tplat_sim.robot_build import first_loss

        side = math.copysign(1.0, float(well.q[2]))

        def alive(dv: float, w0: StripWell) -> tuple[bool, StripWell]:
            try:
                w = self.platform_equilibrium(dv_to_u(sign * dv), w0.q, w0.state)
            except (RuntimeError, np.linalg.LinAlgError):
                return False, w0
            ok = w.converged and w.stable and w.q[2] * side > 0 and abs(w.q[2] - w0.q[2]) < math.radians(8.0)
            return ok, w

        return first_loss(alive, well, step, v_max, 2.0)


def fit_backbone(params: TPlatformParams) -> dict[str, Any]:
    """Re-identify the strip for the elastica plant: EI scale and l_cr1, l_cr2 shifts, by least squares.

    Targets: what the BCM (4.12) with ``params`` says of the robot, which is what Table B.2 was
    identified to reproduce on the real one (sec. 4.3.3): the two 0-V wells' alpha (in deg) and the
    two switching voltages (in units of 100 V). Returns the fit and its residuals.
    """
    from scipy import optimize

    from tplat_sensing.models.equilibria import full_critical_points
    from tplat_sim.robot_build import _switch_voltage

    wells = sorted((e for e in full_critical_points(params, 0.0) if e.stable), key=lambda e: e.q[2])
    if len(wells) != 2:
        raise ValueError("the BCM robot must be bistable at 0 V")
    bcm_v = [_switch_voltage(params, np.asarray(w.q)) for w in wells]  # (volts, sign) from the negative, positive well
    if any(v is None for v, _s in bcm_v):
        raise ValueError("the BCM robot must switch from both wells")

    def residuals(x: F64) -> F64:
        cand = params.replace(l_cr1=params.l_cr1 + x[1] * 1e-3, l_cr2=params.l_cr2 + x[2] * 1e-3)
        strip = ElasticaStrip(cand, float(x[0]))
        res = []
        for w_bcm, (v_bcm, sign) in zip(wells, bcm_v, strict=True):
            w = strip.platform_equilibrium(np.zeros(2), np.asarray(w_bcm.q))
            ok = w.converged and w.stable and w.q[2] * w_bcm.q[2] > 0
            v = strip.switch_voltage(w, sign) if ok else None
            res.append(math.degrees(w.q[2] - w_bcm.q[2]) if ok else 30.0)
            res.append(((v if v is not None else 6000.0) - v_bcm) / 100.0)
        return np.array(res)

    sol = optimize.least_squares(residuals, np.array([EI_SCALE, 0.0, 0.0]), diff_step=[1e-3, 1e-2, 1e-2],
                                 bounds=([1.0, -1.0, -1.0], [4.0, 1.0, 1.0]), x_scale=[0.1, 0.1, 0.1])  # fmt: skip
    r = residuals(sol.x)
    return {"ei_scale": float(sol.x[0]), "d_l_cr1_mm": float(sol.x[1]), "d_l_cr2_mm": float(sol.x[2]),
            "alpha_error_deg": [float(r[0]), float(r[2])], "switch_error_v": [float(r[1] * 100), float(r[3] * 100)],
            "bcm_switch_v": [float(v) * s for v, s in bcm_v]}  # fmt: skip


#: [V] the elastica robot's switching voltages are matched to its BCM twin's within this
SWITCH_MATCH_V = 25.0
#: [m] l_cr shifts tried, nearest the fit's first, for a robot the elastica leaves with one well
_SHIFT_GRID = tuple(k * 0.1e-3 for k in range(-8, 5))


@functools.lru_cache(maxsize=64)
def elastica_robot(params: TPlatformParams, ei_scale: float = EI_SCALE) -> tuple[TPlatformParams, dict[str, Any]]:
    """The elastica twin of a (BCM-)parameter set: EI x ``ei_scale`` and l_cr1, l_cr2 re-identified on the elastica.

    ``params`` is what an identification with the BCM (4.12) gives of a robot; the robot itself has an
    elastica backbone. Its l_cr1, l_cr2 are found (Newton with finite differences in both, from the
    nominal fit's shifts, or from the nearest on a 0.1 mm grid where the elastica robot has two wells) so
    that it leaves each 0-V well at the switching voltage the BCM says,
    within :data:`SWITCH_MATCH_V`: a robot that switches where its model says it does, as assembly
    makes it (sec. 4.3.3). Its wells then sit where the elastica puts them: the beam-model error.
    Raises ValueError if the BCM robot is not bistable or no l_cr within +-1 mm matches.
    Memoised (a build takes seconds).
    """
    from tplat_sensing.models.equilibria import full_critical_points
    from tplat_sim.robot_build import _switch_voltage

    wells = sorted((e for e in full_critical_points(params, 0.0) if e.stable), key=lambda e: e.q[2])
    if len(wells) != 2:
        raise ValueError(f"{params.name}: the BCM robot is not bistable at 0 V")
    targets = [_switch_voltage(params, np.asarray(w.q)) for w in wells]  # (|dv|, sign) from the -, + well
    if any(v is None for v, _s in targets):
        raise ValueError(f"{params.name}: the BCM robot does not switch from both wells")

    def voltages(d: F64) -> tuple[F64, list[StripWell | None]]:
        cand = params.replace(l_cr1=params.l_cr1 + d[0], l_cr2=params.l_cr2 + d[1])
        strip = ElasticaStrip(cand, ei_scale)
        out, found = [], []
        for w_bcm, (v_bcm, sign) in zip(wells, targets, strict=True):
            w = strip.platform_equilibrium(np.zeros(2), np.asarray(w_bcm.q))
            ok = w.converged and w.stable and w.q[2] * w_bcm.q[2] > 0
            if not ok:  # from the BCM's well Newton went elsewhere: the elastica's own wells on that side
                side = [x for x in strip.wells(np.zeros(2)) if x.q[2] * w_bcm.q[2] > 0]
                ok = bool(side)
                if ok:
                    w = min(side, key=lambda x: abs(float(x.q[2] - w_bcm.q[2])))
            v = strip.switch_voltage(w, sign) if ok else 0.0  # no well: it is left at 0 V
            out.append((6000.0 if v is None else v) - float(v_bcm))
            found.append(w if ok else None)
        return np.array(out), found

    d = np.array(NOMINAL_L_CR_SHIFT)
    F, found = voltages(d)
    tried = 1
    if any(w is None for w in found):  # one well on the elastica at these l_cr: the bistable shifts nearest the fit's
        grid = sorted(((a, b) for a in _SHIFT_GRID for b in _SHIFT_GRID),
                      key=lambda ab: (ab[0] - d[0]) ** 2 + (ab[1] - d[1]) ** 2)  # fmt: skip
        for a, b in grid:
            tried += 1
            cand = params.replace(l_cr1=params.l_cr1 + a, l_cr2=params.l_cr2 + b)
            if len(ElasticaStrip(cand, ei_scale).wells(np.zeros(2))) == 2:
                d = np.array([a, b])
                F, found = voltages(d)
                break
    step = 0.02e-3
    J = np.empty((2, 2))
    for _ in range(12):
        if np.all(np.abs(F) <= SWITCH_MATCH_V):
            break
        for j in range(2):
            e = np.zeros(2)
            e[j] = step
            J[:, j] = (voltages(d + e)[0] - F) / step
            tried += 1
        try:
            dd = -np.linalg.solve(J, F)
        except np.linalg.LinAlgError:
            break
        dd = dd * min(1.0, 0.2e-3 / max(float(np.max(np.abs(dd))), 1e-300))  # at most 0.2 mm per step
        d = d + dd
        F, found = voltages(d)
        tried += 1
        step = max(0.005e-3, min(0.02e-3, float(np.max(np.abs(dd)))))
    if not np.all(np.abs(F) <= SWITCH_MATCH_V) or np.any(np.abs(d) > 1e-3):
        raise ValueError(f"{params.name}: no l_cr within +-1 mm makes the elastica robot switch where the BCM says "
                         f"(best miss {np.round(F).tolist()} V at l_cr shifts {np.round(d * 1e3, 3).tolist()} mm)")  # fmt: skip
    built = params.replace(l_cr1=params.l_cr1 + float(d[0]), l_cr2=params.l_cr2 + float(d[1]))
    record = {"ei_scale": ei_scale, "l_cr_shift_m": [float(d[0]), float(d[1])], "evaluations": tried,
              "switch_v": [float((F[i] + targets[i][0]) * targets[i][1]) for i in range(2)],
              "bcm_switch_v": [float(v * s) for v, s in targets],
              "wells_deg": [math.degrees(float(w.q[2])) if w is not None else None for w in found],
              "bcm_wells_deg": [math.degrees(float(w.q[2])) for w in wells]}  # fmt: skip
    return built, record

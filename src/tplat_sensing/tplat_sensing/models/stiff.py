"""Fixed-step L-stable integration of the full model (4.19): the simulated rig and the stiff EKF3.

The plant advances exactly one ADC sample (100 us) per step, so its output does
not depend on how samples are grouped into blocks (offline ``tplat sim`` and the
live hardware node produce the same samples). The full model is stiff: the
beam's axial mode reaches |lambda| ~ 1e4 1/s while the bending motion is ~1 1/s
(stiffness ratio (5.11)). An explicit method would need steps far below the
sample interval, so the rig uses the 3-stage SDIRK method of Alexander (1977):
L-stable, stiffly accurate, order 3. It uses simplified
Newton iterations on the exact Jacobian of the compiled kernels, with one LU
factorisation of (I - h gamma A) per step. ``tests/test_plant.py`` checks it
against scipy's adaptive Radau at tight tolerance.

EKF3 compiles the same step again (``estimators.ekf._for_ekf3``) with :data:`ESTIMATOR_STEP` set, the
variant of Hairer & Wanner, *Solving ODEs II*, sec. IV.8: each stage's Newton iteration starts from one
Newton step of the linearisation at the previous stage's solution (not from an explicit Euler guess,
the stiff axial mode's worst start), and the stages' slopes come from their solutions,
K_i = (Y_i - base_i) / (h gamma), not from another f(Y_i). The plant keeps the original bits.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.jit import njit
from tplat_sensing.models.kernels import kernels

F64 = NDArray[np.float64]

# Alexander (1977) 3-stage SDIRK: gamma is the root of x^3 - 3x^2 + 3x/2 - 1/6 in (1/6, 1/2)
GAMMA = 0.43586652150845899941601945
_B1 = -(6 * GAMMA**2 - 16 * GAMMA + 1) / 4
_B2 = (6 * GAMMA**2 - 20 * GAMMA + 5) / 4
A_TABLE = np.array([[GAMMA, 0.0, 0.0], [(1 - GAMMA) / 2, GAMMA, 0.0], [_B1, _B2, GAMMA]])

_full_rhs = kernels.full_rhs
_full_rhs_jacobian = kernels.full_rhs_jacobian
_full_lengths = kernels.full_lengths
_full_length_jacobian = kernels.full_length_jacobian

# scale of each state component for the Newton convergence test [m, m, rad, m/s, m/s, rad/s]
STATE_SCALE = np.array([1e-9, 1e-12, 1e-9, 1e-7, 1e-9, 1e-6])

#: False: the plant's step (bags depend on its bits). EKF3's copy of the step is compiled with True
#: (a compile-time constant to numba): the linearised predictor and the slopes from the stages' solutions.
ESTIMATOR_STEP = False


@njit(cache=True, error_model="numpy")
def lu_factor(a: F64, piv: NDArray[np.int64]) -> bool:
    """In-place LU factorisation with partial pivoting (small dense matrices)."""
    n = a.shape[0]
    for k in range(n):
        p = k
        m = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > m:
                m = abs(a[i, k])
                p = i
        if m == 0.0:
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                a[k, j], a[p, j] = a[p, j], a[k, j]
        for i in range(k + 1, n):
            a[i, k] /= a[k, k]
            f = a[i, k]
            for j in range(k + 1, n):
                a[i, j] -= f * a[k, j]
    return True


@njit(cache=True, error_model="numpy")
def lu_solve(lu: F64, piv: NDArray[np.int64], b: F64) -> None:
    """Solve in place with the factors of :func:`lu_factor`."""
    n = lu.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        for j in range(i):
            b[i] -= lu[i, j] * b[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            b[i] -= lu[i, j] * b[j]
        b[i] /= lu[i, i]


#: no stiffness of the external force (:func:`external_force`): w = w0, the BCM plant's and EKF3's steps
NO_STIFFNESS = np.zeros((0, 3))


@njit(cache=True, error_model="numpy")
def external_force(y: F64, w0: F64, K: F64, w: F64) -> None:
    """w = w0 + K y[:3], the affine generalised force of one step (an empty K: w = w0)."""
    if K.shape[0] == 0:
        for i in range(3):
            w[i] = w0[i]
        return
    for i in range(3):
        w[i] = w0[i] + K[i, 0] * y[0] + K[i, 1] * y[1] + K[i, 2] * y[2]


@njit(cache=True, error_model="numpy")
def _stage(x_base: F64, y: F64, u: F64, w0: F64, K: F64, w: F64, p: F64, hg: float, lu: F64,
           piv: NDArray[np.int64], f: F64, r: F64, scale: F64) -> int:  # fmt: skip
    """Solve y = x_base + h gamma f(y) by simplified Newton, with the force w0 + K y (:func:`external_force`; w:
    scratch); y holds the start guess. Returns iterations or -1."""
    for it in range(12):
        external_force(y, w0, K, w)
        _full_rhs(y, u, w, p, f)
        for i in range(6):
            r[i] = x_base[i] + hg * f[i] - y[i]
        lu_solve(lu, piv, r)
        err = 0.0
        for i in range(6):
            y[i] += r[i]
            e = abs(r[i]) / scale[i]
            if not e <= err:  # a NaN correction counts as not converged (``e > err`` let it pass as converged)
                err = e
        if err < 1e-3:
            return it + 1
    return -1


@njit(cache=True, error_model="numpy")
def sdirk3_step(x: F64, u: F64, w: F64, p: F64, h: float, scale: F64) -> int:
    """Advance x (in place) by one step h of x_dot = f_x(x, u) + w. Returns Newton iterations or -1.

    Alexander's 3-stage SDIRK (L-stable, stiffly accurate, order 3): stage i solves
    Y_i = x + h sum_{j<i} a_ij K_j + h gamma f(Y_i); x_new = Y_3.
    """
    f = np.empty(6)
    A = np.empty((6, 6))
    _full_rhs_jacobian(x, u, w, p, f, A)
    return sdirk3_step_linearised(x, u, w, NO_STIFFNESS, p, h, scale, f, A)


@njit(cache=True, error_model="numpy")
def sdirk3_step_linearised(x: F64, u: F64, w0: F64, K: F64, p: F64, h: float, scale: F64, f: F64, A: F64) -> int:
    """:func:`sdirk3_step` given f(x) and A = df/dx at x (EKF3 has them already); f is overwritten (scratch).

    The external force is w0 + K q (:func:`external_force`), implicit in q: a stiff one (the elastica
    strip's, ``tplat_sim.elastica_plant``) is as stable as the model's own when A holds its term
    (dq_ddot/dq += M^-1 K). :data:`NO_STIFFNESS`: the constant w0.
    """
    w = np.empty(3)
    lu = np.empty((6, 6))
    piv = np.zeros(6, dtype=np.int64)
    r = np.empty(6)
    hg = h * GAMMA
    for i in range(6):
        for j in range(6):
            lu[i, j] = -hg * A[i, j]
        lu[i, i] += 1.0
    if not lu_factor(lu, piv):
        return -1
    Ks = np.empty((2, 6))  # the first two stages' slopes (the third's is not needed)
    base = np.empty(6)
    y = np.empty(6)
    total = 0
    for st in range(3):
        for i in range(6):
            acc = x[i]
            for j in range(st):
                acc += h * A_TABLE[st, j] * Ks[j, i]
            base[i] = acc
            slope = f[i] if st == 0 else Ks[st - 1, i]
            if ESTIMATOR_STEP:  # residual of y = base + h gamma f(y) linearised at x or the last stage's y
                r[i] = acc - (x[i] if st == 0 else y[i]) + hg * slope
            else:
                y[i] = acc + hg * slope  # predictor
        if ESTIMATOR_STEP:
            lu_solve(lu, piv, r)
            for i in range(6):
                y[i] = (x[i] if st == 0 else y[i]) + r[i]
        n_it = _stage(base, y, u, w0, K, w, p, hg, lu, piv, f, r, scale)
        if n_it < 0:
            return -1
        total += n_it
        if st == 2:  # stiffly accurate: x_new = Y_3, whose slope is never needed
            break
        if ESTIMATOR_STEP:
            for i in range(6):
                Ks[st, i] = (y[i] - base[i]) / hg
        else:
            external_force(y, w0, K, w)
            _full_rhs(y, u, w, p, f)
            for i in range(6):
                Ks[st, i] = f[i]
    for i in range(6):
        x[i] = y[i]
    return total


@njit(cache=True, error_model="numpy")
def step_with_retry(x: F64, u: F64, w: F64, p: F64, h: float, scale: F64, xs: F64) -> int:
    """One SDIRK3 step of h in place; if Newton fails, 4 steps of h/4 from the same start.

    Returns 0, 1 (it was retried) or -1 (even the substeps failed). ``xs`` is scratch (6,).
    """
    xs[:] = x
    if sdirk3_step(x, u, w, p, h, scale) >= 0:
        return 0
    x[:] = xs
    for _ in range(4):
        if sdirk3_step(x, u, w, p, h / 4.0, scale) < 0:
            return -1
    return 1


@njit(cache=True, error_model="numpy")
def record_step(x: F64, p: F64, k: int, states: F64, lengths: F64, length_rates: F64, l: F64, J: F64) -> None:
    """Row k of the outputs of :func:`advance`: the state, the DEA lengths (4.7) and their rates J q_dot (4.16).

    ``l`` (2,) and ``J`` (2, 3) are scratch; they hold the lengths and Jacobian at x afterwards.
    """
    states[k] = x
    _full_lengths(x[:3], p, l)
    _full_length_jacobian(x[:3], p, J)
    for j in range(2):
        lengths[k, j] = l[j]
        length_rates[k, j] = J[j, 0] * x[3] + J[j, 1] * x[4] + J[j, 2] * x[5]


@njit(cache=True, error_model="numpy")
def advance(x: F64, u_steps: F64, w_steps: F64, p: F64, h: float, scale: F64,
            states: F64, lengths: F64, length_rates: F64) -> int:  # fmt: skip
    """Advance over len(u_steps) steps; write the state, DEA lengths and their rates after each step.

    A step that fails to converge is retried as 4 substeps (and reported: returns the
    number of such retries, or -1 if even substeps fail).
    """
    n = u_steps.shape[0]
    l = np.empty(2)
    J = np.empty((2, 3))
    retries = 0
    xs = np.empty(6)
    for k in range(n):
        u = u_steps[k]
        w = w_steps[k]
        r = step_with_retry(x, u, w, p, h, scale, xs)
        if r < 0:
            return -1
        retries += r
        record_step(x, p, k, states, lengths, length_rates, l, J)
    return retries

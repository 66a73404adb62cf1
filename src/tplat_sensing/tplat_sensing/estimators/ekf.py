"""Continuous-discrete extended Kalman filter of the T-Platform, thesis eqs. (5.5)-(5.9).

EKF2 runs on the reduced model (4.26), state xi = [q_x, alpha, q_x_dot, alpha_dot].
EKF3 runs on the full model (4.19), state x = [q, q_dot]. Either may carry optional
random-walk states after its own (an external force, a length bias: :data:`EKF2_AUGMENTED`,
:data:`EKF3_AUGMENTED`). Input: u = squared
actuation voltages (injection removed, from the actuator-level stage).
Measurement: z = DEA lengths l_DE. The A (5.7) and C (5.9) Jacobians are exact:
they come from the symbolic kernels.

Prediction (5.6) over one update interval h:

* ``euler``: x += h f; P += h (A P + P A^T + S_f), the thesis' FWE. For P it is
  unstable wherever h |lambda_i + lambda_j| > 2: EKF2's stiff mode (-1468 1/s) gets
  there below about 1.5 kHz although x is stable down to 740 Hz. P then loses
  definiteness, which :func:`run` reports as divergence (sec. 5.2.4: FWE "starts to
  produce reasonable estimates only at 3.2 kHz").
* ``rk4``: classic RK4 on x; P through the RK4 transition Phi of the linearisation
  at the prior, P+ = Phi P Phi^T + Q_d (:func:`_rk4_covariance`: RK4 on the
  variational equation; RK4 on (5.6b) itself loses definiteness at 1 kHz). One
  f + A and three f evaluations per step. EKF2 has a written-out path
  (:func:`_predict_reduced_rk4`, :func:`_update_reduced`: generated covariance
  transition, fused lengths and C, fast-math f and A; the same filter to rounding).
  EKF2's RK4 step is split into equal sub-steps where the model's fast damping mode
  puts it beyond RK4's stability (:data:`RK4_STIFF_LIMIT`, :func:`rk4_substeps`): that
  mode's rate grows with |alpha| and, on stiffer drawn robots, passes 2.785 / h at 1 kHz
  near alpha = 19.5 deg. Elsewhere the step is the single step, bit for bit.
* ``rk45``: Dormand-Prince 5(4) on x and P together (P rides on the same stages),
  with error control on both (``rk45_tol``; P's error relative to sqrt(P_ii P_mm)).
  Sub-steps are taken as the error estimate demands (sec. 5.2.4).
* ``sdirk``: for stiff dynamics (EKF3 at 1 kHz, beyond the thesis, which needed
  RK4 at 25.6 kHz): x by the L-stable SDIRK3 of :mod:`tplat_sensing.models.stiff`
  (full model only). P by the implicit-Euler transition Phi = (I - h A)^-1, so
  P+ = Phi (P + h S_f) Phi^T, which is stable for any step (from one LU of I - h A,
  without forming Phi).

Update (5.8): Joseph form (5.8c). The innovation is gated by its normalised
squared value (NIS) against ``gate``: a rejected measurement changes neither x
nor P. Non-finite measurements or inputs are rejected before use. P is
symmetrised after every step. Divergence: the mean NIS over the last
``divergence_window`` updates exceeds ``divergence_nis``, or x leaves the
platform's physical range (:func:`state_plausible`), or P turns non-finite. The kernel then stops and reports it; the caller resets to the
model's equilibrium (:class:`tplat_sensing.estimators.pose.PoseEstimator`).
"""

from __future__ import annotations

import math
import types
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.flags import EkfFlag
from tplat_sensing.jit import njit
from tplat_sensing.models import stiff
from tplat_sensing.models.kernels import kernels
from tplat_sensing.models.stiff import NO_STIFFNESS, STATE_SCALE, lu_factor, lu_solve
from tplat_sensing.params import PARAM_NAMES

F64 = NDArray[np.float64]

INTEGRATORS = {"euler": 0, "rk4": 1, "rk45": 2, "sdirk": 3}
MODELS = {"ekf2": 0, "ekf3": 1}
#: kernel model code of EKF2 augmented with random-walk states (issue 10, part 2):
#: x = [q_x, alpha, q_x_dot, alpha_dot, d_x, d_alpha, b_1, b_2]. d = [d_x, d_alpha] is an external
#: generalised force on r = (q_x, alpha) of (4.22) [N, N m] (pushes, the DEAs' hysteresis stress),
#: entering (4.26) as J_qr^T w with w = [d_x, 0, d_alpha]; b_j is a bias of DEA j's length [m]
#: (the length map's error), z = l_DE(q(r)) + b. A state with zero variance and zero noise is
#: inactive: its row and column of P stay exactly zero (identity row of the transition, zero gain),
#: and the definiteness check leaves it out (:func:`_is_pd`).
EKF2_AUGMENTED = 2
N_AUGMENTED = 8
#: the optional states (EkfConfig.augment) and their indices in EKF2's augmented state (:func:`augment_indices`)
AUGMENT_STATES = {"force": (4,), "moment": (5,), "bias": (6, 7)}
#: kernel model code of EKF3 augmented with the same random-walk states:
#: x = [q_x, q_y, alpha, q_x_dot, q_y_dot, alpha_dot, d_x, d_alpha, b_1, b_2]. d enters the full model (4.19)
#: as the external generalised force w = [d_x, 0, d_alpha] on q, so df/dd = [0; M^-1 e_x, M^-1 e_alpha] with
#: the constant M = diag(m_H, m_H, J_H) of (4.10); z = l_DE(q) + b. Inactive states as in EKF2's. No moment map:
#: it is EKF2's calibration of the reduced model's beam error.
EKF3_AUGMENTED = 3
N_AUGMENTED3 = 10
_I_M_H, _I_J_H = PARAM_NAMES.index("m_H"), PARAM_NAMES.index("J_H")
#: the augmented kernel's p: the model's parameters (:data:`tplat_sensing.params.PARAM_NAMES`), then, if the
#: filter has a beam-error moment map (issue 9), [alpha_lo, alpha_hi, c_0, c_1, ..]: g(alpha) = sum_k c_k a^k
#: [N m] with a = alpha clipped to [alpha_lo, alpha_hi] [rad] (the range it was fitted on; constant beyond).
#: The moment on alpha is then d_alpha + g(alpha): a model error that depends on the pose (a backbone that
#: is not the BCM (4.12)), where the random walk d_alpha takes up what g leaves. Nothing after the
#: parameters: g = 0.
N_PARAMS = len(PARAM_NAMES)


def model_code(estimator: str, augment: tuple[str, ...] = ()) -> int:
    """The kernel's model code of an estimator; with any ``augment`` states (of :data:`AUGMENT_STATES`) its
    augmented kernel (:data:`EKF2_AUGMENTED`, :data:`EKF3_AUGMENTED`), in which the states not asked for are
    inactive."""
    if augment:
        return EKF2_AUGMENTED if estimator == "ekf2" else EKF3_AUGMENTED
    return MODELS[estimator]


def augment_indices(estimator: str, name: str) -> tuple[int, ...]:
    """The indices of optional state ``name`` (:data:`AUGMENT_STATES`) in ``estimator``'s augmented state: after
    EKF2's four states or EKF3's six."""
    return tuple(i + (0 if estimator == "ekf2" else 2) for i in AUGMENT_STATES[name])


_red_fA = kernels.reduced_rhs_jacobian
_red_fAB = kernels.reduced_rhs_jacobian_forcing
_full_fA = kernels.full_rhs_jacobian_layered  # EKF3's own (4.19): the plant keeps full_rhs_jacobian (IEEE)
_red_f = kernels.reduced_rhs
_full_f = kernels.full_rhs_layered


#: EKF3's Newton test (:func:`tplat_sensing.models.stiff._stage` stops at a correction below 1e-3 of it):
#: 1e5 x the plant's :data:`~tplat_sensing.models.stiff.STATE_SCALE`, i.e. 1e-10 m in q_y and 1e-7 m/s in
#: q_y_dot. On the states of an EKF3 run of bags/sine its step differs from a converged one by at most
#: 6.7e-4 of the reference calibration's process noise per 1 ms step, sqrt(S_f h) (q_y_dot; the other
#: states <= 6.3e-5), in 6.2 Newton iterations per step; the plant's step takes 15.3 there, and 1e4 x
#: would take 7.6 (``out/probe/ekf3_scale.py``; design notes sec. 19, stop 34).
EKF3_NEWTON_SCALE = 1e5 * STATE_SCALE


def _for_ekf3(dispatcher, name: str, inline: bool = False, **bindings):
    """A function of :mod:`~tplat_sensing.models.stiff` compiled again with some of its globals rebound.

    The plant's SDIRK3 evaluates the expanded full model (``full_rhs``, IEEE order: the bags depend on
    its bits); EKF3 runs the same code on its layered kernels (``full_rhs_layered``, 0.64x of f's time,
    design notes sec. 19). ``name`` is its own numba cache entry (the cache is keyed by qualified name).
    """
    fn = dispatcher.py_func
    twin = types.FunctionType(fn.__code__, {**fn.__globals__, **bindings}, name, fn.__defaults__)
    twin.__qualname__ = name
    return njit(cache=True, error_model="numpy", inline="always" if inline else "never")(twin)


@njit(cache=True, error_model="numpy", inline="always")
def _second_order_lu_factor(a: F64, piv: NDArray[np.int64]) -> bool:
    """Factor M = I - c A in place for a second-order system, A = [[0, I], [A_21, A_22]] in m = n/2 blocks:
    EKF3's (4.19) (its SDIRK3 stages, c = h gamma, and the covariance transition, c = h) and EKF2's (4.26).

    M = [[I, -c I], [M_21, M_22]] is solved through its Schur complement S = M_22 + c M_21 (m x m), whose LU
    (partial pivoting, the pivots' reciprocals on the diagonal, its row swaps in piv[:m], applied to M_21's rows
    too) replaces M_22; M_21 and M_12 = -c I stay. 6 x 6 becomes 3 x 3 (design notes sec. 19, stop 34). The
    kernels write A's upper blocks as exact 0 and 1 (``tests/test_ekf_kernels.py``); a zero pivot: False.
    """
    n = a.shape[0]
    m = n // 2
    c = -a[0, m]
    for i in range(m, n):
        for j in range(m, n):
            a[i, j] += c * a[i, j - m]
    for k in range(m):
        kk = m + k
        q = k
        big = abs(a[kk, kk])
        for i in range(k + 1, m):
            if abs(a[m + i, kk]) > big:
                big = abs(a[m + i, kk])
                q = i
        if big == 0.0:
            return False
        piv[k] = q
        if q != k:
            for j in range(n):
                a[kk, j], a[m + q, j] = a[m + q, j], a[kk, j]
        d = 1.0 / a[kk, kk]
        a[kk, kk] = d
        for i in range(m + k + 1, n):
            a[i, kk] *= d
            g = a[i, kk]
            for j in range(kk + 1, n):
                a[i, j] -= g * a[kk, j]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _second_order_lu_solve(lu: F64, piv: NDArray[np.int64], b: F64) -> None:
    """b = M^-1 b in place with the factors of :func:`_second_order_lu_factor`: S d_2 = b_2 - M_21 b_1, d_1 = b_1 + c d_2."""
    n = lu.shape[0]
    m = n // 2
    c = -lu[0, m]
    for k in range(m):
        q = piv[k]
        if q != k:
            b[m + k], b[m + q] = b[m + q], b[m + k]
    for i in range(m, n):
        acc = b[i]
        for j in range(m):
            acc -= lu[i, j] * b[j]
        b[i] = acc
    for i in range(m, n):
        for j in range(m, i):
            b[i] -= lu[i, j] * b[j]
    for i in range(n - 1, m - 1, -1):
        for j in range(i + 1, n):
            b[i] -= lu[i, j] * b[j]
        b[i] *= lu[i, i]
    for i in range(m):
        b[i] += c * b[m + i]


_ekf3_external_force = _for_ekf3(stiff.external_force, "ekf3_external_force", inline=True)
_ekf3_stage = _for_ekf3(stiff._stage, "ekf3_stage", inline=True, _full_rhs=_full_f,
                        external_force=_ekf3_external_force, lu_solve=_second_order_lu_solve)  # fmt: skip
_ekf3_sdirk3_step_linearised = _for_ekf3(stiff.sdirk3_step_linearised, "ekf3_sdirk3_step_linearised",
                                         inline=True, _stage=_ekf3_stage, _full_rhs=_full_f,
                                         external_force=_ekf3_external_force, lu_factor=_second_order_lu_factor,
                                         lu_solve=_second_order_lu_solve, ESTIMATOR_STEP=True)  # fmt: skip
_ekf3_sdirk3_step = _for_ekf3(stiff.sdirk3_step, "ekf3_sdirk3_step", _full_rhs_jacobian=_full_fA,
                              sdirk3_step_linearised=_ekf3_sdirk3_step_linearised)  # fmt: skip
_full_h = kernels.full_lengths
_full_C = kernels.full_length_jacobian
_red_hC = kernels.reduced_lengths_jacobian
_full_hC = kernels.full_lengths_jacobian
_red_rk4_cov = kernels.second_order_rk4_covariance
_aug_rk4_cov = kernels.augmented_rk4_covariance
_moment_rk4_cov = kernels.moment_rk4_covariance

# Dormand-Prince 5(4) tableau
_DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_DP_A = np.array([
    [0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
], dtype=np.float64)  # fmt: skip
_DP_B5 = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0])
_DP_B4 = np.array([5179 / 57600, 0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40])


# The helpers of EKF2's step (the prediction, the update, their parts and the checks) are inlined into
# :func:`run` at numba's IR level (inline="always"): as separate compiled functions, each call passed and
# reference-counted its array arguments, 0.35 us of EKF2's 1.43 us per update (design notes sec. 19).
# The generated model kernels stay calls (they keep their own fast-math flags).
@njit(cache=True, error_model="numpy", inline="always")
def moment_map(p: F64, alpha: float) -> tuple[float, float]:
    """g(alpha) and dg/dalpha of the beam-error moment map in p[N_PARAMS:] (:data:`N_PARAMS`); (0, 0) if none."""
    g = 0.0
    dg = 0.0
    if p.shape[0] <= N_PARAMS + 2:
        return g, dg
    a = min(max(alpha, p[N_PARAMS]), p[N_PARAMS + 1])
    for k in range(p.shape[0] - 1, N_PARAMS + 1, -1):  # Horner, from the highest power
        dg = dg * a + g
        g = g * a + p[k]
    if a != alpha:  # clipped: constant beyond the fitted range
        dg = 0.0
    return g, dg


@njit(cache=True, error_model="numpy")
def _augmented_fA(x: F64, u: F64, p: F64, f: F64, A: F64) -> None:
    """f and A = df/dx of EKF2 with the random-walk states (:data:`EKF2_AUGMENTED`).

    d/dt [d, b] = 0 (their noise is in S_f). The reduced model is affine in w, and d enters (4.26) as
    w = [d_x, 0, d_alpha + g(alpha)], so df/dd is the generated df/dw (``reduced_rhs_jacobian_forcing``,
    [0; M_r^-1 J_qr^T] of (4.24); the reference EKF computes it from M_r). The moment map g(alpha)
    (:data:`N_PARAMS`) adds df/dd_alpha g'(alpha) to alpha's column.
    """
    g, dg = moment_map(p, x[1])
    w = np.zeros(3)
    w[0], w[2] = x[4], x[5] + g
    f4, A4, B = np.empty(4), np.empty((4, 4)), np.empty((4, 2))
    _red_fAB(x[:4], u, w, p, f4, A4, B)
    for i in range(N_AUGMENTED):
        f[i] = f4[i] if i < 4 else 0.0
        for j in range(N_AUGMENTED):
            A[i, j] = A4[i, j] if (i < 4 and j < 4) else 0.0
    _force_columns(A, B, dg)


@njit(cache=True, error_model="numpy")
def _full_augmented_fA(x: F64, u: F64, p: F64, f: F64, A: F64) -> None:
    """f and A = df/dx of EKF3 with the random-walk states (:data:`EKF3_AUGMENTED`).

    The full model (4.19) at w = [d_x, 0, d_alpha]: its f and A (which do not depend on w but through f) in
    the first six rows and columns; w enters q_ddot as M^-1 w (4.10), so df/dd_x = e_3 / m_H and
    df/dd_alpha = e_5 / J_H; d/dt [d, b] = 0 (their noise is in S_f).
    """
    w = np.zeros(3)
    w[0], w[2] = x[6], x[7]
    _full_fA(x, u, w, p, f, A)  # reads x[:6], writes f[:6] and A[:6, :6]
    for i in range(N_AUGMENTED3):
        if i >= 6:
            f[i] = 0.0
        for j in range(N_AUGMENTED3):
            if i >= 6 or j >= 6:
                A[i, j] = 0.0
    A[3, 6] = 1.0 / p[_I_M_H]
    A[5, 7] = 1.0 / p[_I_J_H]


@njit(cache=True, error_model="numpy", inline="always")
def _force_columns(A: F64, B: F64, dg: float) -> None:
    """A's columns of [d_x, d_alpha] from B = df/d[w_x, w_alpha] (f is affine in w, d enters it as w), and the moment
    map's slope on alpha's column: df/dalpha += df/dd_alpha g'(alpha)."""
    for i in range(4):
        A[i, 4], A[i, 5] = B[i, 0], B[i, 1]
        A[i, 1] += B[i, 1] * dg


@njit(cache=True, error_model="numpy")
def _fA(model: int, x: F64, u: F64, w: F64, p: F64, f: F64, A: F64) -> None:
    if model == 0:
        _red_fA(x, u, w, p, f, A)
    elif model == 1:
        _full_fA(x, u, w, p, f, A)
    elif model == EKF2_AUGMENTED:
        _augmented_fA(x, u, p, f, A)
    else:
        _full_augmented_fA(x, u, p, f, A)


@njit(cache=True, error_model="numpy")
def _f(model: int, x: F64, u: F64, w: F64, p: F64, f: F64) -> None:
    if model == 0:
        _red_f(x, u, w, p, f)
    elif model == 1:
        _full_f(x, u, w, p, f)
    elif model == EKF3_AUGMENTED:
        wa = np.zeros(3)
        wa[0], wa[2] = x[6], x[7]
        _full_f(x, u, wa, p, f)  # writes f[:6]
        for i in range(6, N_AUGMENTED3):
            f[i] = 0.0
    else:
        wa = np.zeros(3)
        wa[0], wa[2] = x[4], x[5] + moment_map(p, x[1])[0]
        f4 = np.empty(4)
        _red_f(x[:4], u, wa, p, f4)
        for i in range(N_AUGMENTED):
            f[i] = f4[i] if i < 4 else 0.0


@njit(cache=True, error_model="numpy")
def _pdot(A: F64, P: F64, Sf: F64, out: F64) -> None:
    """out = A P + P A^T + S_f (S_f diagonal), eq. (5.6b)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += A[i, k] * P[k, j] + P[i, k] * A[j, k]
            out[i, j] = acc
        out[i, i] += Sf[i]


@njit(cache=True, error_model="numpy")
def _matmul_rows(X: F64, Y: F64, out: F64, m: int) -> None:
    """out = X Y where only the first m rows of X and Y can be nonzero (the rest of out: zero)."""
    n = X.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            if i < m:
                for k in range(m):
                    acc += X[i, k] * Y[k, j]
            out[i, j] = acc


@njit(cache=True, error_model="numpy")
def _rk4_covariance(A: F64, P: F64, Sf: F64, h: float, scratch: F64, m: int) -> None:
    """P+ = Phi P Phi^T + Q_d with Phi = the RK4 transition of x_dot = A x over h.

    ``m``: A's rows from m on are zero (an augmented EKF2's random-walk states: m = 4), so are
    those of its powers, and Phi's are the identity's. The products skip those exact zeros: the
    same sums without their 0 terms (m = n is the whole product).

    RK4 is exact for a linear ODE up to its stability polynomial, so Phi =
    I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24 is RK4 applied to the variational
    equation of (5.6a). Q_d = int_0^h Phi(s) S_f Phi(s)^T ds by Simpson's rule, with
    Phi(h/2) from the same polynomial. Every term is positive semi-definite.
    RK4 applied to the Lyapunov equation (5.6b) itself is not. Its growth factor for
    the pair (lambda_i, lambda_j) is R(h (lambda_i + lambda_j)). With the reduced
    model's stiff mode (-1468 1/s) at 1 kHz that is R(-2.94) = 1.25 > 1: P grows and
    loses definiteness between updates, although x itself is stable (R(-1.47) = 0.28).
    """
    n = P.shape[0]
    B, B2, B3, Phi, Phh, T = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5]
    for i in range(n):
        for j in range(n):
            B[i, j] = h * A[i, j]
    _matmul_rows(B, B, B2, m)
    _matmul_rows(B2, B, B3, m)
    _matmul_rows(B3, B, T, m)  # B^4
    for i in range(n):
        for j in range(n):
            e = 1.0 if i == j else 0.0
            Phi[i, j] = e + B[i, j] + B2[i, j] / 2.0 + B3[i, j] / 6.0 + T[i, j] / 24.0
            Phh[i, j] = e + B[i, j] / 2.0 + B2[i, j] / 8.0 + B3[i, j] / 48.0 + T[i, j] / 384.0
    for i in range(n):  # T = Phi P (Phi's rows from m on: the identity's)
        for j in range(n):
            if i < m:
                acc = 0.0
                for k in range(n):
                    acc += Phi[i, k] * P[k, j]
                T[i, j] = acc
            else:
                T[i, j] = P[i, j]
    for i in range(n):
        for j in range(i, n):
            if j < m:
                acc = 0.0
                q = 0.0
                for k in range(n):
                    acc += T[i, k] * Phi[j, k]
                    q += Sf[k] * (4.0 * Phh[i, k] * Phh[j, k] + Phi[i, k] * Phi[j, k])
            else:  # Phi's and Phh's row j: e_j
                acc = T[i, j]
                q = Sf[j] * (4.0 * Phh[i, j] + Phi[i, j])
            if i == j:
                q += Sf[i]
            v = acc + h / 6.0 * q
            P[i, j] = v
            P[j, i] = v


class Workspace(NamedTuple):
    """Preallocated buffers of :func:`predict` / :func:`update` for n states (no allocation in the loop)."""

    f: F64  # (n,) the drift f(x, u) of (5.6a)
    A: F64  # (n, n) its Jacobian df/dx, the A of (5.6b)
    kx: F64  # (7, n) stage slopes of x (RK4: 4, RK45: 7)
    kP: F64  # (7, n, n) stage slopes of P (RK45) / the RK4 transition's stages
    x_stage: F64  # (n,) x at a stage
    P_stage: F64  # (n, n) P at a stage (RK45), P-dot (Euler)
    x5: F64  # (n,) RK45's fifth-order solution
    w: F64  # (3,) external generalised force on (q_x, q_y, alpha): zero in the filter
    z_pred: F64  # (2,) predicted lengths h(x) of (5.7)
    C: F64  # (2, n) measurement Jacobian dh/dx
    PCt: F64  # (n, 2) P C^T; the augmented EKF2's df/dw in its prediction
    T1: F64  # (n, n) scratch: Joseph form (5.8), the definiteness check
    T2: F64  # (n, n) scratch: Joseph form (5.8)
    piv: NDArray[np.int64]  # (n,) pivots of the LU factors of I - h A (sdirk)
    CP: F64  # (2, n) C P (the augmented EKF2's update)
    active: NDArray[np.int64]  # (n,) indices of the active states (the augmented EKF2's update)


@njit(cache=True, error_model="numpy")
def workspace(n: int) -> Workspace:
    """The :class:`Workspace` for n states."""
    return Workspace(np.empty(n), np.empty((n, n)), np.empty((7, n)), np.empty((7, n, n)), np.empty(n),
                     np.empty((n, n)), np.empty(n), np.zeros(3), np.empty(2), np.empty((2, n)), np.empty((n, 2)),
                     np.empty((n, n)), np.empty((n, n)), np.zeros(n, np.int64), np.empty((2, n)),
                     np.zeros(n, np.int64))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _substeps(x: F64, u: F64, w: F64, p: F64, h: float, n_sub: int) -> bool:
    """The remaining n_sub - 1 SDIRK3 sub-steps of h / n_sub (the first one is done)."""
    for _ in range(n_sub - 1):
        if _ekf3_sdirk3_step(x, u, w, p, h / n_sub, EKF3_NEWTON_SCALE) < 0:
            return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _second_order_lu_solve_matrix(lu: F64, piv: NDArray[np.int64], B: F64) -> None:
    """B = M^-1 B in place, with M's factors from :func:`_second_order_lu_factor`: :func:`_second_order_lu_solve` on every
    column at once, row by row."""
    n, ncol = B.shape
    m = n // 2
    c = -lu[0, m]
    for k in range(m):
        q = piv[k]
        if q != k:
            for j in range(ncol):
                B[m + k, j], B[m + q, j] = B[m + q, j], B[m + k, j]
    for i in range(m, n):
        for k in range(m):
            g = lu[i, k]
            for j in range(ncol):
                B[i, j] -= g * B[k, j]
    for i in range(m, n):
        for k in range(m, i):
            g = lu[i, k]
            for j in range(ncol):
                B[i, j] -= g * B[k, j]
    for i in range(n - 1, m - 1, -1):
        for k in range(i + 1, n):
            g = lu[i, k]
            for j in range(ncol):
                B[i, j] -= g * B[k, j]
        d = lu[i, i]
        for j in range(ncol):
            B[i, j] *= d
    for i in range(m):
        for j in range(ncol):
            B[i, j] += c * B[m + i, j]


@njit(cache=True, error_model="numpy", inline="always")
def _augmented_lu_solve_matrix(lu: F64, piv: NDArray[np.int64], B: F64) -> None:
    """B = M^-1 B in place for EKF3 with the random-walk states (:data:`EKF3_AUGMENTED`), whose d and b rows of A are 0.

    M = I - h A = [[N, M_12], [0, I]]: N = I - h A_11 (6 x 6, second order) factorised by
    :func:`_second_order_lu_factor` in ``lu[:6, :6]``, M_12 = -h A_12 in ``lu[:6, 6:]``. So B_2 stays and
    B_1 = N^-1 (B_1 - M_12 B_2): the 3 x 3 block LU of plain EKF3 instead of a 10 x 10 one (stop 37).
    """
    n, ncol = B.shape
    for i in range(6):
        for k in range(6, n):
            g = lu[i, k]
            if g != 0.0:  # A_12 holds 2 of its 24 entries (d's force and moment)
                for j in range(ncol):
                    B[i, j] -= g * B[k, j]
    _second_order_lu_solve_matrix(lu[:6, :6], piv, B[:6, :])


@njit(cache=True, error_model="numpy")
def _lu_solve_columns(lu: F64, piv: NDArray[np.int64], B: F64) -> None:
    """B = M^-1 B in place, column by column, with M's factors from :func:`~tplat_sensing.models.stiff.lu_factor`
    (any M: the augmented EKF2's sdirk prediction)."""
    n = B.shape[0]
    v = np.empty(n)
    for j in range(B.shape[1]):
        for i in range(n):
            v[i] = B[i, j]
        lu_solve(lu, piv, v)
        for i in range(n):
            B[i, j] = v[i]


@njit(cache=True, error_model="numpy", inline="always")
def _transition_solve(model: int, lu: F64, piv: NDArray[np.int64], B: F64) -> None:
    """B = (I - h A)^-1 B with the factors of the sdirk prediction, by the structure of ``model``'s A: second
    order (EKF2, EKF3), EKF3's second order with zero random-walk rows, or any (the augmented EKF2)."""
    if model < EKF2_AUGMENTED:
        _second_order_lu_solve_matrix(lu, piv, B)
    elif model == EKF3_AUGMENTED:
        _augmented_lu_solve_matrix(lu, piv, B)
    else:
        _lu_solve_columns(lu, piv, B)


@njit(cache=True, error_model="numpy", inline="always")
def _reduced_rk4_stages(x: F64, u: F64, w: F64, p: F64, h: float, k1: F64, k2: F64, k3: F64, k4: F64,
                        xs: F64) -> None:  # fmt: skip
    """RK4's stages 2-4 and its update of the reduced state x[:4] (4.26), given k1 = f(x); w: the external force.

    With a moment map in p (:data:`N_PARAMS`; the augmented EKF2), each stage's moment is
    d_alpha + g(alpha) at that stage's alpha, d_alpha = x[5].
    """
    mapped = p.shape[0] > N_PARAMS
    _rk4_stage(x, k1, h * 0.5, u, w, p, mapped, xs, k2)
    _rk4_stage(x, k2, h * 0.5, u, w, p, mapped, xs, k3)
    _rk4_stage(x, k3, h, u, w, p, mapped, xs, k4)
    for i in range(4):
        x[i] += h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@njit(cache=True, error_model="numpy", inline="always")
def _rk4_stage(x: F64, k: F64, c: float, u: F64, w: F64, p: F64, mapped: bool, xs: F64, out: F64) -> None:
    """out = f(x[:4] + c k) of (4.26); with a moment map, that stage's moment d_alpha + g(alpha)."""
    for i in range(4):
        xs[i] = x[i] + c * k[i]
    if mapped:
        w[2] = x[5] + moment_map(p, xs[1])[0]
    _red_f(xs, u, w, p, out)


#: RK4 is stable on the negative real axis up to |lambda h| = 2.785. EKF2's RK4 step is split into equal
#: sub-steps where the reduced model's fastest damping rate (:func:`damping_rate`) times h exceeds this
#: (:func:`rk4_substeps`). The rate grows with |alpha|: on drawn realistic robots it passes 2.785 / h at
#: 1 kHz near alpha = 19.5 deg, where pushes take the platform (docs/design-notes.md sec. 14, stop 31).
RK4_STIFF_LIMIT = 2.5


@njit(cache=True, error_model="numpy", inline="always")
def damping_rate(A: F64) -> float:
    """The largest |eigenvalue| of the velocity block A[2:4, 2:4] of the reduced model's A (4.26), (5.7) [1/s].

    That block is -M_r^-1 D_r plus the velocity terms of the Coriolis part; its eigenvalue of largest
    magnitude is within 2 % of A's own on the drawn robots (the fast, overdamped mode of the DEAs'
    viscosity on alpha). Closed form of the 2x2 eigenvalues: |tr| / 2 + sqrt(tr^2 / 4 - det) for a
    real pair, sqrt(det) for a complex one.
    """
    a, b, c, d = A[2, 2], A[2, 3], A[3, 2], A[3, 3]
    tr = a + d
    disc = 0.25 * tr * tr - (a * d - b * c)
    if disc >= 0.0:
        return 0.5 * abs(tr) + math.sqrt(disc)
    return math.sqrt(a * d - b * c)


@njit(cache=True, error_model="numpy", inline="always")
def rk4_substeps(A: F64, h: float, limit: float) -> int:
    """1 if :func:`damping_rate` (A) h is within ``limit``, else the sub-steps that bring each to half of it or less."""
    lam_h = damping_rate(A) * h
    if not lam_h > limit:  # also a NaN rate: the step runs, and the caller's checks catch it
        return 1
    return min(int(math.ceil(2.0 * lam_h / limit)), 1000)


@njit(cache=True, error_model="numpy", inline="always")
def _predict_reduced_rk4(x: F64, P: F64, u: F64, p: F64, Sf: F64, h: float, f: F64, A: F64, kx: F64, xs: F64,
                         w: F64, limit: float) -> int:  # fmt: skip
    """EKF2's RK4 prediction, the ``rk4`` branch of :func:`predict` for the reduced model written out.

    The same arithmetic on x; P by the generated straight-line transition
    (``second_order_rk4_covariance``, for the reduced model's A = [[0, I], [A_lo]]), which
    agrees with :func:`_rk4_covariance` to rounding (1e-16 relative) at a third of its cost:
    the loop version's 4x4 products over runtime bounds were half of the prediction's time
    after f and A (``tests/test_ekf_kernels.py``, design notes sec. 19). Returns 1; or, where the
    step is too stiff for RK4 (:func:`rk4_substeps` beyond ``limit``), the sub-steps it needs,
    with x and P untouched.
    """
    k1, k2, k3 = kx[0], kx[1], kx[2]
    _red_fA(x, u, w, p, k1, A)
    k = rk4_substeps(A, h, limit)
    if k > 1:
        return k
    _reduced_rk4_stages(x, u, w, p, h, k1, k2, k3, f, xs)
    _red_rk4_cov(A, P, Sf, h)
    return 1


@njit(cache=True, error_model="numpy", inline="always")
def _predict_augmented_rk4(x: F64, P: F64, u: F64, p: F64, Sf: F64, h: float, f: F64, A: F64, kx: F64,
                           xs: F64, B: F64, limit: float) -> int:  # fmt: skip
    """The augmented EKF2's RK4 prediction (:data:`EKF2_AUGMENTED`), the ``rk4`` branch of :func:`predict` written out.

    The same arithmetic as that branch with :func:`_augmented_fA` and :func:`_f`, without their
    allocations: the generated (4.26) kernels read and write the first four entries of the
    8-state buffers (B, (4, 2) or more rows: scratch for df/dw), d and b are constant over the step
    (their rows of A are zero; the step writes and reads only A[:4, :6]). P by the generated straight-line
    transition for that structure (``augmented_rk4_covariance``: A's rows
    2-3, columns 0-5; ``moment_rk4_covariance`` over [r, r_dot, d_alpha] where the force and the
    biases are inactive), which agrees with :func:`_rk4_covariance` (m = 4) to rounding. Returns as
    :func:`_predict_reduced_rk4` (the sub-steps a too stiff step needs, x and P untouched).
    """
    k1, k2, k3, w = kx[0], kx[1], kx[2], kx[5]  # kx rows 4-6: free in RK4 (RK45 has 7 stages)
    g, dg = moment_map(p, x[1])
    w[0], w[1], w[2] = x[4], 0.0, x[5] + g  # d enters (4.26) as J_qr^T [d_x, 0, d_alpha + g(alpha)]
    # d/dt [d, b] = 0: A's rows 4-7 and b's columns are zero, and neither the step-size check nor the generated
    # transition reads them (they are not written); the slopes' entries 4-7 are never read either
    _red_fAB(x, u, w, p, k1, A, B)  # A[:4, :4], and df/dw of the forces on q_x and alpha in B
    k = rk4_substeps(A, h, limit)  # A's velocity block (the force columns are 4-5)
    if k > 1:
        return k
    _force_columns(A, B, dg)
    _reduced_rk4_stages(x, u, w, p, h, k1, k2, k3, f, xs)
    if P[4, 4] == 0.0 and P[6, 6] == 0.0 and P[7, 7] == 0.0:  # the moment state alone: its 5 x 5 transition
        _moment_rk4_cov(A, P, Sf, h)  # (the inactive rows and columns are zero, and stay so)
    else:
        _aug_rk4_cov(A, P, Sf, h)
    return 1


@njit(cache=True, error_model="numpy")
def _ekf2_rk4_sub_steps(model: int, x: F64, P: F64, u: F64, p: F64, Sf: F64, h: float, ws: Workspace, k: int) -> None:
    """EKF2's (plain or augmented) written-out RK4 prediction over h as k equal sub-steps, each run as it comes."""
    for _ in range(k):
        if model == 0:
            _predict_reduced_rk4(x, P, u, p, Sf, h / k, ws.f, ws.A, ws.kx, ws.x_stage, ws.w, math.inf)
        else:
            _predict_augmented_rk4(x, P, u, p, Sf, h / k, ws.f, ws.A, ws.kx, ws.x_stage, ws.PCt, math.inf)


@njit(cache=True, error_model="numpy", inline="always")
def predict(
    model: int, integ: int, x: F64, P: F64, u: F64, p: F64, Sf: F64, h: float, rk45_tol: float, ws: Workspace
) -> int:
    """Integrate (5.6a)-(5.6b) over h in place; returns the number of sub-steps (or -1 on failure).

    EKF2's RK4 step is split into equal sub-steps where it would be beyond RK4's stability
    (:data:`RK4_STIFF_LIMIT`); elsewhere it is one step, bit for bit as before the split existed.
    """
    if model == 0 and integ == 1:
        k = _predict_reduced_rk4(x, P, u, p, Sf, h, ws.f, ws.A, ws.kx, ws.x_stage, ws.w, RK4_STIFF_LIMIT)
        if k > 1:  # too stiff for one RK4 step (x, P untouched)
            _ekf2_rk4_sub_steps(model, x, P, u, p, Sf, h, ws, k)
        return k
    if model == EKF2_AUGMENTED and integ == 1:
        k = _predict_augmented_rk4(x, P, u, p, Sf, h, ws.f, ws.A, ws.kx, ws.x_stage, ws.PCt, RK4_STIFF_LIMIT)
        if k > 1:
            _ekf2_rk4_sub_steps(model, x, P, u, p, Sf, h, ws, k)
        return k
    return _predict_other(model, integ, x, P, u, p, Sf, h, rk45_tol, ws)


@njit(cache=True, error_model="numpy")
def _predict_other(
    model: int, integ: int, x: F64, P: F64, u: F64, p: F64, Sf: F64, h: float, rk45_tol: float, ws: Workspace
) -> int:
    """:func:`predict` for every model and integrator but EKF2's RK4: a call of its own, so that the EKF2 step
    inlined into :func:`run` stays compact (EKF3's SDIRK3, inlined here, is several times its size)."""
    n = x.shape[0]
    f, A, kx, kP, xs, Ps, x5, w = ws.f, ws.A, ws.kx, ws.kP, ws.x_stage, ws.P_stage, ws.x5, ws.w
    if integ == 0:  # forward Euler
        _fA(model, x, u, w, p, f, A)
        _pdot(A, P, Sf, Ps)
        for i in range(n):
            x[i] += h * f[i]
            for j in range(n):
                P[i, j] += h * Ps[i, j]
        return 1
    if integ == 1:  # RK4 on x; P through the RK4 transition of the linearisation at the step's start
        for st in range(4):
            c = 0.0 if st == 0 else (0.5 if st < 3 else 1.0)
            for i in range(n):
                xs[i] = x[i] + (h * c * kx[st - 1, i] if st > 0 else 0.0)
            if st == 0:
                _fA(model, xs, u, w, p, f, A)
            else:
                _f(model, xs, u, w, p, f)
            for i in range(n):
                kx[st, i] = f[i]
        for i in range(n):
            x[i] += h / 6.0 * (kx[0, i] + 2 * kx[1, i] + 2 * kx[2, i] + kx[3, i])
        _rk4_covariance(A, P, Sf, h, kP, n)
        return 1
    if integ == 2:  # RK45 (Dormand-Prince), error control on x and P
        t = 0.0
        dt = h
        steps = 0
        while t < h * (1 - 1e-12):
            if dt > h - t:
                dt = h - t
            for st in range(7):
                for i in range(n):
                    acc = x[i]
                    for j in range(st):
                        acc += dt * _DP_A[st, j] * kx[j, i]
                    xs[i] = acc
                    for m in range(n):
                        accp = P[i, m]
                        for j in range(st):
                            accp += dt * _DP_A[st, j] * kP[j, i, m]
                        Ps[i, m] = accp
                _fA(model, xs, u, w, p, f, A)
                for i in range(n):
                    kx[st, i] = f[i]
                _pdot(A, Ps, Sf, kP[st])
            err = 0.0
            for i in range(n):
                x5[i] = x[i]
                e = 0.0
                for st in range(7):
                    x5[i] += dt * _DP_B5[st] * kx[st, i]
                    e += dt * (_DP_B5[st] - _DP_B4[st]) * kx[st, i]
                sc = rk45_tol * (1e-3 + abs(x[i]))
                r = abs(e) / sc
                if r > err:
                    err = r
            # P is part of the integrated system (5.6): its error, relative to sqrt(P_ii P_mm),
            # enters the step-size control too. The Lyapunov equation's modes are the sums of
            # two of x's (twice the stiffest one), so a step that x alone accepts can be
            # unstable for P: EKF3 at 1 kHz took P from 1e-6 to 1e71 in 30 steps this way.
            for i in range(n):
                for m in range(i, n):
                    e = 0.0
                    for st in range(7):
                        e += dt * (_DP_B5[st] - _DP_B4[st]) * kP[st, i, m]
                    sc = rk45_tol * math.sqrt(abs(P[i, i] * P[m, m])) + 1e-300
                    r = abs(e) / sc
                    if not r <= err:  # also catches a NaN error estimate
                        err = r if math.isfinite(r) else 1e10
            if err <= 1.0 or dt < h * 1e-6:
                for i in range(n):
                    x[i] = x5[i]
                    for m in range(n):
                        acc = P[i, m]
                        for st in range(7):
                            acc += dt * _DP_B5[st] * kP[st, i, m]
                        P[i, m] = acc
                t += dt
                steps += 1
                if steps > 10000:
                    return -1
            fac = 0.9 * (1.0 / max(err, 1e-10)) ** 0.2
            dt *= min(5.0, max(0.2, fac))
        return steps
    # integ == 3: SDIRK3 for x (full model), implicit-Euler transition for P
    _fA(model, x, u, w, p, f, A)
    lu, piv, v = ws.T1, ws.piv, xs
    for i in range(n):  # M = I - h A, factorised once for x (reduced model) and P
        for j in range(n):
            lu[i, j] = -h * A[i, j]
        lu[i, i] += 1.0
    second_order = model < EKF2_AUGMENTED  # A = [[0, I], [A_21, A_22]]: the block LU of _second_order_lu_factor
    blocked = model == EKF3_AUGMENTED  # [[N, M_12], [0, I]], N second order: _augmented_lu_solve_matrix
    if second_order:
        factored = _second_order_lu_factor(lu, piv)
    elif blocked:
        factored = _second_order_lu_factor(lu[:6, :6], piv)
    else:
        factored = lu_factor(lu, piv)
    if not factored:
        return -1
    if model == 1 or model == EKF3_AUGMENTED:
        # a step whose Newton iteration fails (fast snap-through near alpha = 0) is
        # retried as 4, then 16 sub-steps, as the plant does. The first try reuses f and A.
        # SDIRK3 reads and writes x[:6] (and f's, A's first six): augmented, the force d is held over the step
        # (a random walk's mean), and x[6:] is untouched.
        if model == EKF3_AUGMENTED:
            w[0], w[2] = x[6], x[7]
        for i in range(n):
            x5[i] = x[i]
            v[i] = f[i]
        ok = _ekf3_sdirk3_step_linearised(x, u, w, NO_STIFFNESS, p, h, EKF3_NEWTON_SCALE, v, A) >= 0
        n_sub = 1
        while not ok:
            for i in range(n):
                x[i] = x5[i]
            n_sub *= 4
            if n_sub > 16:
                return -1
            ok = _ekf3_sdirk3_step(x, u, w, p, h / n_sub, EKF3_NEWTON_SCALE) >= 0 and _substeps(x, u, w, p, h, n_sub)
    else:  # the reduced model is not stiff: one linearised backward-Euler step, x += M^-1 h f
        for i in range(n):
            v[i] = h * f[i]
        if second_order:
            _second_order_lu_solve(lu, piv, v)
        else:
            lu_solve(lu, piv, v)
        for i in range(n):
            x[i] += v[i]
    # P+ = Phi (P + h S_f) Phi^T with Phi = M^-1: X = Phi (P + h S_f), then Phi X^T = (P+)^T; symmetrised
    X, Y = Ps, kP[0]
    for i in range(n):
        for j in range(n):
            X[i, j] = P[i, j]
        X[i, i] += h * Sf[i]
    _transition_solve(model, lu, piv, X)
    for i in range(n):
        for j in range(n):
            Y[i, j] = X[j, i]
    _transition_solve(model, lu, piv, Y)
    for i in range(n):
        for j in range(i, n):
            P[i, j] = P[j, i] = 0.5 * (Y[i, j] + Y[j, i])
    return 1


@njit(cache=True, error_model="numpy")
def measure(model: int, x: F64, p: F64, z_pred: F64, C: F64) -> None:
    """h(x) and C = dh/dx, eq. (5.9): lengths of the reduced (4.26) or full (4.19) model."""
    n = x.shape[0]
    for i in range(2):
        for j in range(n):
            C[i, j] = 0.0
    if model == 0:
        _red_hC(x, p, z_pred, C)  # reads x[0], x[1]; writes C[:, :2]
    elif model == 1:
        _full_h(x[:3], p, z_pred)
        _full_C(x[:3], p, C[:, :3])
    elif model == EKF2_AUGMENTED:  # z = l_DE(q(r)) + b
        _red_hC(x, p, z_pred, C)
        z_pred[0] += x[6]
        z_pred[1] += x[7]
        C[0, 6] = 1.0
        C[1, 7] = 1.0
    else:  # EKF3 augmented: z = l_DE(q) + b
        _full_hC(x, p, z_pred, C)
        z_pred[0] += x[8]
        z_pred[1] += x[9]
        C[0, 8] = 1.0
        C[1, 9] = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def _gated_inverse(s00: float, s01: float, s11: float, y0: float, y1: float, sh0: float, sh1: float, gate: float,
                   robust: bool) -> tuple[float, bool, float, float, float, float, float]:  # fmt: skip
    """The gate of :func:`update` on the innovation y and its covariance S = C P C^T + S_h (2x2, symmetric).

    Returns (NIS, use, S^-1 as i00, i01, i11, and the S_h diagonal the update is to use). ``use`` False:
    rejected, x and P stay; the NIS is inf for a singular S or a NaN innovation. Beyond the gate with
    ``robust``: used with S_h scaled by NIS / gate.
    """
    det = s00 * s11 - s01 * s01
    if not det > 0.0:
        return math.inf, False, 0.0, 0.0, 0.0, sh0, sh1
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    nis = y0 * (i00 * y0 + i01 * y1) + y1 * (i01 * y0 + i11 * y1)
    if not nis <= gate:  # also rejects a NaN innovation
        if not (robust and math.isfinite(nis)):
            return (nis if math.isfinite(nis) else math.inf), False, i00, i01, i11, sh0, sh1
        sc = nis / gate
        s00 += sh0 * sc - sh0
        s11 += sh1 * sc - sh1
        sh0, sh1 = sh0 * sc, sh1 * sc
        det = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    return nis, True, i00, i01, i11, sh0, sh1


@njit(cache=True, error_model="numpy", inline="always")
def _update_reduced(x: F64, P: F64, z: F64, Sh: F64, gate: float, robust: bool, p: F64, zp: F64, C: F64, K: F64,
                    T: F64) -> float:  # fmt: skip
    """:func:`update` for EKF2, written out for its C = [C_r, 0] (the lengths depend on r only).

    The same Joseph form (5.8c) without the products by C's zero columns: with G = K C_r,
    (I - K C) P = P - G P[:2], and that times (I - K C)^T subtracts G's columns again.
    """
    _red_hC(x, p, zp, C)
    c00, c01, c10, c11 = C[0, 0], C[0, 1], C[1, 0], C[1, 1]
    y0, y1 = z[0] - zp[0], z[1] - zp[1]
    for i in range(4):  # P C^T
        K[i, 0] = P[i, 0] * c00 + P[i, 1] * c01
        K[i, 1] = P[i, 0] * c10 + P[i, 1] * c11
    sh0, sh1 = Sh[0], Sh[1]
    s00 = sh0 + c00 * K[0, 0] + c01 * K[1, 0]
    s01 = c00 * K[0, 1] + c01 * K[1, 1]
    s11 = sh1 + c10 * K[0, 1] + c11 * K[1, 1]
    nis, use, i00, i01, i11, sh0, sh1 = _gated_inverse(s00, s01, s11, y0, y1, sh0, sh1, gate, robust)
    if not use:
        return nis
    for i in range(4):  # K = P C^T S^-1, x += K y
        k0 = K[i, 0] * i00 + K[i, 1] * i01
        k1 = K[i, 0] * i01 + K[i, 1] * i11
        K[i, 0], K[i, 1] = k0, k1
        x[i] += k0 * y0 + k1 * y1
    for i in range(4):  # T = (I - K C) P, with G = K C_r: T = P - G P[:2]
        g0 = K[i, 0] * c00 + K[i, 1] * c10
        g1 = K[i, 0] * c01 + K[i, 1] * c11
        for j in range(4):
            T[i, j] = P[i, j] - g0 * P[0, j] - g1 * P[1, j]
    for j in range(4):  # P = T (I - K C)^T + K S_h K^T
        g0 = K[j, 0] * c00 + K[j, 1] * c10
        g1 = K[j, 0] * c01 + K[j, 1] * c11
        for i in range(j + 1):
            v = T[i, j] - T[i, 0] * g0 - T[i, 1] * g1 + K[i, 0] * sh0 * K[j, 0] + K[i, 1] * sh1 * K[j, 1]
            P[i, j] = v
            P[j, i] = v
    return nis


@njit(cache=True, error_model="numpy", inline="always")
def _update_full(x: F64, P: F64, z: F64, Sh: F64, gate: float, robust: bool, p: F64, zp: F64, C: F64, K: F64,
                 T: F64) -> float:  # fmt: skip
    """:func:`update` for EKF3, written out for its C = [C_q, 0] (the lengths (4.7) depend on q only).

    :func:`_update_reduced`'s Joseph form (5.8c) with three columns of C: G = K C_q, (I - K C) P = P - G P[:3].
    C's columns 3-5 are neither read nor written.
    """
    _full_hC(x, p, zp, C)  # reads x[:3], writes C[:, :3]
    c00, c01, c02, c10, c11, c12 = C[0, 0], C[0, 1], C[0, 2], C[1, 0], C[1, 1], C[1, 2]
    y0, y1 = z[0] - zp[0], z[1] - zp[1]
    for i in range(6):  # P C^T
        K[i, 0] = P[i, 0] * c00 + P[i, 1] * c01 + P[i, 2] * c02
        K[i, 1] = P[i, 0] * c10 + P[i, 1] * c11 + P[i, 2] * c12
    sh0, sh1 = Sh[0], Sh[1]
    s00 = sh0 + c00 * K[0, 0] + c01 * K[1, 0] + c02 * K[2, 0]
    s01 = c00 * K[0, 1] + c01 * K[1, 1] + c02 * K[2, 1]
    s11 = sh1 + c10 * K[0, 1] + c11 * K[1, 1] + c12 * K[2, 1]
    nis, use, i00, i01, i11, sh0, sh1 = _gated_inverse(s00, s01, s11, y0, y1, sh0, sh1, gate, robust)
    if not use:
        return nis
    for i in range(6):  # K = P C^T S^-1, x += K y
        k0 = K[i, 0] * i00 + K[i, 1] * i01
        k1 = K[i, 0] * i01 + K[i, 1] * i11
        K[i, 0], K[i, 1] = k0, k1
        x[i] += k0 * y0 + k1 * y1
    for i in range(6):  # T = (I - K C) P, with G = K C_q: T = P - G P[:3]
        g0 = K[i, 0] * c00 + K[i, 1] * c10
        g1 = K[i, 0] * c01 + K[i, 1] * c11
        g2 = K[i, 0] * c02 + K[i, 1] * c12
        for j in range(6):
            T[i, j] = P[i, j] - g0 * P[0, j] - g1 * P[1, j] - g2 * P[2, j]
    for j in range(6):  # P = T (I - K C)^T + K S_h K^T
        g0 = K[j, 0] * c00 + K[j, 1] * c10
        g1 = K[j, 0] * c01 + K[j, 1] * c11
        g2 = K[j, 0] * c02 + K[j, 1] * c12
        for i in range(j + 1):
            v = (T[i, j] - T[i, 0] * g0 - T[i, 1] * g1 - T[i, 2] * g2 + K[i, 0] * sh0 * K[j, 0]
                 + K[i, 1] * sh1 * K[j, 1])  # fmt: skip
            P[i, j] = v
            P[j, i] = v
    return nis


@njit(cache=True, error_model="numpy", inline="always")
def _update_augmented(x: F64, P: F64, z: F64, Sh: F64, gate: float, robust: bool, p: F64, zp: F64, C: F64, K: F64,
                      T: F64, CP: F64, active: NDArray[np.int64]) -> float:  # fmt: skip
    """:func:`update` for the augmented EKF2 (:data:`EKF2_AUGMENTED`), written out for its C.

    z = l_DE(q(r)) + b (5.9): C is C_r in columns 0-1, the identity in the biases' columns 6-7 and zero
    elsewhere. The same Joseph form (5.8c) as the generic branch without the products by C's zero
    columns: (I - K C) P = P - K (C P), and that times (I - K C)^T subtracts (T C^T) K^T. Rows and
    columns are run over the active states only: an inactive optional state's row and column of P are
    zero (:func:`_is_pd` holds them to it), so its gain, correction and row stay zero.
    """
    n = x.shape[0]
    m = 0
    for i in range(n):
        if i < 4 or P[i, i] != 0.0:
            active[m] = i
            m += 1
    _red_hC(x, p, zp, C)  # writes C[:, :2]; h = zp + b
    c00, c01, c10, c11 = C[0, 0], C[0, 1], C[1, 0], C[1, 1]
    y0, y1 = z[0] - (zp[0] + x[6]), z[1] - (zp[1] + x[7])
    for j in range(n):  # C P = (P C^T)^T (every column: the biases' rows are read below)
        CP[0, j] = c00 * P[0, j] + c01 * P[1, j] + P[6, j]
        CP[1, j] = c10 * P[0, j] + c11 * P[1, j] + P[7, j]
    s00 = Sh[0] + c00 * CP[0, 0] + c01 * CP[0, 1] + CP[0, 6]
    s01 = c10 * CP[0, 0] + c11 * CP[0, 1] + CP[0, 7]
    s11 = Sh[1] + c10 * CP[1, 0] + c11 * CP[1, 1] + CP[1, 7]
    nis, use, i00, i01, i11, sh0, sh1 = _gated_inverse(s00, s01, s11, y0, y1, Sh[0], Sh[1], gate, robust)
    if not use:
        return nis
    for a in range(m):  # K = P C^T S^-1, x += K y
        i = active[a]
        k0 = CP[0, i] * i00 + CP[1, i] * i01
        k1 = CP[0, i] * i01 + CP[1, i] * i11
        K[i, 0], K[i, 1] = k0, k1
        x[i] += k0 * y0 + k1 * y1
    for a in range(m):  # T = (I - K C) P = P - K (C P), every column of the active rows
        i = active[a]
        k0, k1 = K[i, 0], K[i, 1]
        for j in range(n):
            T[i, j] = P[i, j] - k0 * CP[0, j] - k1 * CP[1, j]
    for a in range(m):  # P = T (I - K C)^T + K S_h K^T = T - (T C^T) K^T + K S_h K^T
        i = active[a]
        tc0 = c00 * T[i, 0] + c01 * T[i, 1] + T[i, 6]
        tc1 = c10 * T[i, 0] + c11 * T[i, 1] + T[i, 7]
        ki0, ki1 = K[i, 0] * sh0, K[i, 1] * sh1
        for b in range(a, m):
            j = active[b]
            v = T[i, j] - tc0 * K[j, 0] - tc1 * K[j, 1] + ki0 * K[j, 0] + ki1 * K[j, 1]
            P[i, j] = v
            P[j, i] = v
    return nis


@njit(cache=True, error_model="numpy", inline="always")
def _update_full_augmented(x: F64, P: F64, z: F64, Sh: F64, gate: float, robust: bool, p: F64, zp: F64, C: F64,
                           K: F64, T: F64, CP: F64, active: NDArray[np.int64]) -> float:  # fmt: skip
    """:func:`update` for the augmented EKF3 (:data:`EKF3_AUGMENTED`): :func:`_update_augmented`'s Joseph form
    (5.8c) for its C, C_q (4.7) in columns 0-2 and the identity in the biases' columns 8-9, over the active
    states."""
    n = x.shape[0]
    m = 0
    for i in range(n):
        if i < 6 or P[i, i] != 0.0:
            active[m] = i
            m += 1
    _full_hC(x, p, zp, C)  # writes C[:, :3]; h = zp + b
    c00, c01, c02, c10, c11, c12 = C[0, 0], C[0, 1], C[0, 2], C[1, 0], C[1, 1], C[1, 2]
    y0, y1 = z[0] - (zp[0] + x[8]), z[1] - (zp[1] + x[9])
    for j in range(n):  # C P
        CP[0, j] = c00 * P[0, j] + c01 * P[1, j] + c02 * P[2, j] + P[8, j]
        CP[1, j] = c10 * P[0, j] + c11 * P[1, j] + c12 * P[2, j] + P[9, j]
    s00 = Sh[0] + c00 * CP[0, 0] + c01 * CP[0, 1] + c02 * CP[0, 2] + CP[0, 8]
    s01 = c10 * CP[0, 0] + c11 * CP[0, 1] + c12 * CP[0, 2] + CP[0, 9]
    s11 = Sh[1] + c10 * CP[1, 0] + c11 * CP[1, 1] + c12 * CP[1, 2] + CP[1, 9]
    nis, use, i00, i01, i11, sh0, sh1 = _gated_inverse(s00, s01, s11, y0, y1, Sh[0], Sh[1], gate, robust)
    if not use:
        return nis
    for a in range(m):  # K = P C^T S^-1, x += K y
        i = active[a]
        k0 = CP[0, i] * i00 + CP[1, i] * i01
        k1 = CP[0, i] * i01 + CP[1, i] * i11
        K[i, 0], K[i, 1] = k0, k1
        x[i] += k0 * y0 + k1 * y1
    for a in range(m):  # T = (I - K C) P = P - K (C P)
        i = active[a]
        k0, k1 = K[i, 0], K[i, 1]
        for j in range(n):
            T[i, j] = P[i, j] - k0 * CP[0, j] - k1 * CP[1, j]
    for a in range(m):  # P = T - (T C^T) K^T + K S_h K^T
        i = active[a]
        tc0 = c00 * T[i, 0] + c01 * T[i, 1] + c02 * T[i, 2] + T[i, 8]
        tc1 = c10 * T[i, 0] + c11 * T[i, 1] + c12 * T[i, 2] + T[i, 9]
        ki0, ki1 = K[i, 0] * sh0, K[i, 1] * sh1
        for b in range(a, m):
            j = active[b]
            v = T[i, j] - tc0 * K[j, 0] - tc1 * K[j, 1] + ki0 * K[j, 0] + ki1 * K[j, 1]
            P[i, j] = v
            P[j, i] = v
    return nis


@njit(cache=True, error_model="numpy", inline="always")
def update(
    model: int, x: F64, P: F64, z: F64, p: F64, Sh: F64, gate: float, ws: Workspace, robust: bool = False
) -> float:
    """Joseph-form update (5.8) in place; returns the NIS (rejected if > gate: x, P untouched).

    With ``robust`` a measurement beyond the gate is not rejected but used with S_h
    scaled by NIS / gate (a bounded correction; re-acquisition after a run of rejections).
    """
    if model == 0:
        return _update_reduced(x, P, z, Sh, gate, robust, p, ws.z_pred, ws.C, ws.PCt, ws.T2)
    if model == EKF2_AUGMENTED:
        return _update_augmented(x, P, z, Sh, gate, robust, p, ws.z_pred, ws.C, ws.PCt, ws.T2, ws.CP, ws.active)
    return _update_other(model, x, P, z, p, Sh, gate, ws, robust)


@njit(cache=True, error_model="numpy")
def _update_other(model: int, x: F64, P: F64, z: F64, p: F64, Sh: F64, gate: float, ws: Workspace,
                  robust: bool) -> float:  # fmt: skip
    """:func:`update` for EKF3 (:func:`_update_full`, model 1; :func:`_update_full_augmented`): a call of its own,
    as :func:`_predict_other`."""
    if model == EKF3_AUGMENTED:
        return _update_full_augmented(x, P, z, Sh, gate, robust, p, ws.z_pred, ws.C, ws.PCt, ws.T2, ws.CP, ws.active)
    return _update_full(x, P, z, Sh, gate, robust, p, ws.z_pred, ws.C, ws.PCt, ws.T2)


#: smallest Cholesky pivot of P's correlation matrix that counts as definite: below it P is
#: numerically singular (cond > ~1e13); healthy runs of the stress suite stay above 1e-9
PD_PIVOT_MIN = 1e-13


@njit(cache=True, error_model="numpy", inline="always")
def _is_pd(P: F64, L: F64, n_required: int) -> bool:
    """Is P symmetric positive definite, judged on its correlation matrix D^-1/2 P D^-1/2?

    Cholesky of the correlation matrix (cheap for n <= 6; L is scratch space), every
    pivot above :data:`PD_PIVOT_MIN`. On P in SI units a test would depend on the states'
    units (variances span 1e-14 m^2 to 0.2 rad^2/s^2); on the correlation matrix it does
    not, and it agrees with :func:`tplat_sensing.stress.p_health`. States from ``n_required`` on
    whose variance is exactly zero are inactive optional states (their whole row must be zero)
    and are left out.
    """
    n = P.shape[0]
    inv = L[n - 1]  # 1/sqrt(P_ii) in L's last row, which the factorisation writes last
    for i in range(n):
        if i >= n_required and P[i, i] == 0.0:  # an inactive optional state (its row and column are zero)
            inv[i] = 0.0
            continue
        if not (P[i, i] > 0.0 and math.isfinite(P[i, i])):
            return False
        inv[i] = 1.0 / math.sqrt(P[i, i])
    for i in range(n):
        if i >= n_required and P[i, i] == 0.0:
            L[i, i] = 1.0
            continue
        for j in range(i + 1):
            if j >= n_required and P[j, j] == 0.0:
                if P[i, j] != 0.0:
                    return False
                L[i, j] = 0.0
                continue
            c = inv[i] * inv[j]  # 1 / sqrt(P_ii P_jj)
            if not abs(P[i, j] - P[j, i]) * c <= 1e-12:
                return False
            s = P[i, j] * c
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > PD_PIVOT_MIN:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


#: [m/s, rad/s] the rates above which a state is implausible (:func:`state_plausible`). A flip of the platform
#: peaks at about 6 rad/s (360 deg/s), but a re-acquisition (:func:`run`) passes through rates far above
#: that for a few steps: on realistic robot 2 of the 20-robot study, whose calibrated model has no well on
#: the side the platform rests in, every filter starts 34 deg off. Plain EKF3's re-acquisition peaked at 93
#: rad/s and EKF3+moment's at 100.5 rad/s. The old limit of 100 then reset that filter 32-148 times per scene, at
#: the same wrong start each time. A real divergence grows without bound and meets this limit, the NaN check or
#: the NIS window within steps (docs/design-notes.md sec. 14, stop 36).
RATE_LIMIT = 1000.0


@njit(cache=True, error_model="numpy", inline="always")
def state_plausible(model: int, x: F64) -> bool:
    """Inside the platform's physical range (|q_x|, |q_y| < 0.1 m, |alpha| < 1.5 rad, rates < :data:`RATE_LIMIT`)?

    Outside it the filter has diverged; the model is never evaluated there.
    """
    n = x.shape[0]
    half = n // 2
    for i in range(n):
        if not math.isfinite(x[i]):
            return False
    if model == 0:
        return abs(x[0]) < 0.1 and abs(x[1]) < 1.5 and abs(x[2]) < RATE_LIMIT and abs(x[3]) < RATE_LIMIT
    if model == EKF2_AUGMENTED:  # and a force below 10 N / 1 N m, a length bias below 10 mm
        return (abs(x[0]) < 0.1 and abs(x[1]) < 1.5 and abs(x[2]) < RATE_LIMIT and abs(x[3]) < RATE_LIMIT
                and abs(x[4]) < 10.0 and abs(x[5]) < 1.0 and abs(x[6]) < 0.01 and abs(x[7]) < 0.01)  # fmt: skip
    if model == EKF3_AUGMENTED:
        if not (abs(x[6]) < 10.0 and abs(x[7]) < 1.0 and abs(x[8]) < 0.01 and abs(x[9]) < 0.01):
            return False
        half = 3
    for i in range(half):
        if abs(x[i]) > (1.5 if i == 2 else 0.1) or abs(x[half + i]) > RATE_LIMIT:
            return False
    return True


#: header entries of the filter memory (:func:`new_memory`) before the NIS window
MEM_REJECTED, MEM_REACQUIRING, MEM_NIS_SUM, MEM_NIS_COUNT, MEM_HEADER = 0, 1, 2, 3, 4
#: the step flags of :func:`run` as plain ints for the kernel (their one source: tplat_sensing.flags.EkfFlag)
FLAG_REJECTED, FLAG_INVALID, FLAG_NOT_PD = int(EkfFlag.REJECTED), int(EkfFlag.INVALID), int(EkfFlag.NOT_PD)
FLAG_DIVERGED, FLAG_FAILED, FLAG_REACQUIRING = int(EkfFlag.DIVERGED), int(EkfFlag.FAILED), int(EkfFlag.REACQUIRING)
REACQUIRE_AFTER = 20  # consecutive rejections


def new_memory(divergence_window: int) -> F64:
    """The gate and divergence state carried across :func:`run` calls (rejection run, NIS window)."""
    return np.zeros(MEM_HEADER + int(divergence_window))


@njit(cache=True, error_model="numpy")
def run(model: int, integ: int, x: F64, P: F64, z: F64, u: F64, valid: NDArray[np.bool_], p: F64,
        Sf: F64, Sh: F64, h: float, gate: float, rk45_tol: float, div_nis: float, mem: F64,
        k_start: int, xs: F64, Ps_diag: F64, nis_out: F64, flags: NDArray[np.uint32], p_cap: F64) -> int:  # fmt: skip
    """Run the filter over the update steps k_start.. of z/u; write the posterior per step.

    Each step predicts over h with u[k], then updates with z[k]. ``mem``
    (:func:`new_memory`) holds the gate's run of rejections and the NIS window
    of the divergence test. It persists across calls, so a stream fed one
    measurement per call runs the same state machine as one call over the batch.
    Returns the index at which the filter stopped: len(z) when done, or the step
    where divergence was detected (DIVERGED set there). Flags per step (:class:`EkfFlag`): REJECTED
    by the gate, INVALID measurement/input, NOT_PD: P not positive definite (reported as
    divergence: NOT_PD | FAILED | DIVERGED), DIVERGED, FAILED: integrator failure or implausible
    state, REACQUIRING (after 20 consecutive rejections P is inflated, its diagonal at
    most to ``p_cap``, and measurements are used with NIS-scaled S_h until they fit
    the gate again: an unmodelled push moves the platform away from the
    prediction, and the filter must follow the sensor, not the model).
    """
    n = x.shape[0]
    ws = workspace(n)
    zero2 = np.zeros(2)
    div_window = mem.shape[0] - MEM_HEADER
    window = mem[MEM_HEADER:]
    nis_sum = mem[MEM_NIS_SUM]
    nis_count = int(mem[MEM_NIS_COUNT])
    rejected_run = int(mem[MEM_REJECTED])
    reacquiring = mem[MEM_REACQUIRING] != 0.0
    reacquire_after = REACQUIRE_AFTER
    stop = z.shape[0]
    plausible = state_plausible(model, x)
    for k in range(k_start, z.shape[0]):
        fl = 0
        uk = u[k]
        if not (math.isfinite(uk[0]) and math.isfinite(uk[1])):
            uk = zero2
            fl |= FLAG_INVALID
        if not plausible or predict(model, integ, x, P, uk, p, Sf, h, rk45_tol, ws) < 0:
            flags[k] = fl | FLAG_FAILED | FLAG_DIVERGED
            stop = k
            break
        ok = valid[k] and math.isfinite(z[k, 0]) and math.isfinite(z[k, 1])
        nis = math.nan
        if ok:
            nis = update(model, x, P, z[k], p, Sh, gate, ws, reacquiring)
            if not nis <= gate:
                fl |= FLAG_REACQUIRING if reacquiring else FLAG_REJECTED
                rejected_run += 1
                if rejected_run >= reacquire_after and not reacquiring:
                    # a run of rejections: the prediction, not the sensor, is off (an unmodelled
                    # push). Inflate P (diagonal at most to p_cap) and follow the sensor with
                    # bounded corrections until the innovations fit the gate again.
                    reacquiring = True
                    for i in range(n):
                        sc = min(10.0, max(1.0, math.sqrt(p_cap[i] / max(P[i, i], 1e-300))))
                        for j in range(n):
                            P[i, j] *= sc
                            P[j, i] *= sc
            else:
                rejected_run = 0
                reacquiring = False
        else:
            fl |= FLAG_INVALID
        plausible = state_plausible(model, x)  # also the next step's precondition
        if not _is_pd(P, ws.T1, 4 if model == EKF2_AUGMENTED else (6 if model == EKF3_AUGMENTED else n)):
            # P lost definiteness: the prediction failed numerically (an explicit integrator
            # past its stability limit, e.g. EKF3 with rk4 at 1 kHz). Nothing of this step is
            # published; the caller restarts the filter, as on divergence.
            fl |= FLAG_NOT_PD | FLAG_FAILED
        if math.isfinite(nis):
            nis_c = min(nis, 10.0 * gate)  # a burst of rejections must not look like divergence
            nis_sum += nis_c - window[nis_count % div_window]
            window[nis_count % div_window] = nis_c
            nis_count += 1
        if not plausible or (fl & FLAG_FAILED) or (nis_count >= div_window and nis_sum / div_window > div_nis):
            flags[k] = fl | FLAG_DIVERGED
            stop = k
            break
        xs[k] = x
        for i in range(n):
            Ps_diag[k, i] = P[i, i]
        nis_out[k] = nis
        flags[k] = fl
    mem[MEM_NIS_SUM] = nis_sum
    mem[MEM_NIS_COUNT] = nis_count
    mem[MEM_REJECTED] = rejected_run
    mem[MEM_REACQUIRING] = 1.0 if reacquiring else 0.0
    return stop


_red_q = kernels.reduced_q


@njit(cache=True, error_model="numpy")
def reduced_poses(xs: F64, p: F64, out: F64) -> None:
    """q(r) of (4.22) for each EKF2 state row (NaN rows stay NaN)."""
    r = np.empty(2)
    q = np.empty(3)
    for k in range(xs.shape[0]):
        if math.isfinite(xs[k, 0]) and math.isfinite(xs[k, 1]):
            r[0], r[1] = xs[k, 0], xs[k, 1]
            _red_q(r, p, q)
            out[k, 0], out[k, 1], out[k, 2] = q[0], q[1], q[2]
        else:
            out[k, 0] = out[k, 1] = out[k, 2] = math.nan

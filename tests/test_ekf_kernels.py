"""The EKF's written-out kernels (issue 12) against the generic code and numpy.

EKF2's step has a path of its own: the fused lengths-and-Jacobian kernel (5.9), the generated
RK4 covariance transition (5.6b) for A = [[0, I], [A_lo]], the update (5.8) without C's zero
columns, and the reduced model's f and A compiled with fast-math flags. The sdirk
prediction's covariance uses one LU factorisation of I - h A. Each is held here to the generic
loops or to numpy.
"""

from __future__ import annotations

import numpy as np
import pytest

from tplat_sensing.estimators import ekf
from tplat_sensing.models import _generated, stiff
from tplat_sensing.models.kernels import FAST_MATH_KERNELS, kernels

RNG = np.random.default_rng(12)


def random_states(n: int) -> tuple[np.ndarray, np.ndarray]:
    """EKF2 states [q_x, alpha, q_x_dot, alpha_dot] around both wells, and inputs u = v^2."""
    x = np.column_stack([
        RNG.uniform(-8e-3, 8e-3, n), RNG.choice([-1.0, 1.0], n) * RNG.uniform(0.05, 0.6, n),
        RNG.normal(0, 0.02, n), RNG.normal(0, 2.0, n),
    ])  # fmt: skip
    return x, RNG.uniform(0, 3000.0, (n, 2)) ** 2


def full_states(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """EKF3 states [q, q_dot] from EKF2's: q_y on the beam's quasi-static q_y(r) of (4.21), q_y_dot 0."""
    out = np.empty((len(x), 6))
    q = np.empty(3)
    for k, xr in enumerate(x):
        kernels.reduced_q(xr[:2], p, q)
        out[k] = [q[0], q[1], q[2], xr[2], 0.0, xr[3]]
    return out


def random_covariance(n: int) -> np.ndarray:
    scale = np.array([1e-5, 1e-3, 1e-3, 0.1, 1e-5, 1e-3, 1e-5, 1e-5][:n])  # 8: EKF2's, then d_x, d_alpha, b_1, b_2
    if n == 10:  # EKF3's six, then d_x, d_alpha, b_1, b_2
        scale = np.array([1e-5, 1e-6, 1e-3, 1e-3, 1e-4, 0.1, 1.0, 1e-2, 1e-5, 1e-5])
    m = RNG.normal(size=(n, n + 2))
    return (m @ m.T) * np.outer(scale, scale)


def test_fused_lengths_and_jacobian_equal_the_separate_kernels(genb):
    p = genb.to_vector()
    x, _ = random_states(50)
    for r in x[:, :2]:
        z, C = np.empty(2), np.empty((2, 2))
        kernels.reduced_lengths_jacobian(r, p, z, C)
        z0, C0 = np.empty(2), np.empty((2, 2))
        kernels.reduced_lengths(r, p, z0)
        kernels.reduced_length_jacobian(r, p, C0)
        np.testing.assert_allclose(z, z0, rtol=1e-14)
        np.testing.assert_allclose(C, C0, rtol=1e-12, atol=1e-14 * np.abs(C0).max())
    for x6 in full_states(x, p):  # EKF3's: h and C_q of (4.7), (4.16) from the state, C's columns 3-5 untouched
        z, C = np.empty(2), np.full((2, 6), np.nan)
        kernels.full_lengths_jacobian(x6, p, z, C)
        z0, C0 = np.empty(2), np.empty((2, 3))
        kernels.full_lengths(x6[:3], p, z0)
        kernels.full_length_jacobian(x6[:3], p, C0)
        np.testing.assert_allclose(z, z0, rtol=1e-14)
        np.testing.assert_allclose(C[:, :3], C0, rtol=1e-12, atol=1e-14 * np.abs(C0).max())
        assert np.isnan(C[:, 3:]).all()


def test_fused_forcing_kernel_equals_f_a_and_the_difference_of_f_in_w(genb):
    """reduced_rhs_jacobian_forcing (the augmented EKF2's f, A and B = df/d[w_x, w_alpha] in one pass): f and A
    equal reduced_rhs_jacobian's, and B equals f(w + e_i) - f(w), exact up to rounding because (4.26) is affine
    in w; B's position rows are zero. With a nonzero w (the forces d_x, d_alpha + g(alpha) of the filter)."""
    p = genb.to_vector()
    x, u = random_states(50)
    for xi, ui in zip(x, u, strict=True):
        w = np.array([RNG.normal(0, 0.3), 0.0, RNG.normal(0, 3e-3)])
        f, A, B = np.empty(4), np.empty((4, 4)), np.empty((4, 2))
        kernels.reduced_rhs_jacobian_forcing(xi, ui, w, p, f, A, B)
        f0, A0 = np.empty(4), np.empty((4, 4))
        kernels.reduced_rhs_jacobian(xi, ui, w, p, f0, A0)
        scale = np.abs(f0[2:]).max()
        np.testing.assert_allclose(f, f0, rtol=0, atol=1e-9 * scale)
        assert np.max(np.abs(A - A0) / np.abs(A0).max(axis=0)) < 1e-10
        for c, wi in ((0, 0), (1, 2)):
            fe = np.empty(4)
            w_e = w.copy()
            w_e[wi] += 1.0
            _generated.reduced_rhs(xi, ui, w_e, p, fe)
            f_ref = np.empty(4)
            _generated.reduced_rhs(xi, ui, w, p, f_ref)
            np.testing.assert_allclose(B[:, c], fe - f_ref, rtol=1e-6, atol=1e-9 * scale)
        np.testing.assert_array_equal(B[:2], 0.0)


def test_fast_math_kernels_stay_within_the_rounding_of_the_generated_code(genb):
    """f and A compiled with FAST_MATH against the same generated code run by Python, on 200 states.

    The tolerance is relative to the force scale max |f[2:]| (f is a difference of forces that
    cancel; without the flags the compiled f already differs by 8e-12 of it), and per column of A.
    """
    if not kernels.jitted:
        pytest.skip("TPLAT_NO_JIT set: nothing compiled to compare")
    assert {"reduced_rhs", "reduced_rhs_jacobian", "reduced_rhs_jacobian_forcing"} <= set(FAST_MATH_KERNELS)
    p, w = genb.to_vector(), np.zeros(3)
    x, u = random_states(200)
    worst_f = worst_a = 0.0
    for xi, ui in zip(x, u, strict=True):
        f1, A1, f2, A2, f3 = np.empty(4), np.empty((4, 4)), np.empty(4), np.empty((4, 4)), np.empty(4)
        kernels.reduced_rhs_jacobian(xi, ui, w, p, f1, A1)
        kernels.reduced_rhs(xi, ui, w, p, f3)
        _generated.reduced_rhs_jacobian(xi, ui, w, p, f2, A2)
        scale = np.abs(f2[2:]).max()
        worst_f = max(worst_f, np.abs(f1 - f2).max() / scale, np.abs(f3 - f2).max() / scale)
        worst_a = max(worst_a, np.max(np.abs(A1 - A2) / np.abs(A2).max(axis=0)))
        np.testing.assert_array_equal(A1[:2], [[0, 0, 1, 0], [0, 0, 0, 1]])  # the structure the covariance uses
    assert worst_f < 1e-9 and worst_a < 1e-10, (worst_f, worst_a)
    for xr, ui in zip(x[:50], u[:50], strict=True):  # EKF3's layered full model, at q_y near its equilibrium
        xi = np.array([xr[0], -2e-4, xr[1], xr[2], 1e-3, xr[3]])
        f1, A1, f2, A2, f3 = np.empty(6), np.empty((6, 6)), np.empty(6), np.empty((6, 6)), np.empty(6)
        kernels.full_rhs_jacobian_layered(xi, ui, w, p, f1, A1)
        kernels.full_rhs_layered(xi, ui, w, p, f3)
        _generated.full_rhs_jacobian_layered(xi, ui, w, p, f2, A2)
        scale = np.abs(f2[3:]).max()
        assert max(np.abs(f1 - f2).max(), np.abs(f3 - f2).max()) < 1e-9 * scale
        assert np.max(np.abs(A1 - A2) / (np.abs(A2).max(axis=0) + 1e-300)) < 1e-10


def test_generated_rk4_covariance_equals_the_loop_version():
    """second_order_rk4_covariance reads only A's lower rows and equals _rk4_covariance to rounding."""
    for _ in range(20):
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        A[2:] = RNG.normal(size=(2, 4)) * [[3e3, 40.0, 5.0, 0.3], [2e5, 1.4e3, 300.0, 20.0]]
        P, Sf = random_covariance(4), 10.0 ** RNG.uniform(-9, -1, 4)
        h = RNG.choice([1e-3, 5e-4, 2e-3])
        P_loop = P.copy()
        ekf._rk4_covariance(A, P_loop, Sf, h, np.empty((7, 4, 4)), 4)
        A_poisoned = A.copy()
        A_poisoned[:2] = np.nan  # the generated transition knows them: [0, I]
        P_gen = P.copy()
        kernels.second_order_rk4_covariance(A_poisoned, P_gen, Sf, h)
        d = np.sqrt(np.outer(np.diag(P_loop), np.diag(P_loop)))
        assert np.max(np.abs(P_gen - P_loop) / d) < 1e-13
        np.testing.assert_array_equal(P_gen, P_gen.T)


def test_generated_augmented_rk4_covariance_equals_the_loop_version():
    """augmented_rk4_covariance (EKF2 + [d_x, d_alpha, b_1, b_2]) reads only A's rows 2-3, columns 0-5, and
    equals _rk4_covariance over A's four nonzero rows to rounding; with the moment state alone (d_x and the
    biases inactive: their rows and columns of P zero) they stay zero, and moment_rk4_covariance gives the
    same without reading or writing them."""
    for k in range(20):
        A = np.zeros((8, 8))
        A[0, 2] = A[1, 3] = 1.0
        A[2:4, :6] = RNG.normal(size=(2, 6)) * [[3e3, 40.0, 5.0, 0.3, 1e3, 30.0], [2e5, 1.4e3, 300.0, 20.0, 1e4, 3e3]]
        P, Sf = random_covariance(8), 10.0 ** RNG.uniform(-9, -1, 8)
        if k % 2:  # the moment filter: only [q_x, alpha, q_x_dot, alpha_dot, d_alpha] estimated
            off = [4, 6, 7]
            P[off, :] = P[:, off] = 0.0
            Sf[off] = 0.0
        h = RNG.choice([1e-3, 5e-4, 2e-3])
        P_loop = P.copy()
        ekf._rk4_covariance(A, P_loop, Sf, h, np.empty((7, 8, 8)), 4)
        A_poisoned = A.copy()
        A_poisoned[:2] = A_poisoned[4:] = np.nan  # the generated transition knows them: [0, I, 0] and zero
        A_poisoned[2:4, 6:] = np.nan  # the biases do not enter (4.26)
        P_gen = P.copy()
        kernels.augmented_rk4_covariance(A_poisoned, P_gen, Sf, h)
        d = np.sqrt(np.outer(np.diag(P_loop), np.diag(P_loop)))
        on = np.diag(P_loop) > 0
        assert np.max(np.abs(P_gen - P_loop)[np.ix_(on, on)] / d[np.ix_(on, on)]) < 1e-13
        np.testing.assert_array_equal(P_gen[~on], 0.0)
        np.testing.assert_array_equal(P_gen, P_gen.T)
        if k % 2:  # moment_rk4_covariance: the same over [r, r_dot, d_alpha] at (0, 1, 2, 3, 5), the rest untouched
            A_poisoned[2:4, 4] = np.nan
            P_mom = P.copy()
            P_mom[off, :] = P_mom[:, off] = np.nan  # neither read nor written
            kernels.moment_rk4_covariance(A_poisoned, P_mom, Sf, h)
            assert np.max(np.abs(P_mom - P_loop)[np.ix_(on, on)] / d[np.ix_(on, on)]) < 1e-13
            assert np.isnan(P_mom[off]).all() and np.isnan(P_mom[:, off]).all()
            np.testing.assert_array_equal(P_mom[np.ix_(on, on)], P_mom[np.ix_(on, on)].T)


def joseph_update(x, P, z, h, C, Sh):
    S = C @ P @ C.T + np.diag(Sh)
    K = P @ C.T @ np.linalg.inv(S)
    y = z - h
    L = np.eye(len(x)) - K @ C
    return x + K @ y, L @ P @ L.T + K @ np.diag(Sh) @ K.T, float(y @ np.linalg.solve(S, y))


def check_update_against_joseph(model, x0, P0, z, h, C, Sh, p, ws, before=None):
    """``ekf.update(model, ...)`` against (5.8) in numpy: used, beyond the gate (rejected: nothing changes) and
    robust (used with S_h scaled by NIS / gate). ``before(ws)`` runs before the first update."""
    x_ref, P_ref, nis_ref = joseph_update(x0, P0, z, h, C, Sh)
    x, P = x0.copy(), P0.copy()
    if before is not None:
        before(ws)
    assert ekf.update(model, x, P, z, p, Sh, 1e30, ws) == pytest.approx(nis_ref, rel=1e-9)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-12 * np.abs(x_ref).max())
    d = np.sqrt(np.outer(np.diag(P_ref), np.diag(P_ref)))
    assert np.max(np.abs(P - P_ref) / d) < 1e-9
    np.testing.assert_array_equal(P, P.T)
    gate = nis_ref / 2  # beyond the gate: rejected, nothing changes
    x, P = x0.copy(), P0.copy()
    assert ekf.update(model, x, P, z, p, Sh, gate, ws) == pytest.approx(nis_ref, rel=1e-9)
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(P, P0)
    x, P = x0.copy(), P0.copy()  # robust: used with S_h scaled by NIS / gate
    ekf.update(model, x, P, z, p, Sh, gate, ws, True)
    x_rob, P_rob, _ = joseph_update(x0, P0, z, h, C, Sh * nis_ref / gate)
    np.testing.assert_allclose(x, x_rob, rtol=0, atol=1e-9 * np.abs(x_rob).max())
    assert np.max(np.abs(P - P_rob) / np.sqrt(np.outer(np.diag(P_rob), np.diag(P_rob)))) < 1e-7


def test_reduced_update_equals_the_joseph_form(genb):
    """EKF2's written-out update against (5.8) in numpy; gated and robust branches too."""
    p = genb.to_vector()
    Sh = np.array([2e-10, 3e-10])
    xs, _ = random_states(30)
    ws = ekf.workspace(4)
    for x0 in xs:
        P0 = random_covariance(4)
        h, Cr = np.empty(2), np.empty((2, 2))
        kernels.reduced_lengths_jacobian(x0, p, h, Cr)
        C = np.zeros((2, 4))
        C[:, :2] = Cr
        z = h + RNG.normal(0, 3e-5, 2)
        check_update_against_joseph(0, x0, P0, z, h, C, Sh, p, ws)


def test_full_update_equals_the_joseph_form(genb):
    """EKF3's written-out update (C = [C_q, 0]) against (5.8) in numpy; gated and robust branches too. C's
    columns 3-5 are neither read nor written (NaN there stays NaN)."""
    p = genb.to_vector()
    Sh = np.array([2e-10, 3e-10])
    xr, _ = random_states(30)
    ws = ekf.workspace(6)

    def poison(ws):  # scratch from an earlier call must not matter, and C's columns 3-5 stay unread and unwritten
        ws.C[:] = ws.PCt[:] = ws.T2[:] = np.nan

    for x0 in full_states(xr, p):
        P0 = random_covariance(6)
        h, Cq = np.empty(2), np.empty((2, 3))
        kernels.full_lengths(x0[:3], p, h)
        kernels.full_length_jacobian(x0[:3], p, Cq)
        C = np.zeros((2, 6))
        C[:, :3] = Cq
        z = h + RNG.normal(0, 3e-5, 2)
        check_update_against_joseph(1, x0, P0, z, h, C, Sh, p, ws, before=poison)
        assert np.isnan(ws.C[:, 3:]).all()


def test_augmented_update_equals_the_joseph_form(genb):
    """The augmented EKF2's written-out update (C_r in columns 0-1, the identity in the biases' columns) against
    (5.8) in numpy: every state active, the moment alone, the biases alone; gated and robust branches too. The
    inactive states' rows and columns of P stay exactly zero, and their entries of x do not move."""
    p = genb.to_vector()
    Sh = np.array([2e-10, 3e-10])
    xs, _ = random_states(30)
    n = ekf.N_AUGMENTED
    ws = ekf.workspace(n)
    for k, x4 in enumerate(xs):
        off = ([], [4, 6, 7], [4, 5])[k % 3]  # all active; EKF2 + moment; EKF2 + biases
        x0 = np.r_[x4, 0.0 if 4 in off else 0.3, 0.0 if 5 in off else 2e-3, 0.0 if 6 in off else 1e-4,
                   0.0 if 7 in off else -2e-4]  # fmt: skip
        P0 = random_covariance(n)
        P0[off, :] = P0[:, off] = 0.0
        h, Cr = np.empty(2), np.empty((2, 2))
        kernels.reduced_lengths_jacobian(x0, p, h, Cr)
        h += x0[6:8]
        C = np.zeros((2, n))
        C[:, :2] = Cr
        C[0, 6] = C[1, 7] = 1.0
        z = h + RNG.normal(0, 3e-5, 2)
        x_ref, P_ref, nis_ref = joseph_update(x0, P0, z, h, C, Sh)
        x, P = x0.copy(), P0.copy()
        ws.PCt[:] = ws.T2[:] = ws.CP[:] = np.nan  # scratch from an earlier call must not matter
        assert ekf.update(ekf.EKF2_AUGMENTED, x, P, z, p, Sh, 1e30, ws) == pytest.approx(nis_ref, rel=1e-9)
        np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-12 * np.abs(x_ref).max())
        on = np.diag(P_ref) > 0
        d = np.sqrt(np.outer(np.diag(P_ref), np.diag(P_ref))) + 1e-300
        assert np.max((np.abs(P - P_ref) / d)[np.ix_(on, on)]) < 1e-9
        np.testing.assert_array_equal(P[~on], 0.0)
        np.testing.assert_array_equal(P[:, ~on], 0.0)
        np.testing.assert_array_equal(x[~on], x0[~on])
        np.testing.assert_array_equal(P, P.T)
        gate = nis_ref / 2  # beyond the gate: rejected, nothing changes
        x, P = x0.copy(), P0.copy()
        assert ekf.update(ekf.EKF2_AUGMENTED, x, P, z, p, Sh, gate, ws) == pytest.approx(nis_ref, rel=1e-9)
        np.testing.assert_array_equal(x, x0)
        np.testing.assert_array_equal(P, P0)
        x, P = x0.copy(), P0.copy()  # robust: used with S_h scaled by NIS / gate
        ekf.update(ekf.EKF2_AUGMENTED, x, P, z, p, Sh, gate, ws, True)
        x_rob, P_rob, _ = joseph_update(x0, P0, z, h, C, Sh * nis_ref / gate)
        np.testing.assert_allclose(x, x_rob, rtol=0, atol=1e-9 * np.abs(x_rob).max())
        d = np.sqrt(np.outer(np.diag(P_rob), np.diag(P_rob))) + 1e-300
        assert np.max((np.abs(P - P_rob) / d)[np.ix_(on, on)]) < 1e-7


@pytest.mark.parametrize("model", [0, 1, ekf.EKF3_AUGMENTED])
def test_sdirk_prediction_covariance_is_the_implicit_euler_transition(genb, model):
    """P+ = (I - h A)^-1 (P + h S_f) (I - h A)^-T, from one LU of I - h A; EKF2's x by that LU too.

    EKF3 with the random-walk states solves only I - h A's 6 x 6 block of (4.19) (its d and b rows of A are
    zero): the full inverse all the same (d_x and d_alpha of 1 N and 0.01 N m, the biases' columns zero in A).
    """
    p, w = genb.to_vector(), np.zeros(3)
    n = {0: 4, 1: 6, ekf.EKF3_AUGMENTED: 10}[model]
    x_r, u = random_states(10)
    h = 1e-3
    ws = ekf.workspace(n)
    for xr, uk in zip(x_r, u, strict=True):
        x0 = xr if model == 0 else np.array([xr[0], -2e-4, xr[1], xr[2], 0.0, xr[3]])
        f, A = np.empty(n), np.empty((n, n))
        if model == ekf.EKF3_AUGMENTED:
            x0 = np.r_[x0, RNG.uniform(-1.0, 1.0), RNG.uniform(-0.01, 0.01), 1e-4, -1e-4]
            ekf._full_augmented_fA(x0, uk, p, f, A)
            assert A[3, 6] != 0.0 and A[5, 7] != 0.0 and not A[6:].any()
        else:
            (kernels.reduced_rhs_jacobian if model == 0 else kernels.full_rhs_jacobian)(x0, uk, w, p, f, A)
        P0, Sf = random_covariance(n), 10.0 ** RNG.uniform(-9, -1, n)
        x, P = x0.copy(), P0.copy()
        assert ekf.predict(model, 3, x, P, uk, p, Sf, h, 1e-6, ws) == 1
        Phi = np.linalg.inv(np.eye(n) - h * A)
        P_ref = Phi @ (P0 + h * np.diag(Sf)) @ Phi.T
        d = np.sqrt(np.outer(np.diag(P_ref), np.diag(P_ref)))
        assert np.max(np.abs(P - P_ref) / d) < 1e-10
        np.testing.assert_array_equal(P, P.T)
        if model == 0:
            np.testing.assert_allclose(x, x0 + np.linalg.solve(np.eye(n) - h * A, h * f), rtol=1e-12, atol=1e-15)


def test_the_model_jacobians_are_second_order(genb):
    """A = [[0, I], [A_21, A_22]] exactly, as the block LU of EKF3's and EKF2's sdirk steps assumes
    (:func:`ekf._second_order_lu_factor`): the layered kernels write the upper blocks as literal 0 and 1."""
    p, w = genb.to_vector(), np.zeros(3)
    xr, u = random_states(20)
    for x4, x6, uk in zip(xr, full_states(xr, p), u, strict=True):
        for fA, x0 in ((kernels.reduced_rhs_jacobian, x4), (kernels.full_rhs_jacobian_layered, x6)):
            n, m = len(x0), len(x0) // 2
            f, A = np.empty(n), np.full((n, n), np.nan)
            fA(x0, uk, w, p, f, A)
            np.testing.assert_array_equal(A[:m], np.hstack([np.zeros((m, m)), np.eye(m)]))
            assert np.isfinite(A).all()


@pytest.mark.parametrize("n", [4, 6])
def test_the_second_order_block_lu_solves_like_numpy(n):
    """EKF3's LU of M = I - c A through the Schur complement (:func:`ekf._second_order_lu_factor`), its vector and matrix
    solves, against numpy: well and badly scaled lower blocks, a zero leading pivot of S (row swaps), and a
    singular S (refused)."""
    m = n // 2
    for k in range(40):
        c = (1e-3, 1e-3 * stiff.GAMMA, 2.5e-4)[k % 3]
        A = np.zeros((n, n))
        A[:m, m:] = np.eye(m)
        A[m:] = RNG.normal(size=(m, n)) * 10.0 ** RNG.uniform(0, 8, (m, 1))
        if k % 4 == 3:  # S[0, 0] = 0: the factor must swap rows
            A[m, m] = (1.0 - c * c * A[m, 0]) / c
        M = np.eye(n) - c * A
        lu, piv = M.copy(), np.zeros(n, np.int64)
        assert ekf._second_order_lu_factor(lu, piv)
        b = RNG.normal(size=n)
        x = b.copy()
        ekf._second_order_lu_solve(lu, piv, x)
        x_ref = np.linalg.solve(M, b)
        np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-12 * np.abs(x_ref).max())
        B = RNG.normal(size=(n, n))
        X = B.copy()
        ekf._second_order_lu_solve_matrix(lu, piv, X)
        X_ref = np.linalg.solve(M, B)
        np.testing.assert_allclose(X, X_ref, rtol=1e-9, atol=1e-12 * np.abs(X_ref).max())
    A = np.zeros((n, n))  # S = M_22 + c M_21 = 0: singular
    A[:m, m:] = np.eye(m)
    A[m:, m:] = np.eye(m) / 1e-3
    assert not ekf._second_order_lu_factor(np.eye(n) - 1e-3 * A, np.zeros(n, np.int64))


def test_ekf3s_sdirk_step_is_the_plants_to_its_newton_tolerance(genb):
    """EKF3's SDIRK3 step (the linearised predictor, the stages' slopes from their solutions, the block LU, the
    layered kernels and :data:`ekf.EKF3_NEWTON_SCALE`) against the plant's (stiff.py as the bags use it), from
    states on the beam's quasi-static q_y: within 1e-3 of EKF3's scale per component, in fewer iterations."""
    p, w = genb.to_vector(), np.zeros(3)
    xr, u = random_states(40)
    iters = []
    for x0, uk in zip(full_states(xr, p), u, strict=True):
        f, A = np.empty(6), np.empty((6, 6))
        kernels.full_rhs_jacobian(x0, uk, w, p, f, A)
        x_plant = x0.copy()
        n_plant = stiff.sdirk3_step_linearised(x_plant, uk, w, stiff.NO_STIFFNESS, p, 1e-3, stiff.STATE_SCALE,
                                               f.copy(), A)  # fmt: skip
        kernels.full_rhs_jacobian_layered(x0, uk, w, p, f, A)
        x_ekf = x0.copy()
        n_ekf = ekf._ekf3_sdirk3_step_linearised(x_ekf, uk, w, stiff.NO_STIFFNESS, p, 1e-3, ekf.EKF3_NEWTON_SCALE,
                                                 f, A)  # fmt: skip
        if n_plant < 0:  # a snap-through the plant's step too cannot take in one step: EKF3 retries it
            continue
        assert n_ekf > 0
        assert np.all(np.abs(x_ekf - x_plant) <= 1e-3 * ekf.EKF3_NEWTON_SCALE)
        iters.append((n_plant, n_ekf))
    n_plant, n_ekf = np.array(iters).T
    assert len(iters) >= 30 and n_ekf.mean() < 0.7 * n_plant.mean()


def test_a_newton_iteration_that_turns_nan_is_a_failed_step_not_a_converged_one(genb):
    """stiff._stage's convergence test: a NaN correction used to pass ``e > err`` as converged, so a step whose
    stage went non-finite returned success with a NaN state; EKF3 then reset as implausible (ideal robot 3 of
    stop 35's study, a flipping push on manual_pushing) instead of retrying in sub-steps. Both SDIRK3 copies, the
    plant's and EKF3's, now fail the step."""
    p, w = genb.to_vector(), np.zeros(3)
    xr, u = random_states(1)
    x0 = full_states(xr, p)[0]
    f, A = np.empty(6), np.empty((6, 6))
    kernels.full_rhs_jacobian(x0, u[0], w, p, f, A)
    f_nan = f.copy()
    f_nan[5] = np.nan  # a non-finite slope: every stage's Newton correction is NaN
    for step, scale in ((stiff.sdirk3_step_linearised, stiff.STATE_SCALE),
                        (ekf._ekf3_sdirk3_step_linearised, ekf.EKF3_NEWTON_SCALE)):  # fmt: skip
        x = x0.copy()
        assert step(x, u[0], np.array([np.nan, 0.0, 0.0]), stiff.NO_STIFFNESS, p, 1e-3, scale, f_nan.copy(), A) < 0
        x = x0.copy()
        assert step(x, u[0], w, stiff.NO_STIFFNESS, p, 1e-3, scale, f.copy(), A) > 0 and np.all(np.isfinite(x))


@pytest.mark.parametrize(
    "model,n,rate", [(0, 4, 2), (ekf.EKF2_AUGMENTED, 8, 2), (1, 6, 3), (ekf.EKF3_AUGMENTED, 10, 3)]
)
def test_a_reacquisition_transient_is_plausible_and_a_runaway_is_not(model, n, rate):
    """state_plausible's rate limit (ekf.RATE_LIMIT): a re-acquisition from a start 34 deg off passes through
    93-100.5 rad/s (realistic robot 2 of stop 36's study), which the old limit of 100 took for divergence and
    reset, at the same wrong start each time. 150 rad/s is now plausible; 2000 rad/s, |alpha| > 1.5 rad and NaN
    are not."""
    x = np.zeros(n)
    x[rate] = 150.0  # EKF2 [q_x, alpha, q_x_dot, alpha_dot, ...]; EKF3 [q_x, q_y, alpha, q_x_dot, ...]
    assert ekf.state_plausible(model, x)
    x[rate] = 2000.0
    assert not ekf.state_plausible(model, x)
    x[rate] = 0.0
    x[1 if model in (0, ekf.EKF2_AUGMENTED) else 2] = 1.6
    assert not ekf.state_plausible(model, x)
    x[:] = 0.0
    x[0] = np.nan
    assert not ekf.state_plausible(model, x)


def _generic_augmented_rk4(x, P, u, p, Sf, h):
    """The generic ``rk4`` branch of ekf.predict for the augmented model, step by step (before the written-out
    :func:`ekf._predict_augmented_rk4`): _augmented_fA, _f stages, the covariance over all eight rows."""
    n, w = len(x), np.zeros(3)
    kx, f, A, scratch = np.zeros((4, n)), np.empty(n), np.empty((n, n)), np.empty((7, n, n))
    for st in range(4):
        c = 0.0 if st == 0 else (0.5 if st < 3 else 1.0)
        xs = x + (h * c * kx[st - 1] if st > 0 else 0.0)
        if st == 0:
            ekf._augmented_fA(xs, u, p, f, A)
        else:
            ekf._f(ekf.EKF2_AUGMENTED, xs, u, w, p, f)
        kx[st] = f
    x = x + h / 6.0 * (kx[0] + 2 * kx[1] + 2 * kx[2] + kx[3])
    ekf._rk4_covariance(A, P, Sf, h, scratch, n)
    return x, P


def test_augmented_rk4_prediction_equals_the_generic_branch(genb):
    """EKF2+states' written-out RK4 prediction (no allocation; the covariance over A's four nonzero rows) is the
    generic branch's arithmetic, to rounding (1e-13): with the moment state alone (the force stays 0, as an
    inactive state does) and with a force (its df/dd column saw d_x + 1 - 1 before). Not bit for bit: the
    fast-math kernels round by the code they are inlined into (design notes sec. 19); a fresh build's
    moment-only steps differed by 1e-15 relative."""
    p = genb.to_vector()
    xr, u = random_states(20)
    ws = ekf.workspace(ekf.N_AUGMENTED)
    for k, (x4, uk) in enumerate(zip(xr, u, strict=True)):
        force = k % 2 == 1
        x0 = np.r_[x4, 0.3 if force else 0.0, 2e-3, 1e-4, -2e-4]
        m = RNG.normal(size=(ekf.N_AUGMENTED, ekf.N_AUGMENTED + 2))
        P0 = (m @ m.T) * np.outer(*2 * [np.array([1e-5, 1e-3, 1e-3, 0.1, 1e-2, 1e-4, 1e-4, 1e-4])])
        if not force:  # the force inactive: its row and column of P and its noise are zero
            P0[4, :] = P0[:, 4] = 0.0
        Sf = 10.0 ** RNG.uniform(-9, -1, ekf.N_AUGMENTED)
        Sf[4] = Sf[4] if force else 0.0
        x, P = x0.copy(), P0.copy()
        ws.A[:] = np.nan  # the entries of A that the written-out step does not write, it does not read
        n_sub = ekf.predict(ekf.EKF2_AUGMENTED, 1, x, P, uk, p, Sf, 1e-3, 1e-6, ws)  # > 1: beyond RK4's stability
        x_ref, P_ref = x0.copy(), P0.copy()
        for _ in range(n_sub):
            x_ref, P_ref = _generic_augmented_rk4(x_ref, P_ref, uk, p, Sf, 1e-3 / n_sub)
        np.testing.assert_allclose(x, x_ref, rtol=1e-13, atol=1e-18)
        d = np.sqrt(np.outer(np.diag(P_ref), np.diag(P_ref))) + 1e-300
        assert np.max(np.abs(P - P_ref) / d) < 1e-13
        if not force:  # the inactive force's row and column stay exactly zero
            assert not P[4].any() and not P[:, 4].any()
        np.testing.assert_array_equal(x[4:], x0[4:])  # d and b are constant over the step


def test_an_ekf2_rk4_step_beyond_rk4s_stability_is_split_into_sub_steps(genb):
    """Where the reduced model's fast damping mode puts lambda h beyond RK4's stability (|lambda h| > 2.785 on the
    real axis; drawn realistic robots pushed past alpha = 19.5 deg at 1 kHz), one RK4 step amplifies that mode and
    the filter's alpha_dot runs away (their resets on manual_pushing, design notes sec. 14). The step is then k
    equal sub-steps: k kernel steps of h / k to rounding, the readable reference's split to rounding, and bounded
    where the unsplit step runs away. Elsewhere it is the single step it always was."""
    from tplat_sensing.estimators.ekf_reference import ReferenceEkf

    stiff = genb.replace(eta_h=tuple(3.0 * e for e in genb.eta_h))  # the drawn robots' damping is higher
    p = stiff.to_vector()
    f, A = np.zeros(4), np.zeros((4, 4))
    xr, u = random_states(60)
    for x, uk in zip(xr, u, strict=True):  # the rate: A's largest |eigenvalue|, within 3 %
        _generated.reduced_rhs_jacobian(x, uk, np.zeros(3), p, f, A)
        lam = np.max(np.abs(np.linalg.eigvals(A)))
        assert abs(ekf.damping_rate(A) - lam) < 0.03 * lam
    x0, u0, h = np.array([0.0, 0.45, 0.0, 0.0]), np.zeros(2), 1e-3
    _generated.reduced_rhs_jacobian(x0, u0, np.zeros(3), p, f, A)
    assert ekf.damping_rate(A) * h > 2.785  # beyond RK4's stability
    Sf, ws = np.array([0.0, 0.0, 1e-6, 1e-2]), ekf.workspace(4)
    P0 = np.diag([1e-8, 1e-6, 1e-6, 1e-3])
    x, P = x0.copy(), P0.copy()
    k = ekf.predict(0, 1, x, P, u0, p, Sf, h, 1e-6, ws)
    assert 2 <= k <= 4
    xk, Pk = x0.copy(), P0.copy()
    for _ in range(k):
        assert ekf.predict(0, 1, xk, Pk, u0, p, Sf, h / k, 1e-6, ws) == 1
    # k steps of h / k to rounding: bit for bit alone, but 1 ulp apart (4e-16 relative) in one run of the
    # parallel suite at stop 38, cause not isolated (the fast-math model kernels' code depends on where
    # they are compiled in; docs/design-notes.md sec. 15, "Stop 37")
    np.testing.assert_allclose(x, xk, rtol=1e-14, atol=0)
    np.testing.assert_allclose(P, Pk, rtol=1e-14, atol=1e-300)
    ref = ReferenceEkf(stiff, "ekf2", Sf, np.array([1e-8, 1e-8]))
    x_ref, P_ref = ref.predict(x0.copy(), P0.copy(), u0, h, "rk4")
    np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(P, P_ref, rtol=1e-10, atol=1e-20)
    # the augmented EKF2 splits by the same rule (its velocity block is the reduced model's)
    xa, Pa = np.r_[x0, 0.0, 0.0, 0.0, 0.0], np.diag([1e-8, 1e-6, 1e-6, 1e-3, 0.0, 1e-8, 0.0, 0.0])
    assert ekf.predict(ekf.EKF2_AUGMENTED, 1, xa, Pa, u0, p, np.r_[Sf, 0.0, 1e-9, 0.0, 0.0], h, 1e-6,
                       ekf.workspace(ekf.N_AUGMENTED)) == k  # fmt: skip
    np.testing.assert_allclose(xa[:4], x, rtol=1e-13, atol=1e-18)
    # 40 steps: unsplit, the fast mode grows by |R(lambda h)| > 1 per step; split, the state stays put
    xs, Ps, xu, Pu = x0.copy(), P0.copy(), x0.copy(), P0.copy()
    for _ in range(40):
        ekf.predict(0, 1, xs, Ps, u0, p, Sf, h, 1e-6, ws)
        ekf._predict_reduced_rk4(xu, Pu, u0, p, Sf, h, ws.f, ws.A, ws.kx, ws.x_stage, ws.w, np.inf)
    assert abs(xs[3]) < 10.0 and abs(xs[1] - x0[1]) < 0.05
    assert not abs(xu[3]) < 1e3  # rad/s, or not finite

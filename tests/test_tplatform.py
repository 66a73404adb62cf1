"""T-Platform model (ch. 4): reference gradients vs finite differences, compiled kernels vs reference."""

from __future__ import annotations

import numpy as np
import pytest

from tplat_sensing.models import _generated
from tplat_sensing.models import tplatform as tp
from tplat_sensing.models.kernels import ModelKernels, kernels
from tplat_sensing.params import PARAM_NAMES

RNG = np.random.default_rng(7)
# configurations across the working range: q_x [m], q_y [m], alpha [rad]
Q_SAMPLES = [np.array([RNG.uniform(-12e-3, 12e-3), RNG.uniform(-2.5e-3, 0), RNG.uniform(-0.5, 0.5)]) for _ in range(6)]
Q_SAMPLES.append(np.array([0.0, -2e-6, 0.0]))
U_SAMPLES = [np.array([0.0, 0.0]), np.array([3000.0**2, 0.0]), np.array([1200.0**2, 2500.0**2])]
STEP = np.array([1e-6, 1e-7, 1e-5, 1e-4, 1e-4, 1e-3])  # central-difference steps per state component


def fd_grad(f, x, steps):
    return np.array([(f(x + s * e) - f(x - s * e)) / (2 * s) for s, e in zip(steps, np.eye(len(x)), strict=True)])


def fd_jac(f, x, steps):
    return np.column_stack(
        [(f(x + s * e) - f(x - s * e)) / (2 * s) for s, e in zip(steps, np.eye(len(x)), strict=True)]
    )


def rel_err(a, b):
    """Max error relative to the largest entry of the reference (entries of mixed units)."""
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300)


def rel_err_cols(a, b):
    """Column-wise relative error: each column (one state derivative) scaled by its own magnitude."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-300)
    return np.max(np.abs(a - b) / scale)


@pytest.mark.parametrize("q", Q_SAMPLES)
@pytest.mark.parametrize("u", U_SAMPLES)
def test_reference_gradient_equals_fd_of_energy(genb, q, u):
    g = tp.potential_gradient(q, u, genb)
    fd = fd_grad(lambda z: tp.potential(z, u, genb), q, STEP[:3])
    assert rel_err(g, fd) < 1e-6
    assert rel_err(tp.beam_gradient(q, genb), fd_grad(lambda z: tp.beam_energy(z, genb), q, STEP[:3])) < 1e-6


@pytest.mark.parametrize("q", Q_SAMPLES)
def test_length_jacobian_equals_fd(genb, q):
    J = tp.dea_length_jacobian(q, genb)
    assert rel_err_cols(J, fd_jac(lambda z: tp.dea_lengths(z, genb), q, STEP[:3])) < 1e-6


@pytest.mark.parametrize("q", Q_SAMPLES[:4])
def test_reduced_coupling_and_gradient_equal_fd(genb, q):
    r = q[[0, 2]]
    qy, g, H = tp.reduced_qy_derivatives(r, genb)
    assert qy == pytest.approx(tp.reduced_qy(r, genb))
    assert rel_err(g, fd_grad(lambda z: tp.reduced_qy(z, genb), r, STEP[[0, 2]])) < 1e-6
    assert rel_err(H, fd_jac(lambda z: tp.reduced_qy_derivatives(z, genb)[1], r, STEP[[0, 2]])) < 1e-6
    u = U_SAMPLES[1]
    gr = tp.reduced_potential_gradient(r, u, genb)
    assert rel_err(gr, fd_grad(lambda z: tp.reduced_potential(z, u, genb), r, STEP[[0, 2]])) < 1e-6


def test_reduced_coupling_satisfies_4_20(genb):
    """On q_y(q_x, alpha) of (4.21) the beam's vertical force dV_b/dq_y equals tau_y."""
    for q in Q_SAMPLES:
        r = q[[0, 2]]
        assert tp.beam_gradient(tp.q_of_r(r, genb), genb)[1] == pytest.approx(genb.tau_y, rel=1e-9)


@pytest.mark.parametrize("q", Q_SAMPLES)
@pytest.mark.parametrize("u", U_SAMPLES)
def test_kernels_match_reference(genb, q, u):
    mk = ModelKernels(genb)
    qd = np.array([0.02, -0.003, 0.8])
    x = np.r_[q, qd]
    w = np.array([0.01, -0.02, 1e-4])
    np.testing.assert_allclose(mk.lengths(q), tp.dea_lengths(q, genb), rtol=1e-13)
    np.testing.assert_allclose(mk.length_jacobian(q), tp.dea_length_jacobian(q, genb), rtol=1e-10, atol=1e-14)
    assert mk.potential(q, u) == pytest.approx(tp.potential(q, u, genb), rel=1e-11)
    assert rel_err(mk.gradient(q, u), tp.potential_gradient(q, u, genb)) < 1e-10
    assert rel_err_cols(mk.full_rhs(x, u, w), tp.full_rhs(x, u, genb, w)) < 1e-10
    xi = x[[0, 2, 3, 5]]
    assert rel_err_cols(mk.reduced_rhs(xi, u, w), tp.reduced_rhs(xi, u, genb, w)) < 1e-10
    np.testing.assert_allclose(mk.q_of_r(q[[0, 2]]), tp.q_of_r(q[[0, 2]], genb), rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("q", Q_SAMPLES[:5])
def test_kernel_hessians_equal_fd_of_gradients(genb, q):
    mk = ModelKernels(genb)
    u = U_SAMPLES[2]
    H = mk.hessian(q, u)
    assert rel_err_cols(H, fd_jac(lambda z: mk.gradient(z, u), q, STEP[:3])) < 1e-6
    np.testing.assert_allclose(H, H.T, rtol=1e-9, atol=1e-12 * np.max(np.abs(H)))
    r = q[[0, 2]]
    Hr = mk.reduced_hessian(r, u)
    assert rel_err_cols(Hr, fd_jac(lambda z: mk.reduced_gradient(z, u), r, STEP[[0, 2]])) < 1e-6


@pytest.mark.parametrize("q", Q_SAMPLES[:5])
@pytest.mark.parametrize("u", U_SAMPLES[1:])
def test_state_jacobians_equal_fd_of_reference(genb, q, u):
    """A = df/dx (5.7) for EKF3 (4.19) and EKF2 (4.26), against the independent numpy reference."""
    mk = ModelKernels(genb)
    x = np.r_[q, 0.02, -0.003, 0.8]
    A = mk.full_jacobian(x, u)
    assert rel_err_cols(A.T, fd_jac(lambda z: tp.full_rhs(z, u, genb), x, STEP).T) < 1e-6
    xi = x[[0, 2, 3, 5]]
    Ar = mk.reduced_jacobian(xi, u)
    assert rel_err_cols(Ar.T, fd_jac(lambda z: tp.reduced_rhs(z, u, genb), xi, STEP[[0, 2, 3, 5]]).T) < 1e-6
    # measurement Jacobian C = dh/dx (5.9) of the reduced model
    C = mk.reduced_length_jacobian(xi[:2])
    assert rel_err_cols(C, fd_jac(lambda z: tp.reduced_lengths(z, genb), xi[:2], STEP[[0, 2]])) < 1e-6
    assert rel_err_cols(tp.reduced_length_jacobian(xi[:2], genb), C) < 1e-12  # the readable one


def test_the_lengths_see_one_pose_direction_at_the_wells_a_hundred_times_less(genb):
    """The pushing floor (design notes sec. 14): at both wells of Table B.2 the lengths' Jacobian (4.26)
    has a condition number near 100, and its weak direction is alpha with about -1.8 mm of q_x per deg,
    so that one sample of the lengths, each with 35 um of noise, fixes alpha only to over a degree."""
    from tplat_sensing.models.equilibria import reduced_critical_points

    wells = [e for e in reduced_critical_points(genb, 0.0) if e.stable]
    assert len(wells) == 2
    for eq in wells:
        o = tp.length_observability((eq.q[0], eq.q[2]), genb)
        w = o["weak_direction"]
        assert 50 < o["condition"] < 200
        assert -2.2 < w[0] * 1e3 / np.degrees(w[1]) < -1.5  # mm of q_x per deg of alpha
        sigma = o["pose_sigma"]
        assert np.degrees(sigma[1]) > 1.0 and sigma[0] > 1.5e-3
        # the strong direction alone would be 35 um / 0.15 = 0.24 mm
        assert 0.1 < o["singular_values"][0] < 0.2


def test_compiled_and_interpreted_generated_code_agree(genb):
    """numba-compiled kernels vs the same generated code run by the Python interpreter."""
    if not kernels.jitted:
        pytest.skip("TPLAT_NO_JIT set: nothing compiled to compare")
    p = genb.to_vector()
    x = np.r_[Q_SAMPLES[0], 0.02, -0.003, 0.8]
    u, w = U_SAMPLES[2], np.zeros(3)
    f1, A1, f2, A2 = np.empty(6), np.empty((6, 6)), np.empty(6), np.empty((6, 6))
    kernels.full_rhs_jacobian(x, u, w, p, f1, A1)
    _generated.full_rhs_jacobian(x, u, w, p, f2, A2)
    np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=0)
    np.testing.assert_allclose(A1, A2, rtol=1e-12, atol=1e-12 * np.abs(A2).max())
    xi = x[[0, 2, 3, 5]]
    f1, A1, f2, A2 = np.empty(4), np.empty((4, 4)), np.empty(4), np.empty((4, 4))
    kernels.reduced_rhs_jacobian(xi, u, w, p, f1, A1)
    _generated.reduced_rhs_jacobian(xi, u, w, p, f2, A2)
    np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=0)
    np.testing.assert_allclose(A1, A2, rtol=1e-12, atol=1e-12 * np.abs(A2).max())


def test_damping_matrix_positive_definite(genb):
    for q in Q_SAMPLES:
        assert np.min(np.linalg.eigvalsh(tp.damping_matrix(q, genb))) > 0


@pytest.mark.slow
def test_generated_kernels_are_up_to_date():
    """The committed _generated.py is exactly what the symbolic derivation produces now."""
    from tplat_sensing.models import codegen

    assert codegen.generate() == codegen.GENERATED.read_text(), "run: python -m tplat_sensing.models.codegen"


@pytest.mark.slow
def test_layered_kernels_equal_the_expanded_model(genb):
    """The layered kernels (codegen._ReducedLayers, _FullLayers: (4.26) and (4.19) through their intermediates,
    A by the chain rule): reduced_rhs, reduced_rhs_jacobian and reduced_rhs_jacobian_forcing (EKF2's), and
    full_rhs_layered, full_rhs_jacobian_layered (EKF3's). Held to the expanded sympy model (codegen._Model's
    f_red, f_full, from which the plant's full_rhs is generated) in 40-digit arithmetic, with A and B by
    central differences there (steps 1e-15 of each variable's scale: truncation below 1e-25), at states of
    both wells and nonzero w."""
    import mpmath
    import sympy as sp

    from tplat_sensing.models import codegen

    m = codegen._Model()
    params = [sp.Symbol(n, real=True) for n in PARAM_NAMES]
    p = genb.to_vector()
    rng = np.random.default_rng(5)
    cases = (  # variables, their scales, expanded f, the layered kernels (f alone, f and A[, B])
        ([m.rx, m.ra, m.drx, m.dra], [1e-3, 0.1, 1e-2, 1.0], m.f_red, "reduced"),
        ([m.qx, m.qy, m.al, m.dqx, m.dqy, m.dal], [1e-3, 1e-5, 0.1, 1e-2, 1e-4, 1.0], m.f_full, "full"),
    )
    with mpmath.workdps(40):
        pm = [mpmath.mpf(float(v)) for v in p]
        for xs, x_scale, f_expr, kind in cases:
            nx = len(xs)
            f_mp = sp.lambdify(xs + [m.u1, m.u2] + list(m.w) + params, list(f_expr), modules="mpmath")
            scale = np.r_[x_scale, 0.1, 1e-2]  # then w_x, w_alpha
            for _ in range(6):
                alpha = rng.choice([-1, 1]) * rng.uniform(0.05, 0.6)
                x = (np.array([rng.uniform(-8e-3, 8e-3), alpha, rng.normal(0, 0.02), rng.normal(0, 2.0)]) if nx == 4
                     else np.array([rng.uniform(-8e-3, 8e-3), rng.normal(-2e-4, 1e-4), alpha, rng.normal(0, 0.02),
                                    rng.normal(0, 1e-3), rng.normal(0, 2.0)]))  # fmt: skip
                u = rng.uniform(0, 3000, 2) ** 2
                w = np.array([rng.normal(0, 0.3), rng.normal(0, 0.05), rng.normal(0, 3e-3)])
                args = [mpmath.mpf(float(v)) for v in (*x, *u, *w)]

                def d_at(i, h, args=args, f_mp=f_mp):
                    a_p, a_m = list(args), list(args)
                    a_p[i] += h
                    a_m[i] -= h
                    diff = mpmath.matrix(f_mp(*a_p, *pm)) - mpmath.matrix(f_mp(*a_m, *pm))
                    return np.array([float(v) for v in diff / (2 * h)])

                f_ref = np.array([float(v) for v in f_mp(*args, *pm)])
                A_ref = np.column_stack([d_at(i, mpmath.mpf(1e-15) * scale[i]) for i in range(nx)])
                B_ref = np.column_stack(
                    [d_at(i, mpmath.mpf(1e-15) * scale[nx + k]) for k, i in ((0, nx + 2), (1, nx + 4))]
                )
                fs = np.abs(f_ref[nx // 2 :]).max()  # f is a difference of forces that cancel: rounding to their scale
                got_f, got_A = [np.empty(nx)], []
                if kind == "reduced":
                    _generated.reduced_rhs(x, u, w, p, got_f[0])
                    for fn in (_generated.reduced_rhs_jacobian, _generated.reduced_rhs_jacobian_forcing):
                        f, A, B = np.empty(4), np.empty((4, 4)), np.empty((4, 2))
                        fn(x, u, w, p, f, A, *((B,) if fn is _generated.reduced_rhs_jacobian_forcing else ()))
                        got_f.append(f)
                        got_A.append(A)
                    assert np.max(np.abs(B - B_ref) / np.abs(B_ref).max(axis=0)) < 1e-12
                else:
                    _generated.full_rhs_layered(x, u, w, p, got_f[0])
                    f, A = np.empty(6), np.empty((6, 6))
                    _generated.full_rhs_jacobian_layered(x, u, w, p, f, A)
                    got_f.append(f)
                    got_A.append(A)
                for f in got_f:
                    assert np.abs(f - f_ref).max() < 1e-12 * fs, kind
                for A in got_A:
                    assert np.max(np.abs(A - A_ref) / (np.abs(A_ref).max(axis=0) + 1e-300)) < 1e-11, kind

"""Symbolic derivation of the T-Platform model and generation of its compiled kernels.

Run ``python -m tplat_sensing.models.codegen`` to rewrite
``_generated.py``. The equations are the same as in
:mod:`tplat_sensing.models.tplatform` (same readings, see that module's
docstring), written once more in sympy so that gradients, Hessians and the
state Jacobians A = df/dx (5.7) and C = dh/dx (5.9) are exact derivatives.
Common subexpressions are eliminated and the result printed as plain scalar
Python, which :mod:`tplat_sensing.models.kernels` compiles with numba.

Generated functions (p = parameter vector in the order of ``PARAM_NAMES``):

* full model (4.19), x = [q, q_dot]:   full_lengths, full_length_jacobian,
  full_potential, full_gradient, full_hessian, full_rhs, full_rhs_jacobian (the plant's),
  and full_rhs_layered, full_rhs_jacobian_layered (EKF3's: through the model's intermediates)
* reduced model (4.26), xi = [r, r_dot]: reduced_q, reduced_lengths,
  reduced_length_jacobian, reduced_potential, reduced_gradient,
  reduced_hessian, reduced_rhs, reduced_rhs_jacobian, reduced_rhs_jacobian_forcing (f, A and
  df/dw of the forces on q_x and alpha, for the augmented EKF2)
* fused for the EKF2 step (5.6)-(5.9): reduced_lengths_jacobian (h and C in one
  pass; EKF3's full_lengths_jacobian alike) and second_order_rk4_covariance (the RK4 covariance transition of any
  4-state second-order system, A = [[0, I], [A_lo]], written out in scalars), with the
  random-walk states of the augmented EKF2: augmented_rk4_covariance (all four) and
  moment_rk4_covariance (the moment state alone)
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from tplat_sensing.params import PARAM_NAMES

GENERATED = Path(__file__).with_name("_generated.py")


def _symbols() -> dict[str, sp.Symbol]:
    return {name: sp.Symbol(name, real=True) for name in PARAM_NAMES}


_PM = sp.Matrix(
    [[sp.Rational(6, 5), -sp.Rational(1, 10)], [-sp.Rational(1, 10), sp.Rational(2, 15)]]
)  # (4.12): the BCM's P and Q
_QM = sp.Matrix([[-sp.Rational(1, 700), sp.Rational(1, 1400)], [sp.Rational(1, 1400), -sp.Rational(11, 6300)]])


class _Model:
    """The T-Platform equations in sympy."""

    def __init__(self) -> None:
        P = self.P = _symbols()
        self.qx, self.qy, self.al = sp.symbols("q_x q_y alpha", real=True)
        self.dqx, self.dqy, self.dal = sp.symbols("dq_x dq_y dalpha", real=True)
        self.u1, self.u2 = sp.symbols("u_1 u_2", real=True)
        self.w = sp.symbols("w_x w_y w_a", real=True)
        q = sp.Matrix([self.qx, self.qy, self.al])
        self.q = q
        c, s = sp.cos(self.al), sp.sin(self.al)
        # (4.8)-(4.9): pivot vectors and lengths (4.7)
        e1x = self.qx + P["a_1"] - P["w_1"] * c - (P["b_top"] / 2 - P["v_1"]) * s
        e1y = self.qy - P["b_1"] + P["l_b"] + P["b_top"] / 2 - P["w_1"] * s + (P["b_top"] / 2 - P["v_1"]) * c
        e2x = self.qx - P["a_2"] + P["w_2"] * c - (P["b_top"] / 2 - P["v_2"]) * s
        e2y = self.qy - P["b_2"] + P["l_b"] + P["b_top"] / 2 + P["w_2"] * s + (P["b_top"] / 2 - P["v_2"]) * c
        self.lengths = sp.Matrix([
            sp.sqrt(e1x**2 + e1y**2) - 2 * P["l_cr1"],
            sp.sqrt(e2x**2 + e2y**2) - 2 * P["l_cr2"],
        ])  # fmt: skip
        # (4.12) beam constraint model
        lb, bt = P["l_b"], P["b_top"]
        ux = bt / (2 * lb) * (1 - c) + self.qy / lb
        nu = sp.Matrix([-bt / (2 * lb) * s - self.qx / lb, self.al])
        G = sp.Matrix([[12, -6], [-6, 4]])
        Pm, Q = _PM, _QM
        quad = lambda Mx: (nu.T * Mx * nu)[0, 0]  # noqa: E731
        V_b = P["E"] * P["I"] / (2 * lb) * (quad(G) + (ux + quad(Pm) / 2) ** 2 / (P["I"] / (P["A"] * lb**2) - quad(Q)))
        # (4.13) DEA potential, read as (3.62) per DEA
        u = (self.u1, self.u2)
        V_de = 0
        self.visc = []
        for j, tag in ((0, "1"), (1, "2")):
            L1, L3 = P[f"L_1_{tag}"], P[f"L_3_{tag}"]
            area = sp.pi * (P[f"R_o_{tag}"] ** 2 - P[f"R_i_{tag}"] ** 2)
            lj = self.lengths[j]
            inv = 2 * L1 / lj + lj**2 / L1**2 - 3
            yeoh = sum(P[f"C_{tag}{h}"] * inv**h for h in (1, 2, 3))
            gamma = P["eps_0"] * P["eps_r"] * P["eta_b"] * P[f"alpha_e_{tag}"] * area / (2 * L3**2)
            V_de += area * L1 * yeoh - gamma * lj * u[j]
            self.visc.append(P[f"eta_{tag}"] * area / lj)
        self.V = P["m_H"] * P["g"] * self.qy + V_b + V_de
        self.grad = sp.Matrix([sp.diff(self.V, v) for v in q])
        self.J = self.lengths.jacobian(q)
        qd = sp.Matrix([self.dqx, self.dqy, self.dal])
        self.qd = qd
        D = sp.diag(P["d_x"], P["d_y"], P["d_alpha"]) + self.J.T * sp.diag(*self.visc) * self.J
        self.D = D
        Minv = sp.diag(1 / P["m_H"], 1 / P["m_H"], 1 / P["J_H"])
        acc = Minv * (-self.grad - D * qd + sp.Matrix(self.w))
        self.f_full = sp.Matrix.vstack(qd, acc)
        self.x_full = sp.Matrix.vstack(q, qd)

        # reduced model (4.21)-(4.26)
        self.rx, self.ra = sp.symbols("r_x r_a", real=True)
        self.drx, self.dra = sp.symbols("dr_x dr_a", real=True)
        cr, sr = sp.cos(self.ra), sp.sin(self.ra)
        nur = sp.Matrix([-bt / (2 * lb) * sr - self.rx / lb, self.ra])
        Gam = -lb / 2 * Pm - P["tau_y"] * lb**3 / (P["E"] * P["I"]) * Q
        qy_r = (nur.T * Gam * nur)[0, 0] + P["tau_y"] * lb / (P["E"] * P["A"]) - bt / 2 * (1 - cr)
        self.qy_r = qy_r
        r = sp.Matrix([self.rx, self.ra])
        self.r = r
        self.q_r = sp.Matrix([self.rx, qy_r, self.ra])
        sub = {self.qx: self.rx, self.qy: qy_r, self.al: self.ra}
        grad_qy = sp.Matrix([sp.diff(qy_r, v) for v in r])
        hess_qy = sp.hessian(qy_r, r)
        Jqr = sp.Matrix([[1, 0], [grad_qy[0], grad_qy[1]], [0, 1]])
        rd = sp.Matrix([self.drx, self.dra])
        self.rd = rd
        self.lengths_r = self.lengths.subs(sub)
        self.V_r = self.V.subs(sub)
        gradq_at_r = self.grad.subs(sub)
        self.grad_r = Jqr.T * gradq_at_r
        D_at_r = D.subs(sub)
        M = sp.diag(P["m_H"], P["m_H"], P["J_H"])
        Mr = Jqr.T * M * Jqr
        Dr = Jqr.T * D_at_r * Jqr
        coriolis = P["m_H"] * grad_qy * (rd.T * hess_qy * rd)[0, 0]
        rhs = -self.grad_r - coriolis - Dr * rd + Jqr.T * sp.Matrix(self.w)
        det = Mr[0, 0] * Mr[1, 1] - Mr[0, 1] * Mr[1, 0]
        Mr_inv = sp.Matrix([[Mr[1, 1], -Mr[0, 1]], [-Mr[1, 0], Mr[0, 0]]]) / det
        # expanded f of (4.26): the generated kernels take f and A from _ReducedLayers; this is their check
        # (tests/test_tplatform.py: test_layered_reduced_kernels_equal_the_expanded_model)
        self.f_red = sp.Matrix.vstack(rd, Mr_inv * rhs)
        self.x_red = sp.Matrix.vstack(r, rd)


class _Layers:
    """Definitions in order, each a small expression of the variables and of earlier definitions.

    ``let`` names an expression; ``d`` differentiates through the definitions by the chain rule
    (forward mode, memoised per definition and variable), so a derivative is again a short list of
    definitions instead of the expanded expression that sympy's ``diff`` of the whole model gives.
    Derivatives of cos, sin and square roots are written back in terms of their definitions
    (d cos(a) = -s da with s = sin(a) defined).
    """

    def __init__(self) -> None:
        self.defs: list[tuple[sp.Symbol, sp.Expr]] = []
        self.expr: dict[sp.Symbol, sp.Expr] = {}
        self.order: dict[sp.Symbol, int] = {}  # iteration in definition order: the output must not depend on hashing
        self.back: dict[sp.Expr, sp.Symbol] = {}
        self.memo: dict[tuple[sp.Symbol, sp.Symbol], sp.Expr] = {}

    def let(self, expr: sp.Expr, name: str | None = None) -> sp.Expr:
        expr = sp.sympify(expr)
        if expr.is_Atom:
            return expr
        sym = sp.Symbol(name or f"d{len(self.defs)}", real=True)
        if sym in self.expr:
            raise ValueError(f"{sym} is defined twice")
        self.order[sym] = len(self.defs)
        self.defs.append((sym, expr))
        self.expr[sym] = expr
        if isinstance(expr, (sp.cos, sp.sin)) or (expr.is_Pow and not expr.exp.is_Integer):
            self.back[expr] = sym
        return sym

    def d(self, e: sp.Expr, v: sp.Symbol) -> sp.Expr:
        """d e / d v, e an expression of variables and defined symbols."""
        e = sp.sympify(e)
        if e in self.expr:
            if (e, v) not in self.memo:
                self.memo[(e, v)] = self.let(self.d(self.expr[e], v))
            return self.memo[(e, v)]
        out = sp.diff(e, v)
        for m in sorted(e.free_symbols & self.expr.keys(), key=self.order.__getitem__):
            dm = self.d(m, v)
            if dm != 0:
                out += sp.diff(e, m) * dm
        return out.subs(self.back) if self.back else out

    def jacobian(self, f: sp.Matrix, wrt: list[sp.Symbol]) -> sp.Matrix:
        """df/dwrt through the definitions (:meth:`d` entry by entry)."""
        return sp.Matrix(len(f), len(wrt), lambda i, j: self.d(f[i], wrt[j]))


def _layered_forces(L: _Layers, P: dict[str, sp.Symbol], q: tuple, u: tuple, c: sp.Symbol, s: sp.Symbol,
                    k: sp.Expr, inv_lb: sp.Expr, nu0: sp.Expr) -> tuple[list, list, list, list]:  # fmt: skip
    """The platform's generalised forces in layers: dV/dq (4.17) at q = (q_x, q_y, alpha), and what D (4.14) needs.

    u: the squared actuation voltages; c, s: cos and sin of alpha; k = b_top / (2 l_b); nu0 = -k s - q_x / l_b (4.12). Returns J = dl/dq per DEA
    (4.16), the DEAs' forces dV_DE/dl (3.62), their viscous coefficients eta A / l, and dV/dq.
    """
    qx, qy, al = q
    u1, u2 = u
    lb, bt, m, Pm, Q = P["l_b"], P["b_top"], P["m_H"], _PM, _QM
    # (4.7)-(4.9), (4.16): pivot vectors, lengths, J = dl/dq; (3.62): each DEA's force dV_DE/dl
    Jq, F, visc = [], [], []
    for j, tag, sg in ((0, "1", 1), (1, "2", -1)):
        hv = bt / 2 - P[f"v_{tag}"]
        wj = P[f"w_{tag}"]
        ex = L.let(qx + sg * P[f"a_{tag}"] - sg * wj * c - hv * s, f"e{tag}x")
        ey = L.let(qy - P[f"b_{tag}"] + lb + bt / 2 - sg * wj * s + hv * c, f"e{tag}y")
        n = L.let(sp.sqrt(ex**2 + ey**2), f"n{tag}")
        inv_n = L.let(1 / n, f"inv_n{tag}")
        lj = L.let(n - 2 * P[f"l_cr{tag}"], f"l{tag}")
        Jq.append((L.let(ex * inv_n, f"J{tag}x"), L.let(ey * inv_n, f"J{tag}y"),
                   L.let((ex * (sg * wj * s - hv * c) + ey * (-sg * wj * c - hv * s)) * inv_n, f"J{tag}a")))  # fmt: skip
        area = L.let(sp.pi * (P[f"R_o_{tag}"] ** 2 - P[f"R_i_{tag}"] ** 2), f"area{tag}")
        L1, L3 = P[f"L_1_{tag}"], P[f"L_3_{tag}"]
        inv_l = L.let(1 / lj, f"inv_l{tag}")
        inv1 = L.let(2 * L1 * inv_l + lj**2 / L1**2 - 3, f"I{tag}")  # the Yeoh invariant of (3.62)
        dinv1 = L.let(-2 * L1 * inv_l**2 + 2 * lj / L1**2, f"dI{tag}")
        gamma = L.let(P["eps_0"] * P["eps_r"] * P["eta_b"] * P[f"alpha_e_{tag}"] * area / (2 * L3**2), f"gamma{tag}")
        yeoh = P[f"C_{tag}1"] + 2 * P[f"C_{tag}2"] * inv1 + 3 * P[f"C_{tag}3"] * inv1**2
        F.append(L.let(area * L1 * yeoh * dinv1 - gamma * (u1, u2)[j], f"F{tag}"))
        visc.append(L.let(P[f"eta_{tag}"] * area * inv_l, f"visc{tag}"))  # (4.14)
    # (4.12): V_b = E I / (2 l_b) (nu^T G nu + num^2 / den), num = u_x + nu^T P nu / 2, den = I / (A l_b^2) - nu^T Q nu
    ux = L.let(k * (1 - c) + qy * inv_lb, "ux")
    nuv = sp.Matrix([nu0, al])
    num = L.let(ux + (nuv.T * Pm * nuv)[0, 0] / 2, "num")
    inv_den = L.let(1 / (P["I"] / (P["A"] * lb**2) - (nuv.T * Q * nuv)[0, 0]), "inv_den")
    eil = L.let(P["E"] * P["I"] / (2 * lb), "eil")
    G = sp.Matrix([[12, -6], [-6, 4]])
    Gn, Pn, Qn = G * nuv, Pm * nuv, Q * nuv
    r1, r2 = L.let(2 * num * inv_den, "bq1"), L.let(2 * num**2 * inv_den**2, "bq2")
    dV_nu = [L.let(eil * (2 * Gn[i] + r1 * Pn[i] + r2 * Qn[i]), f"dVb_nu{i}") for i in range(2)]
    dV_ux = L.let(eil * r1, "dVb_ux")
    # dV/dq (4.17): nu0 = -k sin(alpha) - q_x / l_b, u_x = k (1 - cos(alpha)) + q_y / l_b
    gq = [L.let(-inv_lb * dV_nu[0] + Jq[0][0] * F[0] + Jq[1][0] * F[1], "gq_x"),
          L.let(m * P["g"] + inv_lb * dV_ux + Jq[0][1] * F[0] + Jq[1][1] * F[1], "gq_y"),
          L.let(-k * c * dV_nu[0] + dV_nu[1] + k * s * dV_ux + Jq[0][2] * F[0] + Jq[1][2] * F[1], "gq_a")]  # fmt: skip
    return Jq, F, visc, gq


class _ReducedLayers:
    """The reduced model (4.21)-(4.26) written in layers (:class:`_Layers`), for f and A = df/dx (5.7).

    The same equations as :class:`_Model`'s reduced model, evaluated through their intermediates:
    q_y(r) (4.21) with its gradient and Hessian (J_qr of (4.22), the Coriolis term of (4.23)), the
    pivot vectors and lengths (4.7)-(4.9) with J = dl/dq (4.16), each DEA's force dV_DE/dl of (3.62)
    as a scalar, the BCM's gradient (4.12) through nu, u_x and its quotient, D q_dot (4.25), M_r
    (4.24) and its 2 x 2 solve. A by the chain rule through them: f + A cost 0.35x the expanded
    derivation's, f 0.76x (design notes sec. 19).
    """

    def __init__(self) -> None:
        L = self.L = _Layers()
        P = _symbols()
        rx, ra, drx, dra = self.x = sp.symbols("r_x r_a dr_x dr_a", real=True)
        u1, u2 = self.u = sp.symbols("u_1 u_2", real=True)
        wx, wy, wa = self.w = sp.symbols("w_x w_y w_a", real=True)
        lb, bt, m, J_H = P["l_b"], P["b_top"], P["m_H"], P["J_H"]
        c, s = L.let(sp.cos(ra), "c"), L.let(sp.sin(ra), "s")
        inv_lb = L.let(1 / lb, "inv_lb")
        k = L.let(bt / 2 * inv_lb, "k")
        Pm, Q = _PM, _QM
        # (4.21): q_y(r) = nu^T Gamma nu + tau_y l_b / (E A) - b_top / 2 (1 - cos alpha), nu = [-k s - r_x / l_b, alpha]
        Gam = -lb / 2 * Pm - P["tau_y"] * lb**3 / (P["E"] * P["I"]) * Q
        g00, g01, g11 = L.let(Gam[0, 0], "gam00"), L.let(Gam[0, 1], "gam01"), L.let(Gam[1, 1], "gam11")
        nu0 = L.let(-k * s - rx * inv_lb, "nu0")
        qy = L.let(g00 * nu0**2 + 2 * g01 * nu0 * ra + g11 * ra**2 + P["tau_y"] * lb / (P["E"] * P["A"])
                   - bt / 2 * (1 - c), "qy")  # fmt: skip
        gx, ga = L.let(L.d(qy, rx), "qy_x"), L.let(L.d(qy, ra), "qy_a")  # J_qr's middle row (4.22)
        hxx, hxa, haa = L.d(gx, rx), L.d(gx, ra), L.d(ga, ra)
        Jq, F, visc, gq = _layered_forces(L, P, (rx, qy, ra), (u1, u2), c, s, k, inv_lb, nu0)
        # (4.25): D q_dot with q_dot = J_qr r_dot, D = diag(d) + J^T diag(eta A / l) J
        vy = L.let(gx * drx + ga * dra, "qd_y")
        ld = [L.let(Jq[j][0] * drx + Jq[j][1] * vy + Jq[j][2] * dra, f"ld{j + 1}") for j in range(2)]
        qd = (drx, vy, dra)
        Dv = [L.let(P[dn] * qd[i] + sum(visc[j] * Jq[j][i] * ld[j] for j in range(2)), f"Dqd{i}")
              for i, dn in enumerate(("d_x", "d_y", "d_alpha"))]  # fmt: skip
        cor = L.let(
            m * (hxx * drx**2 + 2 * hxa * drx * dra + haa * dra**2), "cor"
        )  # (4.23): m_H grad q_y (r_dot^T H r_dot)
        # (4.26): M_r r_ddot = J_qr^T (-dV/dq - D q_dot + w) - m_H grad q_y (r_dot^T H r_dot)
        gy = L.let(-gq[1] - Dv[1] + wy, "rhs_y")
        rhs0 = L.let(-gq[0] - Dv[0] + wx + gx * (gy - cor), "rhs0")
        rhs1 = L.let(-gq[2] - Dv[2] + wa + ga * (gy - cor), "rhs1")
        m00, m01, m11 = L.let(m + m * gx**2, "Mr00"), L.let(m * gx * ga, "Mr01"), L.let(J_H + m * ga**2, "Mr11")
        idet = L.let(1 / (m00 * m11 - m01**2), "inv_det")
        self.f = sp.Matrix([drx, dra, L.let((m11 * rhs0 - m01 * rhs1) * idet, "rdd_x"),
                            L.let((m00 * rhs1 - m01 * rhs0) * idet, "rdd_a")])  # fmt: skip


class _FullLayers:
    """The full model (4.19) written in layers (:class:`_Layers`), for EKF3's f and A = df/dx (5.7).

    x = [q, q_dot]; q_dot_dot = M^-1 (-dV/dq - D q_dot + w) with the forces of :func:`_layered_forces` and
    D = diag(d) + J^T diag(eta A / l) J (4.14). The same equations as :class:`_Model`'s ``f_full``, which the
    simulator's plant evaluates (expanded, in IEEE order: its bags do not depend on this derivation).
    """

    def __init__(self) -> None:
        L = self.L = _Layers()
        P = _symbols()
        qx, qy, al, dqx, dqy, dal = self.x = sp.symbols("q_x q_y alpha dq_x dq_y dalpha", real=True)
        self.u = sp.symbols("u_1 u_2", real=True)
        wx, wy, wa = self.w = sp.symbols("w_x w_y w_a", real=True)
        c, s = L.let(sp.cos(al), "c"), L.let(sp.sin(al), "s")
        inv_lb = L.let(1 / P["l_b"], "inv_lb")
        k = L.let(P["b_top"] / 2 * inv_lb, "k")
        nu0 = L.let(-k * s - qx * inv_lb, "nu0")
        Jq, F, visc, gq = _layered_forces(L, P, (qx, qy, al), self.u, c, s, k, inv_lb, nu0)
        qd = (dqx, dqy, dal)
        ld = [L.let(Jq[j][0] * dqx + Jq[j][1] * dqy + Jq[j][2] * dal, f"ld{j + 1}") for j in range(2)]
        Dv = [L.let(P[dn] * qd[i] + sum(visc[j] * Jq[j][i] * ld[j] for j in range(2)), f"Dqd{i}")
              for i, dn in enumerate(("d_x", "d_y", "d_alpha"))]  # fmt: skip
        inv_m, inv_j = L.let(1 / P["m_H"], "inv_m"), L.let(1 / P["J_H"], "inv_J")
        self.f = sp.Matrix([dqx, dqy, dal, L.let((-gq[0] - Dv[0] + wx) * inv_m, "qdd_x"),
                            L.let((-gq[1] - Dv[1] + wy) * inv_m, "qdd_y"), L.let((-gq[2] - Dv[2] + wa) * inv_j, "qdd_a")])  # fmt: skip


class _Emitter:
    def __init__(self) -> None:
        self.printer = PythonCodePrinter({"fully_qualified_modules": True, "standard": "python3"})
        self.chunks: list[str] = []

    def _head(self, name: str, doc: str, args: list[tuple[str, list[sp.Symbol]]], outputs: list[tuple[str, sp.Matrix]],
              used: set[sp.Symbol]) -> list[str]:  # fmt: skip
        """The signature, the docstring, and the reads of the arguments and parameters the body uses."""
        sig = [a for a, _ in args] + ["p"] + [o for o, _ in outputs]
        lines = [f"def {name}({', '.join(sig)}):", f'    """{doc}"""']
        for arg, syms in args:
            lines += [f"    {x.name} = {arg}[{i}]" for i, x in enumerate(syms) if x in used]
        lines += [f"    {pn} = p[{i}]" for i, pn in enumerate(PARAM_NAMES) if sp.Symbol(pn, real=True) in used]
        return lines

    def _stores(self, outputs: list[tuple[str, sp.Matrix]], exprs: list[sp.Expr]) -> list[str]:
        """``out[i, j] = ...`` for each output matrix, its entries in ``exprs`` in row-major order."""
        lines, k = [], 0
        for oname, mat in outputs:
            rows, cols = mat.shape
            for i in range(rows):
                for j in range(cols):
                    idx = f"{i}" if cols == 1 else f"{i}, {j}"
                    lines.append(f"    {oname}[{idx}] = {self.printer.doprint(exprs[k])}")
                    k += 1
        return lines

    def function(
        self,
        name: str,
        doc: str,
        args: list[tuple[str, list[sp.Symbol]]],
        outputs: list[tuple[str, sp.Matrix]],
        scalar: sp.Expr | None = None,
    ) -> None:
        exprs: list[sp.Expr] = []
        for _name, mat in outputs:
            exprs.extend(list(mat))
        if scalar is not None:
            exprs.append(scalar)
        repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"), order="none")
        used = set().union(*(e.free_symbols for e in reduced)) | set().union(*(e.free_symbols for _, e in repl))
        lines = self._head(name, doc, args, outputs, used)
        lines += [f"    {sym} = {self.printer.doprint(e)}" for sym, e in repl]
        lines += self._stores(outputs, reduced)
        if scalar is not None:
            lines.append(f"    return {self.printer.doprint(reduced[-1])}")
        self.chunks.append("\n".join(lines) + "\n")

    def layered(self, name: str, doc: str, L: _Layers, args: list[tuple[str, list[sp.Symbol]]],
                outputs: list[tuple[str, sp.Matrix]]) -> None:  # fmt: skip
        """A function of :class:`_Layers`: the definitions the outputs need, in order, then the outputs."""
        exprs = [e for _, mat in outputs for e in mat]
        need: set[sp.Symbol] = set()
        stack = [x for e in exprs for x in sp.sympify(e).free_symbols]
        while stack:
            x = stack.pop()
            if x in L.expr and x not in need:
                need.add(x)
                stack.extend(L.expr[x].free_symbols)
        used = set().union(*(sp.sympify(e).free_symbols for e in exprs), *(L.expr[x].free_symbols for x in need))
        lines = self._head(name, doc, args, outputs, used)
        lines += [f"    {x} = {self.printer.doprint(e)}" for x, e in L.defs if x in need]
        lines += self._stores(outputs, exprs)
        self.chunks.append("\n".join(lines) + "\n")


def rk4_covariance_function(
    n: int = 4, forcing: int = 0, passive: int = 0, layout: tuple[int, ...] | None = None, name: str | None = None
) -> str:
    """Source of ``second_order_rk4_covariance(A, P, Sf, h)``: P <- Phi P Phi^T + Q_d in place.

    The same transition as ``ekf._rk4_covariance`` (RK4 on the variational equation of (5.6a),
    Q_d by Simpson's rule; see there), for x = [r, r_dot] whose A = df/dx is [[0, I], [A_lo]]:
    only A's lower n/2 rows are read. Phi P Phi^T + h/6 (S_f + 4 Phi(h/2) S_f Phi(h/2)^T
    + Phi S_f Phi^T) is regrouped as Phi (P + h/6 S_f) Phi^T + 2h/3 Phi(h/2) S_f Phi(h/2)^T
    + h/6 S_f, and printed as straight-line scalar code (S_f diagonal, P symmetric).

    ``forcing``, ``passive``: random-walk states appended to x (the augmented EKF2), constant over the
    step, so their rows of A are zero: ``forcing`` of them enter r_ddot (A_lo has n + forcing columns:
    the external force d of (4.26)), ``passive`` ones do not (the length biases b of (5.9)). Then the
    function is ``augmented_rk4_covariance``.

    ``layout``: where the states lie in the caller's A, P and S_f (default: 0, 1, ..); the rest of P is
    neither read nor written. ``moment_rk4_covariance`` is the augmented EKF2 with the moment state alone,
    [r, r_dot, d_alpha] at (0, 1, 2, 3, 5) of the eight-state buffers.
    """
    m = n // 2
    h = sp.Symbol("h", real=True)
    n_all = n + forcing + passive
    at = tuple(range(n_all)) if layout is None else layout
    if len(at) != n_all:
        raise ValueError(f"layout {at} does not place {n_all} states")
    A = sp.zeros(n_all, n_all)
    lower = []
    for i in range(m):
        A[i, m + i] = 1
    for i in range(m, n):
        for j in range(n + forcing):
            A[i, j] = sp.Symbol(f"a{i}{j}", real=True)
            lower.append((A[i, j], f"A[{at[i]}, {at[j]}]"))
    n = n_all
    P = sp.zeros(n, n)
    upper = [(i, j) for i in range(n) for j in range(i, n)]
    for i, j in upper:
        P[i, j] = P[j, i] = sp.Symbol(f"p{i}{j}", real=True)
    sf = sp.diag(*[sp.Symbol(f"s{i}", real=True) for i in range(n)])
    B = h * A
    B2 = B * B
    B3 = B * B2
    B4 = B * B3
    eye = sp.eye(n)
    phi = eye + B + B2 / 2 + B3 / 6 + B4 / 24
    phi_half = eye + B / 2 + B2 / 8 + B3 / 48 + B4 / 384
    new = phi * (P + h / 6 * sf) * phi.T + 2 * h / 3 * phi_half * sf * phi_half.T + h / 6 * sf
    repl, reduced = sp.cse([new[i, j] for i, j in upper], symbols=sp.numbered_symbols("c"), order="none")
    printer = PythonCodePrinter({"standard": "python3"})
    if forcing or passive:
        name = name or "augmented_rk4_covariance"
        doc = (f"P <- Phi P Phi^T + Q_d, the RK4 covariance transition of (5.6b) for {n} states: [r, r_dot] "
               f"with A = [[0, I, 0], [A_lo]] and {forcing + passive} random walks (A's rows zero), the first "
               f"{forcing} of them in A_lo; in place.")  # fmt: skip
        if layout is not None:
            doc = doc[:-1] + f", at {tuple(at)} of A, P and S_f (the rest of P untouched)."
    else:
        name = name or "second_order_rk4_covariance"
        doc = (f"P <- Phi P Phi^T + Q_d, the RK4 covariance transition of (5.6b) for {n} states with "
               "A = [[0, I], [A_lo]]; in place.")  # fmt: skip
    lines = [f"def {name}(A, P, Sf, h):", f'    """{doc}"""']
    lines += [f"    {sym} = {ref}" for sym, ref in lower]
    lines += [f"    p{i}{j} = P[{at[i]}, {at[j]}]" for i, j in upper]
    lines += [f"    s{i} = Sf[{at[i]}]" for i in range(n)]
    lines += [f"    {sym} = {printer.doprint(e)}" for sym, e in repl]
    for (i, j), e in zip(upper, reduced, strict=True):
        lines.append(f"    P[{at[i]}, {at[j]}] = {printer.doprint(e)}")
        if i != j:
            lines.append(f"    P[{at[j]}, {at[i]}] = P[{at[i]}, {at[j]}]")
    return "\n".join(lines) + "\n"


def generate() -> str:
    """Derive all kernels and return the module source."""
    m = _Model()
    em = _Emitter()
    qa = [("q", [m.qx, m.qy, m.al])]
    ua = [("u", [m.u1, m.u2])]
    wa = [("w", list(m.w))]
    xa = [("x", [m.qx, m.qy, m.al, m.dqx, m.dqy, m.dal])]
    ra = [("r", [m.rx, m.ra])]
    em.function("full_lengths", "DEA lengths l_DE(q), eq. (4.7).", qa, [("out", m.lengths)])
    em.function("full_length_jacobian", "J(q) = dl_DE/dq, eq. (4.16); out (2, 3).", qa, [("out", m.J)])
    em.function("full_potential", "Total potential V(q, u), eq. (4.11).", qa + ua, [], scalar=m.V)
    em.function("full_gradient", "dV/dq, eqs. (4.17)/(4.27).", qa + ua, [("out", m.grad)])
    em.function("full_hessian", "H_V = d^2V/dq^2, eq. (4.31); out (3, 3).", qa + ua, [("out", sp.hessian(m.V, m.q))])
    em.function("full_rhs", "f_x(x, u) + external force w, eq. (4.19); out (6,).", xa + ua + wa, [("out", m.f_full)])
    em.function(
        "full_rhs_jacobian",
        "f_x and A = df_x/dx, eqs. (4.19), (5.7); f (6,), A (6, 6).",
        xa + ua + wa,
        [("f_out", m.f_full), ("jac_out", m.f_full.jacobian(m.x_full))],
    )
    em.function("reduced_q", "q(r) with q_y from eq. (4.21); out (3,).", ra, [("out", m.q_r)])
    em.function("reduced_lengths", "zeta = l_DE(q(r)), eq. (4.26); out (2,).", ra, [("out", m.lengths_r)])
    em.function("reduced_length_jacobian", "d l_DE(q(r)) / dr; out (2, 2).", ra, [("out", m.lengths_r.jacobian(m.r))])
    em.function("reduced_potential", "V(q(r), u), eq. (4.28).", ra + ua, [], scalar=m.V_r)
    em.function("reduced_gradient", "dV(q(r))/dr = J_qr^T dV/dq, eq. (4.28); out (2,).", ra + ua, [("out", m.grad_r)])
    em.function("reduced_hessian", "d^2 V(q(r)) / dr^2; out (2, 2).", ra + ua, [("out", sp.hessian(m.V_r, m.r))])
    lay = _ReducedLayers()  # f and A of (4.26) through the model's intermediates (sec. 19)
    lxa = [("xi", list(lay.x))] + [("u", list(lay.u))] + [("w", list(lay.w))]
    A_red = lay.L.jacobian(lay.f, lay.x)
    em.layered("reduced_rhs", "f_xi(xi, u) + external force w, eq. (4.26); out (4,).", lay.L, lxa, [("out", lay.f)])
    em.layered(
        "reduced_rhs_jacobian",
        "f_xi and A = df_xi/dxi, eqs. (4.26), (5.7); f (4,), A (4, 4).",
        lay.L,
        lxa,
        [("f_out", lay.f), ("jac_out", A_red)],
    )
    em.layered(
        "reduced_rhs_jacobian_forcing",
        "f_xi, A = df_xi/dxi and B = df_xi/d[w_x, w_alpha] in one pass, eqs. (4.26), (5.7): the augmented "
        "EKF2's forces on q_x and alpha (f is affine in w); f (4,), A (4, 4), B (4, 2).",
        lay.L,
        lxa,
        [("f_out", lay.f), ("jac_out", A_red), ("b_out", lay.L.jacobian(lay.f, [lay.w[0], lay.w[2]]))],
    )
    full = _FullLayers()  # EKF3's f and A of (4.19) through the intermediates; the plant keeps full_rhs (IEEE)
    fxa = [("x", list(full.x))] + [("u", list(full.u))] + [("w", list(full.w))]
    em.layered("full_rhs_layered", "f_x(x, u) + external force w, eq. (4.19), for EKF3; out (6,).", full.L, fxa,
               [("out", full.f)])  # fmt: skip
    em.layered(
        "full_rhs_jacobian_layered",
        "f_x and A = df_x/dx, eqs. (4.19), (5.7), for EKF3; f (6,), A (6, 6).",
        full.L,
        fxa,
        [("f_out", full.f), ("jac_out", full.L.jacobian(full.f, full.x))],
    )
    em.function(
        "reduced_lengths_jacobian",
        "zeta = l_DE(q(r)) of (4.26) and C = d zeta/dr of (5.9) in one pass; out (2,), jac_out (2, 2).",
        ra,
        [("out", m.lengths_r), ("jac_out", m.lengths_r.jacobian(m.r))],
    )
    em.function(
        "full_lengths_jacobian",
        "l_DE(q) of (4.7) and C_q = J(q) of (4.16), EKF3's (5.9), in one pass; reads q[:3] (a state x will do), "
        "writes out (2,) and jac_out[:, :3].",
        qa,
        [("out", m.lengths), ("jac_out", m.J)],
    )
    em.chunks.append(rk4_covariance_function(4))
    em.chunks.append(rk4_covariance_function(4, forcing=2, passive=2))  # EKF2 + [d_x, d_alpha, b_1, b_2]
    em.chunks.append(rk4_covariance_function(4, forcing=1, layout=(0, 1, 2, 3, 5), name="moment_rk4_covariance"))
    body = "\n\n".join(em.chunks)
    digest = hashlib.sha256(body.encode()).hexdigest()[:16]
    header = (
        '"""T-Platform model kernels, GENERATED by tplat_sensing.models.codegen: do not edit.\n\n'
        "Regenerate with ``python -m tplat_sensing.models.codegen``. Plain scalar Python;\n"
        "tplat_sensing.models.kernels compiles these functions with numba.\n"
        f'Body digest: {digest}\n"""\n\n'
        "# ruff: noqa\n"
        "import math\n\n\n"
    )
    return header + body


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the committed file is out of date")
    ap.add_argument("-o", "--output", type=Path, default=GENERATED)
    args = ap.parse_args(argv)
    src = generate()
    if args.check:
        same = args.output.is_file() and args.output.read_text() == src
        print("up to date" if same else f"{args.output} is out of date")
        return 0 if same else 1
    args.output.write_text(src)
    print(f"wrote {args.output} ({len(src.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

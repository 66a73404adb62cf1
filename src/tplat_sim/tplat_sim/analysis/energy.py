"""Energy balance of the realistic rig's mechanics, hysteresis included.

Over a run of the realistic mechanics (:func:`tplat_sim.plant.advance_hysteretic`), the work
that the electrostatic forces do on the platform must equal what is stored plus what is
dissipated:

    W_el = int sum_j Gamma_ej u_j l_dot_j dt                      (the electric part of (4.13))
    dE   = Delta (T + V_Yeoh + V_beam + m_H g q_y + Psi_branches)  ((4.10)-(4.13); (3.69) per branch)
    D    = int (q_dot^T D(q) q_dot + D_branches) dt               ((4.15); (3.71) per branch)

with each branch's free energy per unit reference volume psi = k (lam - xi (1 + ln(lam / xi)))
and dissipation rate (k^2 / eta) (lam - xi) ln(lam / xi) (times |lam_dot| for a Lion branch),
both times the roll's volume A L_1. The rig treats the branch force explicitly over each
100 us step, so the balance closes only up to that discretisation: :func:`energy_balance`
reports the residual W_el - dE - D relative to W_el.

This checks the per-sample reference mechanics (one SDIRK3 step per 100 us sample, the branch
force at the step's start; on the elastica backbone, ``advance_sampled`` per sample, the branch force
at the step's middle and V_beam the strip's strain energy). ``tplat sim`` runs the same equations on the 0.5 ms grid of
:func:`tplat_sim.plant.advance_sampled` (design notes sec. 18); the balance of that grid is
not checked here, only its convergence to this reference (tests/test_sim_batch.py).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tplat_sensing.models import tplatform as tp
from tplat_sensing.models.kernels import kernels
from tplat_sensing.models.rdea import branch_states
from tplat_sensing.models.stiff import STATE_SCALE
from tplat_sensing.params import TPlatformParams
from tplat_sim.plant import advance_hysteretic, advance_sampled, hysteresis_parameters


def energy_balance(params: TPlatformParams, dv: np.ndarray, h: float = 1e-4, *, hysteresis_scale: float = 1.0,
                   q0: np.ndarray | None = None, backbone: str = "bcm") -> dict[str, Any]:  # fmt: skip
    """Run the realistic mechanics under the Delta v program ``dv`` (one value per step) and close the balance.

    ``backbone="elastica"``: ``params`` is an elastica robot (tplat_sim.elastica_plant.elastica_robot); the
    mechanics are :func:`tplat_sim.plant.advance_sampled` per sample with the strip (branch force at each
    step's middle), and V_beam is the strip's strain energy (its start and end shapes).
    """
    from tplat_sensing.models.equilibria import full_critical_points
    from tplat_sim.elastica_plant import ElasticaStrip

    p = params.to_vector()
    strip = ElasticaStrip(params) if backbone == "elastica" else None
    state: np.ndarray | None = None
    if q0 is None and strip is not None:
        well = strip.wells(np.zeros(2))[-1]
        q0, state = np.asarray(well.q), well.state.copy()
    elif q0 is None:
        q0 = np.asarray(max((e for e in full_critical_points(params, 0.0) if e.stable), key=lambda e: e.q[2]).q)
    if strip is not None and state is None:
        state = strip.initial_state(np.asarray(q0, float))
    n = len(dv)
    u = np.ascontiguousarray(np.column_stack([np.maximum(dv, 0.0) ** 2, np.maximum(-dv, 0.0) ** 2]))
    hyst, _info = hysteresis_parameters(params, hysteresis_scale)
    x = np.array([*q0, 0.0, 0.0, 0.0])
    x_start = x.copy()
    l0 = np.empty(2)
    kernels.full_lengths(x[:3], p, l0)
    L1 = np.array(params.L_1, float)
    xi = np.column_stack([l0 / L1, l0 / L1])
    states, lens, rates, forces = np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    if strip is not None:
        assert state is not None
        state0 = state.copy()
        minv = 1.0 / np.array([params.m_H, params.m_H, params.J_H])
        smp = np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
        if advance_sampled(x, u, np.zeros((n, 3)), strip.p_mech, h, 1, STATE_SCALE, hyst, xi, L1, *smp, strip.const,
                           state, minv) < 0:  # fmt: skip
            raise RuntimeError("mechanics integration failed")
        # advance_sampled writes the state at each sample's start: shift to the states after each step
        states[:-1], lens[:-1], rates[:-1] = smp[0][1:], smp[1][1:], smp[2][1:]
        states[-1] = x
        kernels.full_lengths(x[:3], p, lens[-1])
        J = np.empty((2, 3))
        kernels.full_length_jacobian(x[:3], p, J)
        rates[-1] = J @ x[3:]
    elif advance_hysteretic(x, u, np.zeros((n, 3)), p, h, STATE_SCALE, states, lens, rates, hyst, xi, L1, forces) < 0:
        raise RuntimeError("mechanics integration failed")
    X = np.vstack([x_start, states])  # states at t_0 .. t_n
    L = np.vstack([l0, lens])
    t = np.arange(n + 1) * h
    lam = L / L1
    # branch states along the run, exactly as the rig advanced them
    a_p, a_v = hyst[:, 1], hyst[:, 3]
    xi_p, xi_v = np.empty((n + 1, 2)), np.empty((n + 1, 2))
    for j in range(2):
        xp, xv = np.empty((n + 1, 1)), np.empty((n + 1, 1))
        branch_states(t, lam[:, j], a_p[j : j + 1], a_v[j : j + 1], lam[:1, j], lam[:1, j], xp, xv)
        xi_p[:, j], xi_v[:, j] = xp[:, 0], xv[:, 0]
    vol = np.array([params.dea_area(j) * L1[j] for j in range(2)])  # A L_1
    k_p = hyst[:, 0] / np.array([params.dea_area(j) for j in range(2)])  # branch stiffnesses [Pa]
    k_v = hyst[:, 2] / np.array([params.dea_area(j) for j in range(2)])

    def psi(k: np.ndarray, xi_: np.ndarray) -> np.ndarray:
        return k * (lam - xi_ * (1.0 + np.log(lam / xi_)))

    branch_energy = np.sum(vol * (psi(k_p, xi_p) + psi(k_v, xi_v)), axis=1)
    # stored mechanical energy: kinetic + Yeoh + beam + gravity (the u-free part of (4.11))
    m = np.array([params.m_H, params.m_H, params.J_H])
    if strip is None:
        stored = [0.5 * float(m @ X[k, 3:] ** 2) + tp.potential(X[k, :3], np.zeros(2), params) for k in (0, n)]
    else:  # the strip's strain energy in place of (4.12)
        stored = [0.5 * float(m @ X[k, 3:] ** 2) + params.m_H * params.g * float(X[k, 1])
                  + tp.dea_potential(X[k, :3], np.zeros(2), params) + strip.energy(X[k, :3], st)
                  for k, st in ((0, state0), (n, state))]  # fmt: skip
    # powers at the step starts, held over the step as the rig holds them (rectangle rule)
    ldot = np.vstack([np.zeros((1, 2)), rates])  # l_dot at t_0 is 0 (rest)
    gamma = np.array([params.gamma_e(0), params.gamma_e(1)])
    p_el = np.sum(gamma * u * ldot[:-1], axis=1)
    p_el_end = np.sum(gamma * u * ldot[1:], axis=1)
    w_el = float(np.sum(0.5 * (p_el + p_el_end)) * h)  # trapezoid over each step
    # q_dot^T D q_dot of (4.15): diag(d_x, d_y, d_alpha) plus the DEAs' eta_j A_j / l_j l_dot_j^2 (J q_dot = l_dot)
    visc = np.array([params.eta_h[j] * params.dea_area(j) for j in range(2)])
    damp = (params.d_x * X[:, 3] ** 2 + params.d_y * X[:, 4] ** 2 + params.d_alpha * X[:, 5] ** 2
            + np.sum(visc * ldot**2 / L, axis=1))  # fmt: skip
    lam_dot = np.gradient(lam, t, axis=0)
    log_p, log_v = np.log(lam / xi_p), np.log(lam / xi_v)
    d_branch = np.sum(vol * (np.abs(lam_dot) * k_p * a_p * (lam - xi_p) * log_p + k_v * a_v * (lam - xi_v) * log_v),
                      axis=1)  # (3.71): k^2 / eta = k a  # fmt: skip
    p_diss = damp + d_branch
    diss = float(np.sum(0.5 * (p_diss[:-1] + p_diss[1:])) * h)
    d_stored = float(stored[1] + branch_energy[-1] - stored[0] - branch_energy[0])
    residual = w_el - d_stored - diss
    throughput = max(abs(w_el), abs(d_stored) + abs(diss), 1e-300)
    return {"steps": n, "electrical_work_j": w_el, "stored_change_j": d_stored, "dissipated_j": diss,
            "dissipated_by_hysteresis_j": float(np.sum(0.5 * (d_branch[:-1] + d_branch[1:])) * h),
            "dissipated_by_damping_j": float(np.sum(0.5 * (damp[:-1] + damp[1:])) * h),
            "residual_j": residual, "residual_rel": residual / throughput,
            "alpha_range_deg": [math.degrees(float(X[:, 2].min())), math.degrees(float(X[:, 2].max()))]}  # fmt: skip

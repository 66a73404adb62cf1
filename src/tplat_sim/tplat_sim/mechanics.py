"""Integration of the T-Platform dynamics: full (4.19) and reduced (4.26) models.

The full model is stiff (the beam's axial mode is about 10^4 times faster than
the bending motion, eq. (5.11)), so the default integrator is Radau IIA (order
5, L-stable) with the exact Jacobian from the compiled kernels. The voltage
program is a function of time returning the two DEA voltages [V]; the optional
external force w(t) = [F_x, F_y, M_z] acts on the top plate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from tplat_sensing.models.kernels import kernels
from tplat_sensing.params import TPlatformParams

__all__ = ["Trajectory", "simulate", "voltage_step", "undamped_energy_history", "FULL_ATOL", "REDUCED_ATOL"]

F64 = NDArray[np.float64]
VoltageProgram = Callable[[float], tuple[float, float]]
ForceProgram = Callable[[float], tuple[float, float, float]]

#: Absolute tolerances per state component: [q_x, q_y, alpha, dq_x, dq_y, dalpha] (SI).
FULL_ATOL = np.array([1e-9, 1e-11, 1e-8, 1e-7, 1e-9, 1e-6])
#: Absolute tolerances of the reduced state [q_x, alpha, dq_x, dalpha] (SI).
REDUCED_ATOL = np.array([1e-9, 1e-8, 1e-7, 1e-6])


@dataclass
class Trajectory:
    """A simulated trajectory; ``x`` has one row per time in ``t``."""

    model: str
    t: F64
    x: F64
    voltages: F64  # (n, 2) DEA voltages [V]
    nfev: int
    njev: int
    success: bool
    message: str

    @property
    def q(self) -> F64:
        """Configuration [q_x, q_y, alpha] per sample (q_y from (4.21) for the reduced model)."""
        if self.model == "full":
            return self.x[:, :3]
        raise AttributeError("use Trajectory.q_full(params) for the reduced model")


def voltage_step(t_step: float, v_before: tuple[float, float], v_after: tuple[float, float]) -> VoltageProgram:
    """A voltage program stepping from ``v_before`` to ``v_after`` at ``t_step``."""

    def program(t: float) -> tuple[float, float]:
        return v_after if t >= t_step else v_before

    return program


def simulate(
    params: TPlatformParams,
    x0: F64,
    t_eval: F64,
    voltage: VoltageProgram,
    *,
    model: str = "full",
    force: ForceProgram | None = None,
    method: str = "Radau",
    rtol: float = 1e-8,
    atol: F64 | None = None,
    max_step: float = np.inf,
    breakpoints: F64 | None = None,
) -> Trajectory:
    """Integrate the full (4.19) or reduced (4.26) model over ``t_eval``.

    Discontinuities of the voltage program (``breakpoints``) are honoured by
    integrating piecewise between them, so the error control never steps across a jump.
    """
    p = params.to_vector()
    n = 6 if model == "full" else 4
    rhs_k = kernels.full_rhs if model == "full" else kernels.reduced_rhs
    jac_k = kernels.full_rhs_jacobian if model == "full" else kernels.reduced_rhs_jacobian
    atol_v = (FULL_ATOL if model == "full" else REDUCED_ATOL) if atol is None else atol
    u = np.zeros(2)
    w = np.zeros(3)
    f_buf, a_buf = np.empty(n), np.empty((n, n))

    def set_inputs(t: float) -> None:
        v1, v2 = voltage(t)
        u[0], u[1] = v1 * v1, v2 * v2
        if force is not None:
            w[:] = force(t)

    def fun(t: float, x: F64) -> F64:
        set_inputs(t)
        out = np.empty(n)
        rhs_k(x, u, w, p, out)
        return out

    def jac(t: float, x: F64) -> F64:
        set_inputs(t)
        jac_k(x, u, w, p, f_buf, a_buf)
        return a_buf.copy()

    t_eval = np.asarray(t_eval, float)
    edges = [
        t_eval[0],
        *sorted(b for b in (breakpoints if breakpoints is not None else []) if t_eval[0] < b < t_eval[-1]),
        t_eval[-1],
    ]
    xs, ts = [], []
    x = np.asarray(x0, float)
    nfev = njev = 0
    success, message = True, "ok"
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = t_eval[(t_eval >= a) & ((t_eval < b) | (b == edges[-1]) & (t_eval <= b))]
        kwargs = {"jac": jac} if method in ("Radau", "BDF", "LSODA") else {}
        t_ext = np.unique(np.append(sel, b))  # always end exactly at b to continue from there
        sol = solve_ivp(fun, (a, b), x, method=method, t_eval=t_ext, rtol=rtol, atol=atol_v, max_step=max_step,
                        **kwargs)  # fmt: skip
        nfev += sol.nfev
        njev += getattr(sol, "njev", 0)
        if not sol.success:
            success, message = False, sol.message
            break
        keep = np.isin(sol.t, sel)
        ts.append(sol.t[keep])
        xs.append(sol.y.T[keep])
        x = sol.y[:, -1]
    t_all = np.concatenate(ts) if ts else np.empty(0)
    x_all = np.concatenate(xs) if xs else np.empty((0, n))
    volts = np.array([voltage(float(t)) for t in t_all]) if len(t_all) else np.empty((0, 2))
    return Trajectory(model, t_all, x_all, volts, nfev, njev, success, message)


_full_rhs = kernels.full_rhs
_full_potential = kernels.full_potential


def _verlet_energy_py(x0: F64, u: F64, p: F64, dt: float, n_steps: int, every: int) -> F64:
    """Velocity-Verlet (symplectic) run of x_dot = f_x(x, u); total energy every ``every`` steps."""
    m = np.array([p[36], p[36], p[37]])  # m_H, m_H, J_H (PARAM_NAMES order)
    x = x0.copy()
    f = np.empty(6)
    w = np.zeros(3)
    out = np.empty(n_steps // every + 1)
    _full_rhs(x, u, w, p, f)
    acc = f[3:].copy()
    k = 0
    for i in range(n_steps + 1):
        if i % every == 0:
            ke = 0.5 * (m[0] * x[3] ** 2 + m[1] * x[4] ** 2 + m[2] * x[5] ** 2)
            out[k] = ke + _full_potential(x[:3], u, p)
            k += 1
        if i == n_steps:
            break
        for j in range(3):
            x[3 + j] += 0.5 * dt * acc[j]
            x[j] += dt * x[3 + j]
        _full_rhs(x, u, w, p, f)  # undamped: the acceleration does not depend on the velocity
        for j in range(3):
            acc[j] = f[3 + j]
            x[3 + j] += 0.5 * dt * acc[j]
    return out


if kernels.jitted:
    from tplat_sensing.jit import njit

    _verlet_energy = njit(cache=True, error_model="numpy")(_verlet_energy_py)
else:
    _verlet_energy = _verlet_energy_py


def undamped_energy_history(
    params: TPlatformParams, x0: F64, u: F64, dt: float, duration: float, every: int = 1000
) -> F64:
    """Total energy (4.10)-(4.11) along a velocity-Verlet run of the full model (4.19) without damping.

    All dissipation (d_x, d_y, d_alpha, eta_j of (4.15)) is set to zero, so the exact
    flow conserves energy and the drift measures the integration error (O(dt^2)).
    """
    undamped = params.replace(d_x=0.0, d_y=0.0, d_alpha=0.0, eta_h=(0.0, 0.0))
    n = int(round(duration / dt))
    return _verlet_energy(np.asarray(x0, float), np.asarray(u, float), undamped.to_vector(), dt, n, every)

"""Rolled DEA (RDEA) models of thesis chapter 3: SU, 1R and 3R, coenergy, Maxwell-Lion.

Notation follows the thesis: lambda_1 = l_1 / L_1 axial stretch, lambda_2 the
circumferential stretch, E the field in the active region b, Yeoh coefficients
C_i0 (Pa). Stresses are the average axial force densities sigma_1 of (3.32).

* SU (strongly uniaxial), eqs. (3.52)-(3.57): closed form, used by the T-Platform.
* 1R (one ring), eq. (3.49): one nonlinear equation in lambda_2 per point.
* 3R (three rings), eq. (3.43): five nonlinear equations per point.
* Free energy (3.59) and coenergy (3.62) of an SU roll as functions of (l_1, q)
  and (l_1, v); the force is their length gradient (3.60).
* Maxwell-Lion hysteresis (3.68)-(3.72) with its internal states xi_p, xi_v.

Readings of printed inconsistencies (see docs/design-notes.md):
(3.43) is written without the factor lambda_1 on the sigma_1 line and without
lambda_2b on the Maxwell stress of the lambda_2b line; deriving it from (3.36)
and (3.42), as the 1R model (3.49) is, gives both factors, and they are used.
(3.41) names R_e where R_o is meant. (3.59) lacks a factor L_1 in the Yeoh
term (the bracket is a length, so Psi would be in N, not J); it is restored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tplat_sensing.jit import njit

__all__ = [
    "EPS_0",
    "RDEAGeometry",
    "MaxwellLion",
    "branch_states",
    "yeoh_density",
    "su_invariant",
    "su_stress",
    "su_capacitance",
    "su_free_energy",
    "su_coenergy",
    "su_force",
    "one_ring_solve",
    "three_ring_solve",
    "COMPARISON_GEOMETRIES",
]

EPS_0 = 8.854e-12  # [F/m] vacuum permittivity used in chapter 3 (Table 3.1)

Yeoh = tuple[float, float, float]


# --------------------------------------------------------------------------- Yeoh energy
def yeoh_density(lam1: ArrayLike, lam2: ArrayLike, yeoh: Yeoh) -> NDArray[np.float64]:
    """Yeoh strain energy density psi_m(lambda_1, lambda_2) of an incompressible ring, eq. (3.38) [Pa]."""
    l1, l2 = np.asarray(lam1, float), np.asarray(lam2, float)
    inv = l1**2 + l2**2 + 1.0 / (l1**2 * l2**2) - 3.0
    return yeoh[0] * inv + yeoh[1] * inv**2 + yeoh[2] * inv**3


def _yeoh_dinv(inv: NDArray[np.float64] | float, yeoh: Yeoh) -> NDArray[np.float64] | float:
    """d psi_m / d I_1 = sum_i i C_i0 I^(i-1) [Pa]."""
    return yeoh[0] + 2.0 * yeoh[1] * inv + 3.0 * yeoh[2] * inv**2


def _dpsi_dl1(l1: float, l2: float, yeoh: Yeoh) -> float:
    inv = l1**2 + l2**2 + 1.0 / (l1**2 * l2**2) - 3.0
    return float(_yeoh_dinv(inv, yeoh) * (2.0 * l1 - 2.0 / (l1**3 * l2**2)))


def _dpsi_dl2(l1: float, l2: float, yeoh: Yeoh) -> float:
    inv = l1**2 + l2**2 + 1.0 / (l1**2 * l2**2) - 3.0
    return float(_yeoh_dinv(inv, yeoh) * (2.0 * l2 - 2.0 / (l1**2 * l2**3)))


def su_invariant(lam1: ArrayLike) -> NDArray[np.float64]:
    """First invariant minus 3 under the SU constraint lambda_2 = lambda_1^(-1/2), (3.52): lambda^2 + 2/lambda - 3."""
    lam = np.asarray(lam1, float)
    return lam**2 + 2.0 / lam - 3.0


# --------------------------------------------------------------------------- SU model
def su_stress(
    lam1: ArrayLike,
    voltage: ArrayLike,
    yeoh: Yeoh,
    *,
    L_3: float,
    alpha_e: float,
    eta_b: float,
    eps_r: float,
    eps_0: float = EPS_0,
) -> NDArray[np.float64]:
    """SU axial stress sigma_1(lambda_1, v), eq. (3.55) in the explicit form of (3.72) [Pa].

    sigma_1 = 2 (lambda^2 - 1/lambda) sum_i i C_i0 I^(i-1) - 1/2 alpha_e eta_b eps E^2,
    with E = sqrt(lambda) v / L_3 (3.73) because l_3 = L_3 / sqrt(lambda) under (3.52).
    """
    lam = np.asarray(lam1, float)
    v = np.asarray(voltage, float)
    sigma_m = 2.0 * (lam**2 - 1.0 / lam) * _yeoh_dinv(su_invariant(lam), yeoh)
    field_e = np.sqrt(lam) * v / L_3
    return sigma_m - 0.5 * alpha_e * eta_b * eps_0 * eps_r * field_e**2


def su_capacitance(l_1: ArrayLike, C_0: float, L_1: float) -> NDArray[np.float64]:
    """SU capacitance C(l_1) = C_0 l_1 / L_1, eq. (3.57) / (3.61) [F]."""
    return C_0 * np.asarray(l_1, float) / L_1


def _c0(area: float, L_1: float, L_3: float, alpha_e: float, eta_b: float, eps_r: float, eps_0: float) -> float:
    # eq. (3.57): eps0 eps_r alpha_e1 L_1 pi (R_oe^2 - R_ie^2) / L_3^2 with (R_oe^2-R_ie^2) = eta_b (R_o^2-R_i^2)
    return eps_0 * eps_r * alpha_e * eta_b * area * L_1 / L_3**2


def su_free_energy(
    l_1: ArrayLike,
    charge: ArrayLike,
    yeoh: Yeoh,
    *,
    area: float,
    L_1: float,
    L_3: float,
    alpha_e: float,
    eta_b: float,
    eps_r: float,
    eps_0: float = EPS_0,
) -> NDArray[np.float64]:
    """Helmholtz free energy Psi(l_1, q) of an SU roll, eq. (3.59) with the factor L_1 restored [J].

    Psi = A L_1 sum_i C_i0 (l^2/L_1^2 + 2 L_1/l - 3)^i + q^2 / (2 C(l)),
    where A = pi (R_o^2 - R_i^2) and C(l) from (3.61).
    """
    l = np.asarray(l_1, float)
    q = np.asarray(charge, float)
    inv = su_invariant(l / L_1)
    mech = area * L_1 * (yeoh[0] * inv + yeoh[1] * inv**2 + yeoh[2] * inv**3)
    cap = _c0(area, L_1, L_3, alpha_e, eta_b, eps_r, eps_0) * l / L_1
    return mech + q**2 / (2.0 * cap)


def su_coenergy(
    l_1: ArrayLike,
    voltage: ArrayLike,
    yeoh: Yeoh,
    *,
    area: float,
    L_1: float,
    L_3: float,
    alpha_e: float,
    eta_b: float,
    eps_r: float,
    eps_0: float = EPS_0,
) -> NDArray[np.float64]:
    """Coenergy Psi_C(l_1, v) = Psi - q v at q = C(l) v, eq. (3.62) (Legendre transform) [J].

    Psi_C = A L_1 sum_i C_i0 I^i - C(l) v^2 / 2.
    """
    l = np.asarray(l_1, float)
    v = np.asarray(voltage, float)
    inv = su_invariant(l / L_1)
    mech = area * L_1 * (yeoh[0] * inv + yeoh[1] * inv**2 + yeoh[2] * inv**3)
    cap = _c0(area, L_1, L_3, alpha_e, eta_b, eps_r, eps_0) * l / L_1
    return mech - 0.5 * cap * v**2


def su_force(
    l_1: ArrayLike,
    voltage: ArrayLike,
    yeoh: Yeoh,
    *,
    area: float,
    L_1: float,
    L_3: float,
    alpha_e: float,
    eta_b: float,
    eps_r: float,
    eps_0: float = EPS_0,
) -> NDArray[np.float64]:
    """Axial force F_DE = d Psi_C / d l_1 at fixed v, eq. (3.60) [N].

    F = A sum_i i C_i0 I^(i-1) (2 lambda - 2/lambda^2) - C_0 v^2 / (2 L_1);
    equal to sigma_1 A / lambda with sigma_1 from (3.55), cf. (3.32).
    """
    l = np.asarray(l_1, float)
    v = np.asarray(voltage, float)
    lam = l / L_1
    f_mech = area * _yeoh_dinv(su_invariant(lam), yeoh) * (2.0 * lam - 2.0 / lam**2)
    c0 = _c0(area, L_1, L_3, alpha_e, eta_b, eps_r, eps_0)
    return f_mech - 0.5 * c0 / L_1 * v**2


# --------------------------------------------------------------------------- ring geometry
@dataclass(frozen=True)
class RDEAGeometry:
    """Concentric-cylinder roll geometry of Fig. 3.3b and its material (sec. 3.1.2, 3.1.5).

    Radii in m: R_i inner radius of passive region a, R_ie / R_oe inner / outer
    radius of active region b, R_o outer radius of passive region c.
    """

    R_i: float
    R_ie: float
    R_oe: float
    R_o: float
    yeoh: Yeoh = (241e3, -33.2e3, 20.1e3)
    L_3: float = 48e-6
    alpha_e: float = 1.0
    eps_r: float = 2.8
    eps_0: float = EPS_0
    name: str = "custom"

    def __post_init__(self) -> None:
        if not 0.0 <= self.R_i < self.R_ie < self.R_oe < self.R_o:
            raise ValueError(f"{self.name}: radii must satisfy 0 <= R_i < R_ie < R_oe < R_o")

    @property
    def volume_ratios(self) -> tuple[float, float, float]:
        """(eta_a, eta_b, eta_c), eqs. (3.26)-(3.28)."""
        tot = self.R_o**2 - self.R_i**2
        return (
            (self.R_ie**2 - self.R_i**2) / tot,
            (self.R_oe**2 - self.R_ie**2) / tot,
            (self.R_o**2 - self.R_oe**2) / tot,
        )

    @property
    def eps(self) -> float:
        return self.eps_0 * self.eps_r


#: The three extreme geometries of sec. 3.1.5 / Fig. 3.4 (radii in m).
COMPARISON_GEOMETRIES: dict[str, RDEAGeometry] = {
    "hollow": RDEAGeometry(0.86e-3, 0.88e-3, 1.76e-3, 1.8e-3, name="hollow core"),
    "active": RDEAGeometry(0.0, 0.088e-3, 1.76e-3, 1.8e-3, name="active core"),
    "passive": RDEAGeometry(0.0, 0.81e-3, 1.76e-3, 1.8e-3, name="passive core"),
}


def su_stress_geometry(lam1: float, voltage: float, geo: RDEAGeometry) -> float:
    """SU stress (3.55) for a ring geometry, eta_b from (3.27)."""
    return float(
        su_stress(lam1, voltage, geo.yeoh, L_3=geo.L_3, alpha_e=geo.alpha_e,
                  eta_b=geo.volume_ratios[1], eps_r=geo.eps_r, eps_0=geo.eps_0)
    )  # fmt: skip


# --------------------------------------------------------------------------- 1R model
def one_ring_solve(lam1: float, voltage: float, geo: RDEAGeometry) -> tuple[float, float]:
    """Solve the 1R model (3.49) for (lambda_2, sigma_1) given lambda_1 and v.

    E = lambda_1 lambda_2 v / L_3 (from (3.34): l_3 = L_3 / (lambda_1 lambda_2)). The
    lambda_2 equation is bracketed from the uniaxial point lambda_1^(-1/2), where the
    mechanical term vanishes, and solved with Brent's method.
    Raises RuntimeError when no equilibrium exists (electromechanical pull-in).
    """
    eta_b = geo.volume_ratios[1]
    ae = geo.alpha_e * eta_b * geo.eps

    def residual(l2: float) -> float:
        e_field = lam1 * l2 * voltage / geo.L_3
        return l2 * _dpsi_dl2(lam1, l2, geo.yeoh) - ae * e_field**2

    lo = 1.0 / math.sqrt(lam1)
    if voltage == 0.0:
        l2 = lo
    else:
        hi = lo * 1.05
        while residual(hi) <= 0.0:
            hi *= 1.2
            if hi > 50.0:
                raise RuntimeError(f"1R: no equilibrium at lambda_1={lam1}, v={voltage} V (pull-in)")
        from scipy import optimize  # imported where used: it costs 0.2 s at start-up

        l2 = optimize.brentq(residual, lo, hi, xtol=1e-14, rtol=1e-13)
    e_field = lam1 * l2 * voltage / geo.L_3
    sigma = lam1 * _dpsi_dl1(lam1, l2, geo.yeoh) - ae * e_field**2
    return l2, sigma


# --------------------------------------------------------------------------- 3R model
@dataclass
class ThreeRingSolution:
    """Solution of the 3R model (3.43) at one (lambda_1, v)."""

    lam1: float
    voltage: float
    lam2: tuple[float, float, float]  # (lambda_2a, lambda_2b, lambda_2c)
    multipliers: tuple[float, float]  # (p_1, p_2) [Pa], constraints scaled by R_o
    sigma1: float
    residual: float
    extra: dict[str, float] = field(default_factory=dict)


def _three_ring_residual(z: NDArray[np.float64], lam1: float, voltage: float, geo: RDEAGeometry) -> NDArray[np.float64]:
    la, lb, lc, p1, p2 = z
    eta_a, eta_b, eta_c = geo.volume_ratios
    s = 1.0 / geo.R_o  # constraints scaled to be dimensionless; p in Pa
    Ri, Rie, Roe, Ro = geo.R_i, geo.R_ie, geo.R_oe, geo.R_o
    # constraint gradients, (3.40)-(3.41) ((3.41)'s R_e read as R_o)
    dc1_da = s * ((Rie + Ri) - (Rie - Ri) / (lam1 * la**2))
    dc1_db = s * (-(Roe + Rie) - (Roe - Rie) / (lam1 * lb**2))
    dc2_db = s * ((Roe + Rie) - (Roe - Rie) / (lam1 * lb**2))
    dc2_dc = s * (-(Ro + Roe) - (Ro - Roe) / (lam1 * lc**2))
    c1 = s * ((Rie + Ri) * la + (Rie - Ri) / (lam1 * la) - (Roe + Rie) * lb + (Roe - Rie) / (lam1 * lb))
    c2 = s * ((Roe + Rie) * lb + (Roe - Rie) / (lam1 * lb) - (Ro + Roe) * lc + (Ro - Roe) / (lam1 * lc))
    e_field = lam1 * lb * voltage / geo.L_3
    maxwell = geo.alpha_e * eta_b * geo.eps * e_field**2
    scale = 1.0 / geo.yeoh[0]
    return np.array([
        scale * (eta_a * _dpsi_dl2(lam1, la, geo.yeoh) + p1 * dc1_da),
        scale * (lb * (eta_b * _dpsi_dl2(lam1, lb, geo.yeoh) + p1 * dc1_db + p2 * dc2_db) - maxwell),
        scale * (eta_c * _dpsi_dl2(lam1, lc, geo.yeoh) + p2 * dc2_dc),
        c1,
        c2,
    ])  # fmt: skip


def _three_ring_sigma(z: NDArray[np.float64], lam1: float, voltage: float, geo: RDEAGeometry) -> float:
    la, lb, lc, p1, p2 = z
    eta_a, eta_b, eta_c = geo.volume_ratios
    s = 1.0 / geo.R_o
    Ri, Rie, Roe, Ro = geo.R_i, geo.R_ie, geo.R_oe, geo.R_o
    dc1_dl1 = s * (-(Rie - Ri) / (lam1**2 * la) - (Roe - Rie) / (lam1**2 * lb))
    dc2_dl1 = s * (-(Roe - Rie) / (lam1**2 * lb) + (Ro - Roe) / (lam1**2 * lc))
    e_field = lam1 * lb * voltage / geo.L_3
    bracket = (
        eta_a * _dpsi_dl1(lam1, la, geo.yeoh) + eta_b * _dpsi_dl1(lam1, lb, geo.yeoh)
        + eta_c * _dpsi_dl1(lam1, lc, geo.yeoh) + p1 * dc1_dl1 + p2 * dc2_dl1
    )  # fmt: skip
    return float(lam1 * bracket - geo.alpha_e * eta_b * geo.eps * e_field**2)


def three_ring_solve(
    lam1: float,
    voltage: float,
    geo: RDEAGeometry,
    guess: NDArray[np.float64] | None = None,
    *,
    tol: float = 1e-11,
    voltage_steps: int = 8,
) -> ThreeRingSolution:
    """Solve the 3R model (3.43) for lambda_2a, lambda_2b, lambda_2c, p_1, p_2 and sigma_1.

    At v = 0 the uniaxial state (all lambda_2 = lambda_1^(-1/2), p = 0) solves the
    system exactly and is used as the start. Otherwise the voltage is ramped up in
    ``voltage_steps`` continuation steps from that state (or from ``guess``), each
    solved with MINPACK's hybrid Powell method; the result is rejected unless the
    scaled residual is below ``tol``.
    """
    uni = 1.0 / math.sqrt(lam1)
    z = np.array([uni, uni, uni, 0.0, 0.0]) if guess is None else np.asarray(guess, float).copy()
    ramp = [voltage] if guess is not None else [voltage * k / voltage_steps for k in range(1, voltage_steps + 1)]
    if voltage == 0.0 and guess is None:
        ramp = [0.0]
    for v in ramp:
        from scipy import optimize  # imported where used: it costs 0.2 s at start-up

        sol = optimize.root(_three_ring_residual, z, args=(lam1, v, geo), method="hybr", tol=1e-14)
        z = sol.x
    res = float(np.max(np.abs(_three_ring_residual(z, lam1, voltage, geo))))
    if not np.isfinite(res) or res > tol:
        raise RuntimeError(f"3R: no converged solution at lambda_1={lam1}, v={voltage} V (residual {res:.2e})")
    return ThreeRingSolution(
        lam1=lam1, voltage=voltage, lam2=(float(z[0]), float(z[1]), float(z[2])),
        multipliers=(float(z[3]), float(z[4])), sigma1=_three_ring_sigma(z, lam1, voltage, geo),
        residual=res, extra={"z": z},  # type: ignore[dict-item]
    )  # fmt: skip


def compare_models(geo: RDEAGeometry, voltage: float, lam1_grid: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """3R, 1R and SU over a lambda_1 sweep at fixed v (the data of Fig. 3.5-3.7).

    The 3R solve is continued along lambda_1 from the previous point.
    """
    out = {k: np.empty_like(lam1_grid) for k in (
        "lam2a_3r", "lam2b_3r", "lam2c_3r", "sigma_3r", "lam2_1r", "sigma_1r", "lam2_su", "sigma_su")}  # fmt: skip
    guess = None
    for i, lam in enumerate(lam1_grid):
        try:
            sol = three_ring_solve(float(lam), voltage, geo, guess)
        except RuntimeError:
            sol = three_ring_solve(float(lam), voltage, geo, None)
        guess = sol.extra["z"]  # type: ignore[assignment]
        out["lam2a_3r"][i], out["lam2b_3r"][i], out["lam2c_3r"][i] = sol.lam2
        out["sigma_3r"][i] = sol.sigma1
        out["lam2_1r"][i], out["sigma_1r"][i] = one_ring_solve(float(lam), voltage, geo)
        out["lam2_su"][i] = 1.0 / math.sqrt(lam)
        out["sigma_su"][i] = su_stress_geometry(float(lam), voltage, geo)
    return out


# --------------------------------------------------------------------------- Maxwell-Lion
@dataclass(frozen=True)
class MaxwellLion:
    """SU model with J Lion and L Maxwell branches and a parallel dashpot, eqs. (3.68)-(3.72).

    Stiffnesses ``k_p``, ``k_v`` [Pa], dashpot coefficients ``eta_p``, ``eta_v``, ``eta_v0``
    [Pa s]. Internal states: xi_p (J,) rate-independent, xi_v (L,) rate-dependent,
    both stretches, starting at the initial stretch (relaxed state).
    Defaults: the "Maxwell-Lion" column of Table 3.6 with its geometry (Table 3.5).
    """

    yeoh: Yeoh = (210.66e3, -21.94e3, 14.78e3)
    k_p: tuple[float, ...] = (93.48e3,)
    eta_p: tuple[float, ...] = (15.11e3,)
    k_v: tuple[float, ...] = (15.88e-6 * 1e3,)
    eta_v: tuple[float, ...] = (107.07e6,)
    eta_v0: float = 856.16
    L_3: float = 48e-6
    alpha_e: float = 0.74
    eta_b: float = 0.72
    eps_r: float = 2.8
    eps_0: float = 8.85e-12

    def __post_init__(self) -> None:
        if len(self.k_p) != len(self.eta_p) or len(self.k_v) != len(self.eta_v):
            raise ValueError("MaxwellLion: k_p/eta_p and k_v/eta_v must have equal lengths")
        if min((*self.k_p, *self.k_v, self.eta_v0, 0.0)) < 0 or min((*self.eta_p, *self.eta_v, 1.0)) <= 0:
            raise ValueError("MaxwellLion: need k >= 0, eta_v0 >= 0 and eta_p, eta_v > 0 (thermodynamic consistency)")

    def stress(
        self, lam: float, lam_dot: float, voltage: float, xi_p: NDArray[np.float64], xi_v: NDArray[np.float64]
    ) -> float:
        """sigma_1 = sigma_m - sigma_e + sigma_p + sigma_v + sigma_v0, eq. (3.72) [Pa]."""
        sigma_me = float(su_stress(lam, voltage, self.yeoh, L_3=self.L_3, alpha_e=self.alpha_e,
                                   eta_b=self.eta_b, eps_r=self.eps_r, eps_0=self.eps_0))  # fmt: skip
        sigma_p = float(np.sum(np.asarray(self.k_p) * (lam - xi_p)))
        sigma_v = float(np.sum(np.asarray(self.k_v) * (lam - xi_v)))
        return sigma_me + sigma_p + sigma_v + self.eta_v0 * lam_dot

    def state_derivative(
        self, lam: float, lam_dot: float, xi_p: NDArray[np.float64], xi_v: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Evolution laws of the internal variables, eq. (3.68) [1/s]."""
        kp, ep = np.asarray(self.k_p), np.asarray(self.eta_p)
        kv, ev = np.asarray(self.k_v), np.asarray(self.eta_v)
        return abs(lam_dot) * kp / ep * (lam - xi_p), kv / ev * (lam - xi_v)

    def free_energy_density(
        self, lam: float, voltage: float, xi_p: NDArray[np.float64], xi_v: NDArray[np.float64]
    ) -> float:
        """psi of eq. (3.69) at D = eps E (mechanical + electrical + branch energies) [Pa]."""
        inv = float(su_invariant(lam))
        mech = self.yeoh[0] * inv + self.yeoh[1] * inv**2 + self.yeoh[2] * inv**3
        e_field = math.sqrt(lam) * voltage / self.L_3
        elec = self.alpha_e * self.eta_b * self.eps_0 * self.eps_r * e_field**2 / 2.0
        lion = float(np.sum(np.asarray(self.k_p) * (lam - xi_p * (1.0 + np.log(lam / xi_p)))))
        maxw = float(np.sum(np.asarray(self.k_v) * (lam - xi_v * (1.0 + np.log(lam / xi_v)))))
        return mech + elec + lion + maxw

    def dissipation_rate(
        self, lam: float, lam_dot: float, xi_p: NDArray[np.float64], xi_v: NDArray[np.float64]
    ) -> float:
        """Left side of (3.71) plus the dashpot term eta_v0 lam_dot^2 / lam; must be >= 0 [Pa/s]."""
        kp, ep = np.asarray(self.k_p), np.asarray(self.eta_p)
        kv, ev = np.asarray(self.k_v), np.asarray(self.eta_v)
        lion = np.sum(abs(lam_dot) * kp**2 / ep * (lam - xi_p) * np.log(lam / xi_p))
        maxw = np.sum(kv**2 / ev * (lam - xi_v) * np.log(lam / xi_v))
        return float(lion + maxw + self.eta_v0 * lam_dot**2 / lam)

    def rates(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The branches' relaxation constants of (3.68): k_p / eta_p (per unit stretch), k_v / eta_v [1/s]."""
        return np.asarray(self.k_p, float) / np.asarray(self.eta_p, float), np.asarray(self.k_v, float) / np.asarray(
            self.eta_v, float
        )

    def simulate(
        self, t: NDArray[np.float64], lam: NDArray[np.float64], voltage: float | NDArray[np.float64] = 0.0
    ) -> dict[str, NDArray[np.float64]]:
        """Stress response to a prescribed stretch history lam(t) (Fig. 3.10).

        The internal states come from :func:`branch_states` (each interval advanced exactly
        for the interval's mean stretch). Returns sigma and its components sigma_p,
        sigma_v, sigma_v0, the first branch's states and the dissipation rate (3.71).
        """
        t = np.asarray(t, float)
        lam = np.asarray(lam, float)
        n = len(t)
        volts = np.broadcast_to(np.asarray(voltage, float), (n,))
        a_p, a_v = self.rates()
        xi_p = np.empty((n, len(a_p)))
        xi_v = np.empty((n, len(a_v)))
        branch_states(t, lam, a_p, a_v, np.full(len(a_p), lam[0]), np.full(len(a_v), lam[0]), xi_p, xi_v)
        kp, ep = np.asarray(self.k_p, float), np.asarray(self.eta_p, float)
        kv, ev = np.asarray(self.k_v, float), np.asarray(self.eta_v, float)
        lam_dot = np.gradient(lam, t)
        sigma_p = (lam[:, None] - xi_p) @ kp
        sigma_v = (lam[:, None] - xi_v) @ kv
        sigma_v0 = self.eta_v0 * lam_dot
        sigma_me = su_stress(lam, volts, self.yeoh, L_3=self.L_3, alpha_e=self.alpha_e, eta_b=self.eta_b,
                             eps_r=self.eps_r, eps_0=self.eps_0)  # fmt: skip
        lion = np.abs(lam_dot) * (((lam[:, None] - xi_p) * np.log(lam[:, None] / xi_p)) @ (kp**2 / ep))
        maxw = ((lam[:, None] - xi_v) * np.log(lam[:, None] / xi_v)) @ (kv**2 / ev)
        nan = np.full(n, np.nan)
        return {"sigma": sigma_me + sigma_p + sigma_v + sigma_v0, "sigma_p": sigma_p, "sigma_v": sigma_v,
                "sigma_v0": sigma_v0, "xi_p": xi_p[:, 0] if len(kp) else nan, "xi_v": xi_v[:, 0] if len(kv) else nan,
                "dissipation": lion + maxw + self.eta_v0 * lam_dot**2 / lam}  # fmt: skip


@njit(cache=True)
def branch_states(t: NDArray[np.float64], lam: NDArray[np.float64], a_p: NDArray[np.float64],
                  a_v: NDArray[np.float64], xi_p0: NDArray[np.float64], xi_v0: NDArray[np.float64],
                  xi_p: NDArray[np.float64], xi_v: NDArray[np.float64]) -> None:  # fmt: skip
    """Internal states of the Lion (xi_p) and Maxwell (xi_v) branches along lam(t), eq. (3.68).

    Over each sample interval the stretch is taken linear and the laws are linear in xi
    at its mean stretch lam_m: xi_p relaxes towards lam_m by exp(-a_p |d lam|) (rate-
    independent: it depends on the stretch travelled, not on time), xi_v by exp(-a_v dt).
    a_p = k_p / eta_p, a_v = k_v / eta_v (:meth:`MaxwellLion.rates`). Rows of xi_p, xi_v: samples.
    """
    xi_p[0, :] = xi_p0
    xi_v[0, :] = xi_v0
    for i in range(1, len(t)):
        lam_m = 0.5 * (lam[i] + lam[i - 1])
        dl = abs(lam[i] - lam[i - 1])
        dt = t[i] - t[i - 1]
        for j in range(len(a_p)):
            xi_p[i, j] = lam_m + (xi_p[i - 1, j] - lam_m) * math.exp(-a_p[j] * dl)
        for j in range(len(a_v)):
            xi_v[i, j] = lam_m + (xi_v[i - 1, j] - lam_m) * math.exp(-a_v[j] * dt)

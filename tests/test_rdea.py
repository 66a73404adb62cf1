"""RDEA models of chapter 3: SU energy/coenergy/force, capacitance, 1R/3R, Maxwell-Lion."""

from __future__ import annotations

import numpy as np
import pytest

from tplat_sensing.models import rdea

GEO = {
    "area": np.pi * 1.58e-3**2,
    "L_1": 25.61e-3,
    "L_3": 50e-6,
    "alpha_e": 0.78,
    "eta_b": 0.74,
    "eps_r": 2.8,
    "eps_0": 8.85e-12,
}
YEOH = (380.43e3, 84.16e3, -51.70e3)


def test_su_capacitance_at_unit_stretch_is_c0(genb):
    c0 = genb.dea_c0(0)
    assert rdea.su_capacitance(genb.L_1[0], c0, genb.L_1[0]) == pytest.approx(c0, rel=1e-15)
    # and C = q/v from the free energy (3.61): v = dPsi/dq
    l, q, h = 0.035, 2e-6, 1e-12
    dpsi_dq = (rdea.su_free_energy(l, q + h, YEOH, **GEO) - rdea.su_free_energy(l, q - h, YEOH, **GEO)) / (2 * h)
    assert q / dpsi_dq == pytest.approx(rdea.su_capacitance(l, c0, genb.L_1[0]), rel=1e-6)


@pytest.mark.parametrize("l1", [0.026, 0.033, 0.038, 0.045])
@pytest.mark.parametrize("v", [0.0, 1500.0, 3000.0])
def test_legendre_property_3_60(l1, v):
    """dPsi_C/dl at fixed v equals dPsi/dl at fixed q = C(l) v, and the closed-form force."""
    c0 = GEO["eps_0"] * GEO["eps_r"] * GEO["alpha_e"] * GEO["eta_b"] * GEO["area"] * GEO["L_1"] / GEO["L_3"] ** 2
    q = rdea.su_capacitance(l1, c0, GEO["L_1"]) * v
    h = 1e-7
    d_coenergy = (rdea.su_coenergy(l1 + h, v, YEOH, **GEO) - rdea.su_coenergy(l1 - h, v, YEOH, **GEO)) / (2 * h)
    d_energy = (rdea.su_free_energy(l1 + h, q, YEOH, **GEO) - rdea.su_free_energy(l1 - h, q, YEOH, **GEO)) / (2 * h)
    force = rdea.su_force(l1, v, YEOH, **GEO)
    assert d_coenergy == pytest.approx(d_energy, rel=1e-6)
    assert force == pytest.approx(d_coenergy, rel=1e-6)
    # naive substitution v = q/C into Psi gives a different (wrong) gradient when v != 0 (sec. 3.1.6)
    if v > 0:
        naive = lambda ll: rdea.su_free_energy(ll, rdea.su_capacitance(ll, c0, GEO["L_1"]) * v, YEOH, **GEO)  # noqa: E731
        d_naive = (naive(l1 + h) - naive(l1 - h)) / (2 * h)
        assert abs(d_naive - force) > 1e-3 * abs(force) or abs(force) < 1e-9


def test_force_equals_stress_times_area_over_stretch():
    lam = np.linspace(1.0, 1.8, 9)
    v = 2500.0
    sigma = rdea.su_stress(
        lam, v, YEOH, L_3=GEO["L_3"], alpha_e=GEO["alpha_e"], eta_b=GEO["eta_b"], eps_r=2.8, eps_0=8.85e-12
    )
    force = rdea.su_force(lam * GEO["L_1"], v, YEOH, **GEO)
    np.testing.assert_allclose(force, sigma * GEO["area"] / lam, rtol=1e-12)  # (3.32)


def _errors(key, v):
    lam = np.linspace(1.0, 1.75, 16)
    d = rdea.compare_models(rdea.COMPARISON_GEOMETRIES[key], v, lam)
    return d, np.max(np.abs(d["sigma_su"] - d["sigma_3r"])), np.max(np.abs(d["sigma_1r"] - d["sigma_3r"]))


@pytest.mark.parametrize("key", ["hollow", "active", "passive"])
def test_models_coincide_without_voltage(key):
    d, e_su, e_1r = _errors(key, 0.0)
    assert e_su < 1e-6 * np.max(np.abs(d["sigma_3r"])) + 1e-3
    assert e_1r < 1e-6 * np.max(np.abs(d["sigma_3r"])) + 1e-3
    np.testing.assert_allclose(d["lam2b_3r"], 1 / np.sqrt(np.linspace(1.0, 1.75, 16)), rtol=1e-9)


def test_model_comparison_at_3_5_kv_matches_thesis_ranking():
    """Sec. 3.1.5: hollow core -> 1R accurate, SU off by ~0.1 MPa; active/passive -> SU accurate."""
    _d, e_su, e_1r = _errors("hollow", 3500.0)
    assert e_1r < 0.005e6 and 0.05e6 < e_su < 0.15e6
    for key, lo, hi in (("active", 0.05e6, 0.15e6), ("passive", 0.03e6, 0.08e6)):
        _d, e_su, e_1r = _errors(key, 3500.0)
        assert e_su < 1e-3 * 1e6, key
        assert lo < e_1r < hi, key


def test_three_ring_residual_and_bad_geometry():
    sol = rdea.three_ring_solve(1.5, 3500.0, rdea.COMPARISON_GEOMETRIES["hollow"])
    assert sol.residual < 1e-11
    with pytest.raises(ValueError, match="radii"):
        rdea.RDEAGeometry(1e-3, 0.5e-3, 1.76e-3, 1.8e-3)


def _stretch_history():
    t = np.linspace(0, 40, 8001)
    lam = 1.0 + 0.25 * (1 - np.cos(2 * np.pi * 0.1 * t)) * np.minimum(t / 20, 1.0)
    lam[(t > 25) & (t < 30)] = lam[np.searchsorted(t, 25)]  # a rest phase
    return t, lam


def test_maxwell_lion_dissipation_nonnegative():
    """Second law, (3.71): the dissipation rate is never negative along a trajectory."""
    model = rdea.MaxwellLion(k_v=(4.11e6,), eta_v=(15.43e9,))
    t, lam = _stretch_history()
    out = model.simulate(t, lam, voltage=2500.0)
    assert np.min(out["dissipation"]) >= -1e-9
    assert np.max(out["dissipation"]) > 0


def test_lion_holds_stress_at_rest_maxwell_relaxes():
    t = np.linspace(0, 20, 4001)
    lam = np.where(t < 2, 1 + 0.2 * t / 2, 1.2)
    lion = rdea.MaxwellLion(k_v=(), eta_v=(), eta_v0=0.0).simulate(t, lam)
    maxw = rdea.MaxwellLion(k_p=(), eta_p=(), k_v=(80e3,), eta_v=(40e3,), eta_v0=0.0).simulate(t, lam)
    i_end_ramp, i_end = np.searchsorted(t, 2.0), len(t) - 1
    assert abs(lion["sigma_p"][i_end]) > 0.5 * abs(lion["sigma_p"][i_end_ramp]) > 0  # held
    assert abs(maxw["sigma_v"][i_end]) < 0.01 * abs(maxw["sigma_v"][i_end_ramp])  # relaxed (tau = 0.5 s)


def test_maxwell_lion_rejects_negative_coefficients():
    with pytest.raises(ValueError, match="thermodynamic"):
        rdea.MaxwellLion(k_p=(-1.0,))

"""The independent backbone model (elastica) against closed-form beam mechanics, and ``tplat analyze backbone``."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tplat_sensing.models import tplatform as tp
from tplat_sensing.params import load_params
from tplat_sim.elastica import ElasticaBackbone

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


class _Loaded(ElasticaBackbone):
    """The strip with a fixed force and moment on the plate instead of the DEAs."""

    load = np.zeros(3)

    def load_potential(self, q, u):
        return -float(self.load @ q)

    def load_gradient(self, q, u):
        return -self.load


def test_elastica_gradient_matches_finite_differences():
    eb = ElasticaBackbone(load_params("genb"), 12)
    z = eb.initial_guess(np.array([0.005, 0.0, -0.2]))
    z[-1] = -0.4
    u = np.array([2000.0**2, 0.0])
    fd = np.array([(eb.energy(z + e, u) - eb.energy(z - e, u)) / 2e-7 for e in np.eye(len(z)) * 1e-7])
    np.testing.assert_allclose(eb.gradient(z, u), fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_large_deflection_cantilever_matches_the_exact_elastica():
    """Free plate (a cantilever), tip force F l^2/EI = 1 across the strip: the exact elastica (quadrature of
    EI theta'' = -F cos theta) gives tip deflection 0.30172 l, drop 0.05643 l, tip angle 26.434 deg."""
    p = load_params("genb").replace(b_top=0.0, A=1e3 * load_params("genb").A)  # inextensible, load at the tip
    eb = _Loaded(p, 80)
    eb.load = np.array([p.E * p.I / p.l_b**2, 0.0, 0.0])
    sol, _z = eb.equilibrium(np.zeros(2), np.zeros(81))
    assert sol.converged and sol.stable
    assert sol.q[0] / p.l_b == pytest.approx(0.30172, abs=2e-5)
    assert -sol.q[1] / p.l_b == pytest.approx(0.05643, abs=2e-5)
    assert abs(math.degrees(sol.q[2])) == pytest.approx(26.434, abs=0.01)


def test_small_loads_agree_with_the_bcm_and_buckling_load_is_eulers():
    """Small loads: the BCM (4.12) is exact to first order, so the two backbones must agree there (2 %).

    Free cantilever under a compressive tip load: straight below pi^2 EI / (4 l^2), buckled above it.
    """
    from scipy import optimize

    p = load_params("genb")
    for load in (np.array([0.05, 0.0, 0.0]), np.array([0.0, 0.0, 1e-3])):
        eb = _Loaded(p, 40)
        eb.load = load
        sol, _z = eb.equilibrium(np.zeros(2), np.full(41, 1e-3))
        bcm = optimize.minimize(lambda q: tp.beam_energy(q, p) - load @ q, np.zeros(3),  # noqa: B023
                                jac=lambda q: tp.beam_gradient(q, p) - load, method="BFGS",  # noqa: B023
                                options={"gtol": 1e-12}).x  # fmt: skip
        np.testing.assert_allclose(sol.q[[0, 2]], bcm[[0, 2]], rtol=0.02)
    pcr = math.pi**2 * p.E * p.I / (4 * p.l_b**2)
    for ratio, buckled in ((0.9, False), (1.1, True)):
        eb = _Loaded(p.replace(b_top=0.0), 40)
        eb.load = np.array([1e-4 * pcr, -ratio * pcr, 0.0])
        sol, _z = eb.equilibrium(np.zeros(2), np.full(41, 0.01))
        assert (abs(math.degrees(sol.q[2])) > 10.0) is buckled


def test_analyze_backbone_converges_in_n_and_reports_the_bcm_error():
    proc = subprocess.run([*TPLAT, "analyze", "backbone", "--segments", "20", "--json"], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["all_converged"] and res["segments"] == [20, 40, 80]
    zero = [r for r in res["rows"] if r["dv_v"] == 0.0]
    assert {r["well"] for r in zero} == {"positive", "negative"}
    for r in zero:
        assert r["bcm"] and r["elastica"] and r["convergence_deg"][-1] < 0.05
        assert abs(r["bcm_error"]["alpha_deg"]) > 5.0  # the BCM is far off at this load (docs sec. 12)

"""Dynamics of the full model: energy conservation without damping, dissipation with it, switching."""

from __future__ import annotations

import numpy as np
import pytest

from tplat_sensing.models.equilibria import full_critical_points
from tplat_sensing.models.kernels import ModelKernels
from tplat_sim.mechanics import simulate, undamped_energy_history, voltage_step


@pytest.fixture(scope="module")
def upper_well(genb):
    return [e for e in full_critical_points(genb, 0.0) if e.stable][-1]


def test_undamped_full_model_conserves_energy(genb, upper_well):
    """10 s of undamped (4.19) with velocity Verlet: energy error O(dt^2) and tiny."""
    x0 = np.r_[upper_well.q, 0.02, 0.0, 0.5]
    u = np.array([1000.0**2, 0.0])
    ke0 = 0.5 * (genb.m_H * 0.02**2 + genb.J_H * 0.5**2)
    errs = []
    for dt in (2e-6, 1e-6):
        E = undamped_energy_history(genb, x0, u, dt, 10.0)
        errs.append(np.max(np.abs(E - E[0])) / ke0)
    assert errs[1] < 1e-7
    assert 3.0 < errs[0] / errs[1] < 5.0  # second order: the drift is integration error, not model error


def test_damped_model_dissipates(genb, upper_well):
    """With the damping (4.15) the total energy never increases (D positive definite)."""
    mk = ModelKernels(genb)
    u = np.zeros(2)
    x0 = np.r_[upper_well.q, 0.05, 0.0, 2.0]
    tr = simulate(genb, x0, np.linspace(0, 2, 401), voltage_step(0.0, (0.0, 0.0), (0.0, 0.0)))
    assert tr.success
    E = np.array(
        [0.5 * (genb.m_H * (x[3] ** 2 + x[4] ** 2) + genb.J_H * x[5] ** 2) + mk.potential(x[:3], u) for x in tr.x]
    )
    assert np.all(np.diff(E) <= 1e-12 * abs(E[0]) + 1e-15)
    assert E[-1] < E[0]


def test_switching_time_under_3kv_step(genb, upper_well):
    """Table B.2 damping: 3 kV on DEA 1 moves the platform from the +21 deg well to the other side
    in about 1.4 s (zero crossing); the measured figure is in the design note."""
    x0 = np.r_[upper_well.q, 0.0, 0.0, 0.0]
    t = np.linspace(0, 6, 3001)
    tr = simulate(genb, x0, t, voltage_step(0.0, (0.0, 0.0), (3000.0, 0.0)))
    alpha = np.degrees(tr.x[:, 2])
    t_cross = t[np.argmax(alpha < 0)]
    assert 1.2 < t_cross < 1.7
    assert alpha[-1] == pytest.approx(-18.16, abs=0.05)  # the full-model equilibrium at +3 kV

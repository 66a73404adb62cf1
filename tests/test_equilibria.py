"""Equilibria and bistability (sec. 4.2): our numbers for Table B.2 and its symmetric variants.

The thesis' figures assume a symmetric system; Table B.2 is not symmetric. These
tests pin what the model gives for (a) the table as printed, (b) both sides at
the left values, (c) both sides at the right values (see docs/design-notes.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tplat_sensing.models.equilibria import (
    dv_to_u,
    full_critical_points,
    hessian_criterion,
    neutral_qy_symmetric,
    reduced_critical_points,
    switching_voltages,
)
from tplat_sensing.models.kernels import ModelKernels


def alphas(eqs, stable=True):
    return [round(math.degrees(e.q[2]), 2) for e in eqs if e.stable == stable]


def test_dv_convention():
    assert list(dv_to_u(2000.0)) == [4e6, 0.0]
    assert list(dv_to_u(-2000.0)) == [0.0, 4e6]
    assert list(dv_to_u(0.0)) == [0.0, 0.0]


def test_neutral_equilibrium_4_40_symmetric(genb):
    left = genb.symmetric(0)
    qy = neutral_qy_symmetric(left)
    mn, q, ok = hessian_criterion(left)
    assert ok
    assert q[0] == pytest.approx(0.0, abs=1e-12) and q[2] == pytest.approx(0.0, abs=1e-10)
    assert q[1] == pytest.approx(qy, rel=1e-9)
    g = ModelKernels(left).gradient(q, np.zeros(2))
    assert np.max(np.abs(g)) < 1e-8


def test_table_b2_as_printed(genb):
    """Bistable at 0 V with asymmetric wells; monostable at +-2.5 and +-3 kV."""
    full0 = full_critical_points(genb, 0.0)
    assert [e.kind for e in full0] == ["min", "saddle", "min"]
    assert alphas(full0) == pytest.approx([-14.44, 21.21], abs=0.02)
    assert alphas(full0, stable=False) == pytest.approx([0.22], abs=0.02)
    for dv, a in ((3000.0, -18.16), (-3000.0, 23.51), (2500.0, -17.22), (-2500.0, 22.90)):
        eqs = full_critical_points(genb, dv)
        assert [e.kind for e in eqs] == ["min"], dv
        assert alphas(eqs) == pytest.approx([a], abs=0.02)
    mn, _q, _ok = hessian_criterion(genb)
    assert mn < 0  # criterion (4.41): bistable


def test_switching_voltages_as_printed(genb):
    sw = switching_voltages(genb)
    assert sw["bistable_at_zero"] == 1.0
    assert sw["to_negative_alpha"] == pytest.approx(2495.0, abs=15.0)
    assert sw["to_positive_alpha"] == pytest.approx(-1902.0, abs=15.0)


def test_symmetric_left_is_bistable_without_switching(genb):
    p = genb.symmetric(0)
    eqs = full_critical_points(p, 0.0)
    assert alphas(eqs) == pytest.approx([-29.52, 29.52], abs=0.02)  # reduced model: +-28.06
    assert hessian_criterion(p)[0] < 0
    # both wells survive +-3 kV: the 3 kV amplifier cannot switch this variant
    assert len([e for e in full_critical_points(p, 3000.0) if e.stable]) == 2
    assert switching_voltages(p)["to_negative_alpha"] is None


def test_symmetric_right_is_monostable(genb):
    p = genb.symmetric(1)
    assert hessian_criterion(p)[0] > 0
    assert alphas(full_critical_points(p, 0.0)) == pytest.approx([0.0], abs=1e-6)
    assert alphas(full_critical_points(p, 3000.0)) == pytest.approx([-8.51], abs=0.02)
    assert alphas(full_critical_points(p, -3000.0)) == pytest.approx([8.51], abs=0.02)


def test_hessian_criterion_agrees_with_count_of_wells(genb):
    for p in (genb, genb.symmetric(0), genb.symmetric(1), genb.replace(l_cr1=genb.l_cr1 * 1.25)):
        n_min = len([e for e in full_critical_points(p, 0.0) if e.stable])
        assert (hessian_criterion(p)[0] < 0) == (n_min >= 2), p.name


@pytest.mark.parametrize("dv", [-3000.0, -2500.0, 0.0, 2500.0, 3000.0])
def test_reduced_and_full_equilibria_agree(genb, dv):
    """Fig. 4.4: the 2-DoF landscape predicts the 3-DoF equilibria (same number and kind, close)."""
    red, full = reduced_critical_points(genb, dv), full_critical_points(genb, dv)
    assert [e.kind for e in red] == [e.kind for e in full]
    for r, f in zip(red, full, strict=True):
        assert abs(math.degrees(r.q[2] - f.q[2])) < 1.0
        assert abs(r.q[0] - f.q[0]) < 0.4e-3
        assert abs(r.q[1] - f.q[1]) < 0.1e-3

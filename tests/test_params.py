"""Parameter files (Tables B.1/B.2): SI conversion, validation, overrides."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from tplat_sensing.params import PARAM_NAMES, ParameterError, load_params, params_from_mapping


def test_genb_in_si(genb):
    assert genb.l_b == pytest.approx(53.32e-3)
    assert genb.I == pytest.approx(0.00352e-12)
    assert genb.E == pytest.approx(210e9)
    assert genb.C_1h == pytest.approx((380.43e3, 84.16e3, -51.70e3))
    assert genb.C_2h == pytest.approx((248.08e3, 111.03e3, -0.02e3))
    assert genb.L_3 == pytest.approx((50e-6, 50e-6))
    assert genb.J_H == pytest.approx(2.37e-6)
    assert genb.d_y == pytest.approx(100.0)  # printed 0.10 kN s/m
    assert genb.d_alpha == pytest.approx(1e-4)  # read as 0.10 mN m s/rad
    assert genb.eta_h == pytest.approx((19.23e3, 19.23e3))


def test_gena_loads(gena):
    assert gena.b_1 == pytest.approx(-11.5e-3)  # negative offsets are allowed
    assert gena.l_cr2 == pytest.approx(13.71e-3)


def test_c0_by_hand_from_table_b2(genb):
    # eq. (3.57): C0 = eps0 eps_r alpha_e1 pi (R_oe^2 - R_ie^2) L_1 / L_3^2, R_oe^2 - R_ie^2 = eta_b R_o^2
    c0 = 8.85e-12 * 2.80 * 0.78 * 0.74 * math.pi * (1.58e-3) ** 2 * 25.61e-3 / (50e-6) ** 2
    assert genb.dea_c0(0) == pytest.approx(c0, rel=1e-12)
    assert genb.dea_c0(1) == pytest.approx(c0, rel=1e-12)
    assert 1.14e-9 < c0 < 1.16e-9


def test_vector_order(genb):
    v = genb.to_vector()
    assert len(v) == len(PARAM_NAMES)
    assert v[PARAM_NAMES.index("l_cr2")] == genb.l_cr2
    assert v[PARAM_NAMES.index("C_23")] == genb.C_2h[2]
    assert v[PARAM_NAMES.index("eta_2")] == genb.eta_h[1]


def _raw(name: str = "gen_b.yaml") -> dict:
    path = Path(__file__).parents[1] / "src/tplat_sensing/tplat_sensing/data" / name
    return yaml.safe_load(path.read_text())


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["parameters"].pop("l_b"), "missing field(s): l_b"),
        (lambda d: d["parameters"].update(foo={"value": 1, "unit": "mm"}), "unknown field(s): foo"),
        (lambda d: d["parameters"].update(E={"value": 210, "unit": "mm"}), "E: unit 'mm' is a length"),
        (lambda d: d["parameters"].update(l_b={"value": -53.32, "unit": "mm"}), "l_b: must be positive"),
        (lambda d: d["parameters"].update(L_1={"value": "abc", "unit": "mm"}), "L_1: value 'abc' is not a number"),
        (lambda d: d["parameters"].update(A={"value": 1.88, "unit": "furlong"}), "A: unknown unit 'furlong'"),
        (lambda d: d["parameters"].update(eta_b={"value": 1.5, "unit": "1"}), "eta_b: must lie in (0, 1]"),
        (lambda d: d["parameters"].update(C_1h={"value": [1, 2], "unit": "kPa"}), "C_1h: expected 3 values"),
        (lambda d: d["parameters"].update(R_o={"value": 0.0, "unit": "mm"}), "R_o: must be positive"),
    ],
)
def test_bad_files_name_the_field(mutate, message):
    data = _raw()
    mutate(data)
    with pytest.raises(ParameterError) as exc:
        params_from_mapping(data, source="test.yaml")
    assert message in str(exc.value)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ParameterError, match="neither a built-in parameter set"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("parameters: [unclosed")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_params(bad)


def test_overrides(genb):
    p = genb.with_overrides({"l_cr1": "3.425mm", "C_2h": "1,2,3 kPa", "L_1[1]": "0.03", "d_y": 0.5})
    assert p.l_cr1 == pytest.approx(3.425e-3)
    assert p.C_2h == pytest.approx((1e3, 2e3, 3e3))
    assert p.L_1 == pytest.approx((25.61e-3, 0.03))
    assert p.d_y == 0.5
    with pytest.raises(ParameterError, match="l_cr1: unit 'kPa' is a pressure"):
        genb.with_overrides({"l_cr1": "3kPa"})
    with pytest.raises(ParameterError, match="unknown parameter"):
        genb.with_overrides({"nope": "1"})
    with pytest.raises(ParameterError, match="l_b: must be positive"):
        genb.with_overrides({"l_b": "-1"})


def test_symmetric_variants(genb):
    left, right = genb.symmetric(0), genb.symmetric(1)
    assert left.C_2h == genb.C_1h and left.l_cr2 == genb.l_cr1
    assert right.C_1h == genb.C_2h and right.l_cr1 == genb.l_cr2

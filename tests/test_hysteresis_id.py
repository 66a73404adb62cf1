"""Hysteresis identification, Table 3.7: ``tplat sim tensile`` and ``tplat identify hysteresis``."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tplat_sensing.hysteresis_id import TensileDataError, identify, load_tests
from tplat_sensing.models.rdea import MaxwellLion
from tplat_sim.tensile import TensileCampaign, simulate_campaign, write_campaign

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def _noise_free(tmp_path, model: MaxwellLion):
    campaign = TensileCampaign(force_noise_n=0.0)
    write_campaign(tmp_path, simulate_campaign(model, campaign), model=model, campaign=campaign)
    res = identify(tmp_path)
    return res["parameters"]["Maxwell-Lion"], res["parameters"]["true"], res


def test_noise_free_maxwell_lion_fit_recovers_the_parameters(tmp_path):
    """Every parameter to 1 % where the data can show it.

    Table 3.6's Maxwell branch (k_v = 15.88e-6 kPa, tau = 6.7e9 s) adds at most 0.01 Pa to a
    600 kPa stress: no data identify it, so it is checked by its effect. With a Maxwell branch
    that matters (k_v = eta_v = 20 kPa, tau = 1 s) all eight parameters are recovered.
    """
    fit, true, res = _noise_free(tmp_path / "table36", MaxwellLion())
    for k in ("C_10", "C_20", "C_30", "k_p", "eta_p", "eta_v0"):
        assert fit[k] == pytest.approx(true[k], rel=0.01), k
    assert fit["k_v"] * 0.5 < 100.0  # the fitted Maxwell stress stays below 0.1 kPa (stretch <= 1.5)
    assert res["configurations"][0]["rms_kpa"] < 0.05
    fit, true, _ = _noise_free(tmp_path / "visible", MaxwellLion(k_v=(20e3,), eta_v=(20e3,)))
    for k, v in true.items():
        assert fit[k] == pytest.approx(v, rel=0.01), k


def test_table_3_7_ranking_with_sensor_noise(tmp_path):
    """The CLI path with the default load-cell noise: Maxwell-Lion <= Lion < Visco, Visco LF far the worst."""
    out = tmp_path / "tensile"
    sim = subprocess.run([*TPLAT, "sim", "tensile", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert sim.returncode == 0, sim.stderr
    again = subprocess.run([*TPLAT, "sim", "tensile", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "--force" in again.stderr  # no silent overwrite
    png = tmp_path / "fit.png"
    proc = subprocess.run([*TPLAT, "identify", "hysteresis", str(out), "--json", "--plot", str(png)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    rms = {c["name"]: c["rms_kpa"] for c in res["configurations"]}
    assert [c["name"] for c in res["configurations"]] == ["Maxwell-Lion", "Lion", "Visco LF", "Visco HF", "Visco"]
    assert {c["name"]: (c["J"], c["L"], c["n_params"]) for c in res["configurations"]}["Maxwell-Lion"] == (1, 1, 5)
    assert rms["Maxwell-Lion"] <= rms["Lion"] < rms["Visco"]
    assert rms["Visco LF"] == max(rms.values()) and rms["Visco LF"] > max(2 * rms["Visco"], 10 * rms["Maxwell-Lion"])
    assert "true" in res["parameters"] and png.stat().st_size > 10_000


def test_a_users_csv_with_bad_columns_or_values_is_a_one_line_error(tmp_path):
    bad = tmp_path / "tests.csv"
    bad.write_text("t_s,l1_m,force_n\n0,0.068,0.1\n")
    with pytest.raises(TensileDataError, match="missing columns"):
        load_tests(bad)
    bad.write_text("experiment,frequency_hz,calibration,t_s,l1_m,force_n,voltage_v\n" + "a,1,1,0,nan,0.1,0\n")
    proc = subprocess.run([*TPLAT, "identify", "hysteresis", str(bad)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1 and "tests.csv:2" in proc.stderr, proc.stderr

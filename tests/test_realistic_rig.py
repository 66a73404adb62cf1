"""The realistic rig: fidelity levels, each effect on its own, robots as built (assembly, acceptance)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tplat_sensing.params import load_params
from tplat_sim.plant import RigSimulator, draw_plant
from tplat_sim.rig_config import REALISTIC, FidelityConfig, MismatchConfig, SceneError, fidelity_from
from tplat_sim.robot_build import acceptance, switching_sweep
from tplat_sim.scene import load_scene, scene_from_mapping

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def _scene(fidelity, duration: float = 3.0, outputs=("amplifier", "ground_truth")):
    raw = load_scene("sine").raw
    return scene_from_mapping({**raw, "duration": duration, "outputs": list(outputs), "fidelity": fidelity})


def _run(sim: RigSimulator):
    blocks = []
    while not sim.done:
        blocks.append(sim.step(2000))
    truth = {k: np.concatenate([b.truth[k] for b in blocks]) for k in blocks[0].truth}
    return blocks, truth


def test_fidelity_levels_and_overrides():
    assert fidelity_from(None) == fidelity_from("realistic") and FidelityConfig().is_ideal  # the default rig
    real = fidelity_from("realistic")
    assert real.level == "realistic" and all(getattr(real, k) == v for k, v in REALISTIC.items())
    one = fidelity_from({"level": "ideal", "hysteresis": True})
    assert one.hysteresis and not one.wide_draw and not one.is_ideal
    assert not fidelity_from({"level": "realistic", "hysteresis": False}).hysteresis
    for bad, match in ((("lab"), "not one of"), ({"level": "realistic", "hysteresis": "yes"}, "true or false"),
                       ({"parasitic_fraction": 2.0}, "parasitic_fraction"), ({"colour": 1}, "unknown key")):  # fmt: skip
        with pytest.raises(SceneError, match=match):
            fidelity_from(bad)
    assert load_scene("sine").fidelity.level == "realistic"  # the built-in scenes are realistic unless asked
    assert load_scene("sine").with_fidelity("ideal").fidelity.is_ideal
    assert load_scene("sine").with_fidelity("ideal").raw["fidelity"] == "ideal"
    assert fidelity_from({"hysteresis": False}).level == "realistic"  # overrides of the default level
    bad = subprocess.run([*TPLAT, "sim", "sine", "--out", "/tmp/x", "--fidelity", "lab"], capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "invalid choice" in bad.stderr


def test_realistic_robot_is_built_to_pass_acceptance():
    """Plant seed 1's raw realistic draw is monostable; assembly adjusts l_cr until it switches both ways.

    On the BCM (the robot's model); the elastica backbone of the realistic level then builds its twin of that
    robot (tests/test_elastica_plant.py).
    """
    genb = load_params("genb")
    fid = fidelity_from({"level": "realistic", "backbone": "bcm"})
    raw_p, raw = draw_plant(genb, MismatchConfig(), 1, fid, raw_draw=True)
    built_p, rec = draw_plant(genb, MismatchConfig(), 1, fid)
    assert not raw["acceptance"]["accepted"] and raw["adjustment_m"] == {"l_cr1": 0.0, "l_cr2": 0.0}
    assert rec["acceptance"]["accepted"] and rec["raw_acceptance"] == raw["acceptance"]
    adj = rec["adjustment_m"]
    assert adj != {"l_cr1": 0.0, "l_cr2": 0.0} and max(map(abs, adj.values())) <= 0.5e-3
    assert built_p.l_cr1 == pytest.approx(raw_p.l_cr1 + adj["l_cr1"]) and built_p.E == raw_p.E  # only l_cr moved
    assert set(rec["tolerance_draw"]) >= {"l_cr1", "l_b", "E", "I", "A", "m_H", "J_H", "L_1", "L_3", "R_o", "eta_b"}
    sweep = switching_sweep(built_p, fid.hysteresis_scale)  # up to 3 kV, as the sine scene drives it
    assert None not in sweep["switch_v"] and all(sweep["holds_at_0v"]), sweep
    # the elastic acceptance of the ideal reference robot (plant seed 1, ideal draw)
    ideal = acceptance(RigSimulator.plant_params(load_scene("sine").with_fidelity("ideal"), 1))
    assert ideal["accepted"] and 2000 < ideal["switch_from_positive_v"] < 2700


def test_each_effect_alone_changes_what_it_should():
    ideal = RigSimulator(_scene("ideal"), plant_seed=2)
    _b0, t0 = _run(ideal)
    # parasitic capacitance: the circuit's C = the DEA's + C_0 (f + d g(t)), nothing else changes
    sim = RigSimulator(_scene({"level": "ideal", "parasitic_fraction": 0.03, "parasitic_drift": 0.005}), plant_seed=2)
    _b, t = _run(sim)
    c0 = np.array([sim.params.dea_c0(j) for j in range(2)])
    extra = (t["capacitance"] - t0["capacitance"]) / c0
    np.testing.assert_allclose(t["q"], t0["q"], rtol=0, atol=0)
    assert np.all(np.abs(extra[0] - 0.03) < 1e-6) and 0.03 < extra[-1].mean() < 0.03 + 0.005 * 3 / 600 * 1.7
    # hysteresis: the mechanics change; the Lion branch dissipates (net work of its force on the DEA > 0)
    sim = RigSimulator(_scene({"level": "ideal", "hysteresis": True}), plant_seed=2)
    _b, t = _run(sim)
    assert np.max(np.abs(t["q"][:, 2] - t0["q"][:, 2])) > 1e-4
    f, l = t["hysteresis_force"], t["dea_length"]
    work = np.sum(f[:-1] * np.diff(l, axis=0))  # [J] done on the branches
    assert work > 0 and np.max(np.abs(f)) > 1e-3, (work, np.max(np.abs(f)))
    assert sim.plant_record["hysteresis"]["per_dea"][0]["k_p_pa"] > 93.48e3  # carried over by C_10 (380 kPa)
    # stretch-dependent series resistance: R_s0 (lambda / lambda_0)^2
    sim = RigSimulator(_scene({"level": "ideal", "resistance_stretch_exponent": 2.0}), plant_seed=2)
    l_now = sim._lam0 * sim._L1 * np.array([1.0, 1.1])  # the lengths at rest, one stretched 10 %
    r = sim._series_resistance(l_now[:, None])
    np.testing.assert_allclose(r[:, 0], np.asarray(sim.elec.series_resistance) * np.array([1.0, 1.21]))
    # direction-dependent voltage effect on C: C differs between motion up and down at equal v
    sim = RigSimulator(_scene({"level": "ideal", "cap_direction": 0.005}), plant_seed=2)
    v = np.full((2, 2), 3000.0)
    c, _ = sim._capacitance(
        np.full((2, 2), 0.038), np.array([[0.01, -0.01], [0.01, -0.01]]), v, np.zeros(2), np.zeros((2, 2))
    )
    assert c[0, 0] / c[0, 1] == pytest.approx((1 + 0.02 + 0.005 * np.tanh(10)) / (1 + 0.02 - 0.005 * np.tanh(10)))


def test_population_short_form():
    """``tplat analyze population`` (documented with --robots 48): every built robot passes acceptance."""
    proc = subprocess.run([*TPLAT, "analyze", "population", "--robots", "3", "--json"], capture_output=True,
                          text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["built"]["acceptance_rate"] == 1.0 and res["raw"]["robots"] == 3
    assert res["raw"]["accepted"] < 3  # the raw draw is not all usable: that is why there is an assembly step


def test_energy_balance_of_the_realistic_rig_closes_with_hysteresis():
    """Sine, 10 s, the built reference robot: electrical work in = stored + dissipated, to < 1 %.

    Hysteresis must be a real part of it: leaving the branches out would miss > 10 % of the work.
    """
    from tplat_sim.analysis.energy import energy_balance

    p, _ = draw_plant(
        load_params("genb"), MismatchConfig(), 1, fidelity_from({"level": "realistic", "backbone": "bcm"})
    )
    t = np.arange(100_000) * 1e-4
    r = energy_balance(p, 3000.0 * np.sin(2 * np.pi * 0.1 * t))
    assert r["alpha_range_deg"][0] < -5 < 5 < r["alpha_range_deg"][1]  # it switched: the hysteresis loop was run
    assert abs(r["residual_rel"]) < 0.01, r
    assert r["dissipated_by_hysteresis_j"] > 0.1 * r["electrical_work_j"] > 0

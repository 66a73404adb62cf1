"""The elastica backbone in the dynamic plant (``fidelity: {backbone: elastica}``): the strip's wrench, its statics
against the discrete elastica, the elastica robot, and the plant on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tplat_sensing.models.equilibria import dv_to_u
from tplat_sensing.models.stiff import STATE_SCALE
from tplat_sensing.params import load_params
from tplat_sim.elastica import ElasticaBackbone, refine
from tplat_sim.elastica_plant import SWITCH_MATCH_V, ElasticaStrip, elastica_robot
from tplat_sim.plant import MECHANICS_SUBSTEPS, RigSimulator, advance_sampled
from tplat_sim.rig_config import SceneError, fidelity_from
from tplat_sim.scene import load_scene

GENB = load_params("genb")
WELL_Q = np.array([-10.2e-3, -2.5e-3, 0.372])  # near the elastica robot's positive well


def test_strip_wrench_is_minus_the_gradient_of_its_strain_energy_and_k_is_its_jacobian() -> None:
    """At 80 steps along the strip (RK4 is not variational: at the default 20, Q and -dU/dq differ by 2e-5)."""
    strip = ElasticaStrip(GENB, segments=80)
    Q, K, state = strip.wrench(WELL_Q)
    steps = (1e-8, 1e-9, 1e-7)
    for j, d in enumerate(steps):
        e = np.zeros(3)
        e[j] = d
        dU = (strip.energy(WELL_Q + e, state) - strip.energy(WELL_Q - e, state)) / (2 * d)
        assert -dU == pytest.approx(Q[j], rel=1e-5, abs=1e-6 * np.abs(Q).max())
        dQ = (strip.wrench(WELL_Q + e, state)[0] - strip.wrench(WELL_Q - e, state)[0]) / (2 * d)
        np.testing.assert_allclose(K[:, j], dQ, rtol=1e-5, atol=1e-6 * np.abs(K[:, j]).max())
    # the plate is held by a compressed strip: it pushes the plate up, with the axial load of a buckled strip
    assert 0 < Q[1] < 4 * math.pi**2 * strip.const[0] / GENB.l_b**2


def test_strip_statics_are_the_discrete_elasticas_and_converge_in_segments() -> None:
    """Table B.2 as printed (EI x 1): the platform's 0-V well on the shooting strip against the energy-minimising
    N-segment strip of tplat_sim.elastica (N = 80: 36.300 deg), and 20 against 40 integration steps."""
    eb = ElasticaBackbone(GENB, 40)
    sol, z = eb.equilibrium(np.zeros(2), eb.initial_guess(np.array([-19e-3, -10e-3, math.radians(36.0)])))
    eb80 = ElasticaBackbone(GENB, 80)
    sol80, _z = eb80.equilibrium(np.zeros(2), refine(z, 40, 80))
    assert sol80.converged and sol80.stable
    wells = []
    for segments in (20, 40):
        w = ElasticaStrip(GENB, 1.0, segments).platform_equilibrium(np.zeros(2), sol80.q)
        assert w.converged and w.stable
        wells.append(w.q)
    # the discrete strip is second order in 1/N: N = 40 -> 80 moves it 4x what 80 -> infinity does
    richardson = sol80.q + (sol80.q - sol.q) / 3
    assert abs(math.degrees(wells[1][2] - richardson[2])) < 0.01
    assert abs(wells[1][0] - richardson[0]) < 5e-6
    assert abs(math.degrees(wells[1][2] - wells[0][2])) < 0.01  # 20 -> 40 steps: 0.005 deg


def test_elastica_robot_switches_where_its_bcm_twin_does() -> None:
    built, rec = elastica_robot(GENB)
    for v, v_bcm in zip(rec["switch_v"], rec["bcm_switch_v"], strict=True):
        assert abs(v - v_bcm) <= SWITCH_MATCH_V and v * v_bcm > 0
    assert all(abs(d) < 0.5e-3 for d in rec["l_cr_shift_m"])
    assert built.l_cr1 == pytest.approx(GENB.l_cr1 + rec["l_cr_shift_m"][0], abs=1e-15)
    # its wells are its own: the BCM's are deeper (the beam-model error of docs sec. 12)
    strip = ElasticaStrip(built)
    wells = strip.wells(np.zeros(2))
    assert len(wells) == 2
    assert [round(math.degrees(w.q[2]), 6) for w in wells] == pytest.approx(rec["wells_deg"], abs=1e-3)
    assert all(abs(e) > abs(a) for e, a in zip(rec["bcm_wells_deg"], rec["wells_deg"], strict=True))
    # past its switching voltage the positive well is gone
    pos = wells[-1]
    v, sign = abs(rec["switch_v"][1]), math.copysign(1.0, rec["switch_v"][1])
    past = strip.platform_equilibrium(dv_to_u(sign * (v + 100.0)), pos.q, pos.state)
    assert not (past.converged and past.stable and past.q[2] > 0 and abs(past.q[2] - pos.q[2]) < math.radians(8))


def test_backbone_is_a_checked_fidelity_switch() -> None:
    assert fidelity_from("realistic").backbone == "elastica"  # the realistic default (design notes sec. 12)
    assert fidelity_from({"level": "realistic", "backbone": "bcm"}).backbone == "bcm"
    assert fidelity_from("ideal").backbone == "bcm"  # the estimators' own model
    with pytest.raises(SceneError, match="backbone"):
        fidelity_from({"level": "realistic", "backbone": "timoshenko"})
    with pytest.raises(SceneError, match="elastica_ei_scale"):
        fidelity_from({"level": "realistic", "elastica_ei_scale": -1.0})


def _elastica(scene: str, duration: float):
    return load_scene(scene).with_fidelity({"level": "realistic", "backbone": "elastica"}).with_duration(duration)


def test_elastica_plant_rests_in_its_well_and_switches() -> None:
    sim = RigSimulator(_elastica("steps", 5.0), seed=0, plant_seed=1)
    rec = sim.plant_record["elastica"]
    assert sim.x[:3] == pytest.approx(rec["initial_well_q"], abs=1e-15)
    assert sim.plant_record["true_params_si"]["l_cr1"] == pytest.approx(sim.params.l_cr1)
    assert sim.p[14] == 0.0  # the generated model runs without the BCM's energy (4.12)
    # the strip statics' equilibrium at a held input is the plant's: 0.2 s there move it by rounding only
    u = np.array([1500.0**2, 5000.0])
    well = ElasticaStrip(sim.params).platform_equilibrium(u, sim.x[:3])
    assert well.converged and well.stable and abs(well.q[2] - sim.x[2]) > math.radians(0.5)
    n = 2000
    x, state = np.array([*well.q, 0.0, 0.0, 0.0]), well.state.copy()
    out = [np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))]
    r = advance_sampled(x, np.tile(u, (n, 1)), np.zeros((n, 3)), sim.p, 1e-4, MECHANICS_SUBSTEPS, STATE_SCALE,
                        np.empty((0, 4)), np.zeros((2, 2)), sim._L1, *out, sim._strip, state, sim._minv)  # fmt: skip
    assert r == 0 and np.abs(out[0][:, :3] - well.q).max() < 1e-12
    # the first step of `steps` (3 kV on DEA 1 at 3 s) switches the platform
    alpha = np.concatenate([b.truth["q"][:, 2] for b in (sim.step_blocks(1250, 20), sim.step_blocks(1250, 20))])
    assert alpha[0] > 0 and alpha[-1] < 0 and np.all(np.isfinite(alpha))


def test_elastica_plant_grid_converges_to_per_sample_steps() -> None:
    """The 0.5 ms grid with the strip linearised at each step's midpoint, against 100 us steps, through a switch."""
    sc = _elastica("steps", 4.5)
    fine, coarse = RigSimulator(sc, mechanics_substeps=1), RigSimulator(sc)
    qf = np.concatenate([fine.step_blocks(50, 20).truth["q"] for _ in range(45)])
    qc = np.concatenate([coarse.step_blocks(50, 20).truth["q"] for _ in range(45)])
    dq = np.abs(qf - qc)
    assert np.ptp(qf[:, 2]) > math.radians(10)  # it switched
    assert dq[:, 0].max() < 5e-6 and dq[:, 2].max() < 2e-4  # m, rad: the BCM grid's bounds (sec. 18)
    assert dq[:, 2].max() > 0


def test_elastica_plant_keeps_a_linearisation_only_while_it_holds() -> None:
    """Re-solving the strip only when a step's midpoint leaves RELINEARISE of the last linearisation point moves the
    trajectory by far less than the 0.5 ms grid does (through a switch), and solves it on fewer steps."""
    sc = _elastica("steps", 4.5)
    every, kept = RigSimulator(sc), RigSimulator(sc)
    every._strip[5:8] = 0.0  # re-solve on every step
    qe = np.concatenate([every.step_blocks(50, 20).truth["q"] for _ in range(45)])
    qk = np.concatenate([kept.step_blocks(50, 20).truth["q"] for _ in range(45)])
    dq = np.abs(qe - qk)
    assert np.ptp(qe[:, 2]) > math.radians(10)
    assert dq[:, 0].max() < 2e-7 and dq[:, 2].max() < 1e-5  # m, rad: 20x below the grid's bounds
    assert dq[:, 2].max() > 0


def test_energy_balance_of_the_elastica_plant_closes():
    """Sine, 10 s, the reference robot's elastica twin: electrical work = stored (with the strip's strain energy)
    + dissipated, to < 1 % (measured 1.2e-4), with hysteresis a real part of it."""
    from tplat_sim.analysis.energy import energy_balance
    from tplat_sim.plant import draw_plant
    from tplat_sim.rig_config import MismatchConfig

    fid = fidelity_from({"level": "realistic", "backbone": "elastica"})
    p, _ = draw_plant(GENB, MismatchConfig(), 1, fid)
    t = np.arange(100_000) * 1e-4
    r = energy_balance(p, 3000.0 * np.sin(2 * np.pi * 0.1 * t), backbone="elastica")
    assert r["alpha_range_deg"][0] < -5 < 5 < r["alpha_range_deg"][1]
    assert abs(r["residual_rel"]) < 0.01, r
    assert r["dissipated_by_hysteresis_j"] > 0.1 * r["electrical_work_j"] > 0


def test_a_raw_draw_on_the_elastica_takes_the_nominal_shifts_and_a_built_one_is_refitted():
    """--raw-draw skips assembly, so its elastica robot is not refitted (the nominal fit's l_cr shifts); the built
    robot is the twin whose switching voltages match its BCM model's, recorded with its BCM parameters."""
    from tplat_sim.elastica_plant import NOMINAL_L_CR_SHIFT
    from tplat_sim.plant import draw_plant
    from tplat_sim.rig_config import MismatchConfig

    ela = fidelity_from({"level": "realistic", "backbone": "elastica"})
    bcm = fidelity_from({"level": "realistic", "backbone": "bcm"})
    raw_bcm, _ = draw_plant(GENB, MismatchConfig(), 1, bcm, raw_draw=True)
    raw_ela, rec = draw_plant(GENB, MismatchConfig(), 1, ela, raw_draw=True)
    assert rec["elastica"]["refit"] is False
    assert raw_ela.l_cr1 == pytest.approx(raw_bcm.l_cr1 + NOMINAL_L_CR_SHIFT[0], abs=1e-15)
    built_bcm, _ = draw_plant(GENB, MismatchConfig(), 1, bcm)
    built_ela, rec = draw_plant(GENB, MismatchConfig(), 1, ela)
    assert rec["bcm_params_si"] == built_bcm.as_si_dict() and rec["true_params_si"] == built_ela.as_si_dict()
    assert built_ela.l_cr2 == pytest.approx(built_bcm.l_cr2 + rec["elastica"]["l_cr_shift_m"][1], abs=1e-15)


def test_a_study_accepts_an_elastica_robot_on_its_own_statics():
    """The studies' acceptance (analysis.control_study.accepted) takes the strip's wells, not its BCM model's."""
    from tplat_sim.analysis.control_study import accepted
    from tplat_sim.analysis.robot_study import rig_name

    fid = {"level": "realistic", "backbone": "elastica"}
    assert accepted(1, fid) == (True, "")
    assert rig_name(fid) == "realistic (elastica)" and rig_name("ideal") == "ideal"


def test_rig_tables_lays_out_an_augmented_column_and_refuses_bad_states():
    import subprocess
    import sys

    from tplat_sim.analysis.rig_tables import THESIS, format_tables

    cell = {"q_x_mm": 0.3, "q_y_mm": 0.2, "alpha_deg": 0.25, "diverged": False}
    res = {"ideal": {"sine": {"EKF2": cell, "EKF3": cell, "Model": cell}},
           "realistic": {"sine": {"EKF2": cell, "EKF2+moment": {**cell, "diverged": True}, "EKF3": cell, "Model": cell}},
           "thesis_real_rig": THESIS, "backbone": "elastica", "augment": ["moment"]}  # fmt: skip
    lines = format_tables(res).splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("realistic rig, elastica backbone"))
    assert lines[head + 1].split() == ["scene", "EKF2", "EKF2+moment", "EKF3", "Model"]
    assert lines[head + 2].count("/") == 8 and "(div)" in lines[head + 2]
    ideal_head = next(i for i, line in enumerate(lines) if line.startswith("ideal rig"))
    assert lines[ideal_head + 1].split() == ["scene", "EKF2", "EKF3", "Model"]
    bad = subprocess.run([sys.executable, "-m", "tplat_sim.cli", "analyze", "rig-tables", "--augment", "spring"],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "--augment: " in bad.stderr and "Traceback" not in bad.stderr

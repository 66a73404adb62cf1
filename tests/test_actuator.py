"""Actuator-level self-sensing (sec. 5.1.1): RLS (5.3)-(5.4), length maps (5.10), robustness, replay."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tplat_sensing.calibration import REFERENCES, Calibration, CalibrationError
from tplat_sensing.estimators import capacitance_rls as rls
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.length_map import CalibratedLengthMap, PhysicsLengthMap, fit_length_map
from tplat_sensing.replay import evaluate_lengths, load_bag, replay_lengths, run_actuator_stage
from tplat_sim.offline import simulate_to_bag
from tplat_sim.scene import load_scene, scene_from_mapping

BAGS = Path(__file__).parents[1] / "bags"
TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


@pytest.fixture(scope="module")
def steps_bag(ideal_bags):
    return load_bag(ideal_bags / "steps")


@pytest.fixture(scope="module")
def lmap(genb, ideal_calibration):
    return ideal_calibration.length_map_for(genb)


def test_kernel_equals_per_sample_reference(steps_bag):
    """The numba block kernel and the plain per-sample loop give the same outputs, NaNs and gaps included."""
    cfg = rls.RlsConfig()
    par = cfg.params_vector()
    v = steps_bag.voltage[0, :40_000].copy()
    i = steps_bag.current[0, :40_000].copy()
    v[5000:5050] = np.nan
    i[9000] = np.inf
    s_ref, s_jit = rls.initial_state(cfg), rls.initial_state(cfg)
    outs_ref, outs_jit = [], []
    for k in range(0, len(v), 997):  # odd chunk lengths
        if k == 20_000 - 20_000 % 997:
            rls.mark_gap(s_ref)
            rls.mark_gap(s_jit)
        outs_ref.append(rls.rls_reference(s_ref, v[k : k + 997], i[k : k + 997], k, par))
        outs_jit.append(rls.rls_block(s_jit, v[k : k + 997], i[k : k + 997], k, par))
    a, b = np.vstack(outs_ref), np.vstack(outs_jit)
    assert a.shape == b.shape == (4000, rls.OUT_SIZE)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(s_ref, s_jit)


def test_offline_chunks_equal_node_blocks(steps_bag, lmap, ideal_bags):
    """Replay (runs of blocks in one call) and the node (one block per call) give identical estimates."""
    data = load_bag(ideal_bags / "steps")
    data.voltage = data.voltage[:, :20_000]
    data.current = data.current[:, :20_000]
    data.sequence, data.block_stamp, data.status = data.sequence[:1000], data.block_stamp[:1000], data.status[:1000]
    a, _ = run_actuator_stage(data, ActuatorEstimator(lmap), chunked=True)
    b, _ = run_actuator_stage(data, ActuatorEstimator(lmap), chunked=False)
    np.testing.assert_array_equal(a.capacitance, b.capacitance)
    np.testing.assert_array_equal(a.length, b.length)
    np.testing.assert_array_equal(a.stamp_ns, b.stamp_ns)


def test_resistance_and_capacitance_converge(steps_bag, lmap):
    out, _ = run_actuator_stage(steps_bag, ActuatorEstimator(lmap))
    ev = evaluate_lengths(steps_bag, out)
    assert max(ev["capacitance_rms_rel"]) < 0.002  # issue target: 0.2 % RMS in steady phases
    late = out.stamp_ns > out.stamp_ns[0] + 10**9
    assert np.median(out.resistance[late], axis=0) == pytest.approx([2000.0, 2000.0], rel=0.01)
    assert ev["nan_outputs"] == 0


@pytest.mark.parametrize("scene", ["sine", "modulated_sine", "steps", "stairs", "manual_pushing"])
def test_reference_bag_accuracy(scene, ideal_bags):
    """Issue targets on each reference bag of the ideal rig: length < 0.05 mm RMS (calibrated), C < 0.2 % RMS
    (steady); replay picks the ideal reference calibration from the bag's recorded fidelity."""
    res = replay_lengths(ideal_bags / scene)
    assert res["calibration"].endswith(REFERENCES["ideal"])
    assert max(res["length_rms_mm"]) < 0.05, res
    assert max(res["capacitance_rms_rel"]) < 0.002, res
    assert res["nan_outputs"] == 0 and res["lost_blocks"] == 0
    if scene != "manual_pushing":  # with voltage, the uncalibrated map is much worse (C depends on v)
        assert min(res["physics_map_length_rms_mm"]) > 3 * max(res["length_rms_mm"])


@pytest.fixture(scope="module")
def injection_gap_bag(tmp_path_factory):
    """The sine scene with the injection switched off from 5 s to 15 s."""
    sc = load_scene("sine")
    raw = {**sc.raw, "duration": 17.0, "amplifier": {"injection_off": [[5.0, 15.0]]}, "fidelity": "ideal"}
    out = tmp_path_factory.mktemp("inj") / "injection_off"
    simulate_to_bag(scene_from_mapping(raw), out, seed=2)
    return load_bag(out)


def test_injection_off_holds_and_recovers(injection_gap_bag, lmap):
    data = injection_gap_bag
    out, _ = run_actuator_stage(data, ActuatorEstimator(lmap))
    t = (out.stamp_ns - data.block_stamp[0]) / 1e9
    assert np.all(np.isfinite(out.capacitance)) and np.all(np.isfinite(out.length))
    off = (t > 5.01) & (t < 15.0)
    assert np.all(out.health[off] & rls.HEALTH_LOW_EXCITATION)
    held = out.capacitance[off]
    assert np.ptp(held, axis=0).max() == 0.0  # frozen: no windup, no drift
    assert np.max(out.covariance_trace[off]) <= rls.RlsConfig().p_max
    c_true = np.column_stack(
        [np.interp(out.stamp_ns, data.truth_stamp, data.truth["capacitance"][:, j]) for j in range(2)]
    )
    rel = np.abs(out.capacitance - c_true) / c_true
    # back within 0.1 % in under 50 ms: the RMS error over 10 ms windows (single outputs carry
    # ~0.08 % RMS noise, so "within 0.1 %" is read as RMS) drops below 0.1 % before t_on + 50 ms ...
    k_on = np.flatnonzero(t >= 15.0)[0]
    window_rms = np.array([np.sqrt(np.mean(rel[k : k + 10] ** 2, axis=0)).max() for k in range(k_on, k_on + 60)])
    assert np.argmax(window_rms < 1e-3) < 40  # window start before +40 ms, so it ends before +50 ms
    # ... and stays there; outputs flagged healthy right after the restart are settled too
    after = (t >= 15.05) & (t < 15.5)
    assert np.sqrt(np.mean(rel[after] ** 2, axis=0)).max() < 1e-3
    healthy_after = (t >= 15.0) & (t < 15.05) & (out.health == 0).all(axis=1)
    assert np.max(rel[healthy_after], initial=0.0) < 3e-3
    assert np.all(out.health[(t >= 15.0) & (t < 15.015)] & rls.HEALTH_CONVERGING)


def test_nan_burst_and_lost_block(steps_bag, lmap, ideal_bags):
    data = load_bag(ideal_bags / "steps")
    n = data.samples_per_block
    data.voltage[0, 30_000:30_300] = np.nan  # 30 ms of NaN on DEA 1
    data.current[1, 40_000:40_003] = np.nan
    drop = 2600  # one lost block
    keep = np.ones(len(data.sequence), bool)
    keep[drop] = False
    cols = np.repeat(keep, n)
    data.voltage, data.current = data.voltage[:, cols], data.current[:, cols]
    data.sequence, data.block_stamp, data.status = data.sequence[keep], data.block_stamp[keep], data.status[keep]
    for chunked in (True, False):
        out, _ = run_actuator_stage(data, ActuatorEstimator(lmap), chunked=chunked)
        assert np.all(np.isfinite(out.capacitance)) and np.all(np.isfinite(out.length))
        assert out.lost_blocks == 1
        assert int(out.skipped.sum()) == 303
        assert np.any(out.health[:, 0] & rls.HEALTH_INVALID_SAMPLES) and np.any(out.health & rls.HEALTH_GAP)
        ev = evaluate_lengths(data, out)
        assert max(ev["capacitance_rms_rel"]) < 0.002


def test_voltage_step_does_not_bias_capacitance(steps_bag, lmap):
    """0 -> 3 kV on DEA 1 at t = 3 s: 5 ms after the step onset C is within 0.5 % of the truth."""
    data = steps_bag
    out, _ = run_actuator_stage(data, ActuatorEstimator(lmap))
    t = (out.stamp_ns - data.block_stamp[0]) / 1e9
    c_true = np.interp(out.stamp_ns, data.truth_stamp, data.truth["capacitance"][:, 0])
    rel = np.abs(out.capacitance[:, 0] - c_true) / c_true
    window = (t >= 3.005) & (t < 3.5)
    assert np.max(rel[window]) < 5e-3


def test_length_map_fit_recovers_coefficients(genb):
    rng = np.random.default_rng(0)
    c_ref = (genb.dea_c0(0), genb.dea_c0(1))
    true = CalibratedLengthMap(
        rng.normal(size=(2, 2, 4)) * 1e-3 + np.array([[[0, 0, 0, 0], [0.0256, 0, 0, 0]]] * 2), c_ref
    )
    cap = (1.3 + 0.5 * rng.random((500, 2))) * np.array(c_ref)
    volt = 3000 * rng.random((500, 2))
    fit = fit_length_map(cap, volt, true(cap, volt), c_ref, form="free")
    np.testing.assert_allclose(fit.coefficients, true.coefficients, atol=1e-12)
    back = CalibratedLengthMap.from_dict(fit.as_dict())
    np.testing.assert_allclose(back(cap, volt), true(cap, volt), atol=1e-15)
    phys = PhysicsLengthMap.from_params(genb)
    assert phys(np.array([[c_ref[0], c_ref[1]]]), np.zeros((1, 2)))[0] == pytest.approx(genb.L_1)


def _parasitic_truth(c_ref, c_p=(0.03, 0.02)):
    """l_j = (C_j / C_ref - c_p) g_j(v), g_j a cubic: the physics the parasitic form assumes."""
    a = np.array([[0.0265, -0.0012, 0.0004, -0.0001], [0.0250, -0.0010, 0.0003, 0.0001]])
    co = np.zeros((2, 2, 4))
    for j in range(2):
        co[j, 1], co[j, 0] = a[j], -c_p[j] * a[j]
    return CalibratedLengthMap(co, c_ref)


def test_parasitic_form_recovers_the_parasitic_capacitance(genb):
    c_ref = (genb.dea_c0(0), genb.dea_c0(1))
    true = _parasitic_truth(c_ref)
    rng = np.random.default_rng(1)
    cap = (1.3 + 0.5 * rng.random((800, 2))) * np.array(c_ref)
    volt = 3000 * rng.random((800, 2))
    fit = fit_length_map(cap, volt, true(cap, volt), c_ref)  # the default form
    assert fit.info["form"] == "parasitic"
    np.testing.assert_allclose(fit.info["parasitic_c_over_c_ref"], [0.03, 0.02], atol=1e-7)
    np.testing.assert_allclose(fit(cap, volt), true(cap, volt), atol=1e-9)
    assert len(fit.info["identifiability_with_prior"]) == 2 and len(fit.info["identifiability"]) == 2


def test_parasitic_form_extrapolates_where_the_free_form_cannot(genb):
    """Calibration data in which each DEA's voltage and length move together (the sine scene: high
    voltage only on a long DEA); then high voltage on a short DEA (a step from the other well).
    The free fit of (5.10) trades its pure-voltage terms against C there; the parasitic form does not."""
    c_ref = (genb.dea_c0(0), genb.dea_c0(1))
    true = _parasitic_truth(c_ref)
    rng = np.random.default_rng(2)
    volt = 3000 * rng.random((3000, 2))
    cap = (1.35 + 0.3 * (volt / 3000) ** 1.5 + 0.003 * rng.standard_normal((3000, 2))) * np.array(c_ref)
    lengths = true(cap, volt) + 4e-5 * rng.standard_normal((3000, 2))  # 0.04 mm, the camera targets' scatter
    free = fit_length_map(cap, volt, lengths, c_ref, form="free")
    parasitic = fit_length_map(cap, volt, lengths, c_ref)
    assert max(free.info["identifiability"][j]["condition_number"] for j in range(2)) > 1e4
    short_high = (np.full((50, 2), 1.35) * np.array(c_ref), np.full((50, 2), 3000.0))  # a short DEA at 3 kV
    err_free = np.abs(free(*short_high) - true(*short_high)).max()
    err_parasitic = np.abs(parasitic(*short_high) - true(*short_high)).max()
    assert err_parasitic < 5e-5 and err_free > 5 * err_parasitic, (err_free, err_parasitic)  # 0.03 vs 0.41 mm
    with pytest.raises(ValueError, match="form 'cubic' unknown"):
        fit_length_map(cap, volt, lengths, c_ref, form="cubic")
    # lengths that do not depend on C at all: the parasitic form cannot explain them, its c_p runs to the
    # search bound (which calibrate all refuses: calibration.refusal_reasons)
    from tplat_sensing.estimators.length_map import PARASITIC_BOUND

    odd = fit_length_map(cap, volt, 0.03 + 0.002 * volt / 3000, c_ref)
    assert max(abs(v) for v in odd.info["parasitic_c_over_c_ref"]) >= 0.99 * PARASITIC_BOUND


def test_bad_calibration_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: something_else\n")
    with pytest.raises(CalibrationError, match="not a tplat calibration"):
        Calibration.load(bad)
    with pytest.raises(CalibrationError, match="no such calibration file"):
        Calibration.load(tmp_path / "missing.yaml")
    with pytest.raises(ValueError, match="p must be 2 x 4"):
        CalibratedLengthMap.from_dict({"dea1": {"c_ref": 1e-9, "p": [[1, 2]]}, "dea2": {"c_ref": 1e-9, "p": [[1, 2]]}})


def test_replay_json_contract():
    proc = subprocess.run(
        [*TPLAT, "replay", str(BAGS / "stairs"), "--stage", "lengths", "--json"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    for key in ("length_rms_mm", "capacitance_rms_rel", "real_time_factor"):
        assert key in d
    assert len(d["length_rms_mm"]) == 2 and len(d["capacitance_rms_rel"]) == 2 and d["real_time_factor"] > 0


def test_calibrate_lengths_cli_keeps_other_stages(tmp_path, ideal_bags, ideal_calibration):
    out = tmp_path / "cal.yaml"
    kin = {"offsets_m": {"a_1": 0.005}, "fit": {"note": "kept"}}
    out.write_text(yaml.safe_dump({"kind": "tplat_calibration", "version": 1, "params": "genb", "kinematics": kin}))
    proc = subprocess.run(
        [*TPLAT, "calibrate", "lengths", str(ideal_bags / "sine"), "-o", str(out), "--force"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    doc = yaml.safe_load(out.read_text())
    assert doc["kinematics"] == kin and "length_map" in doc
    committed = ideal_calibration  # fitted on the same bag by calibrate all (which kept the nominal l_cr)
    np.testing.assert_allclose(doc["length_map"]["dea1"]["p"], committed.length_map.coefficients[0], rtol=1e-9)
    proc = subprocess.run(
        [*TPLAT, "replay", str(BAGS / "sine"), "--calib", str(tmp_path / "nope.yaml")], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "no such calibration file" in proc.stderr

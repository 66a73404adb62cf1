"""Simulated rig: physical RC circuit, amplifier, ADC, determinism, skipping, commands, integrator."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from tplat_sensing.models.equilibria import full_critical_points
from tplat_sensing.models.stiff import STATE_SCALE, advance
from tplat_sim.mechanics import simulate, voltage_step
from tplat_sim.plant import (
    STATUS_CLAMPED,
    STATUS_INJECTION_OFF,
    STATUS_REJECTED,
    STATUS_SATURATED,
    STATUS_STALE_COMMAND,
    MismatchConfig,
    RigSimulator,
    draw_plant,
    rc_block,
)
from tplat_sim.scene import SceneError, load_scene, scene_from_mapping


def short(name: str, duration: float = 1.0, **changes):
    sc = load_scene(name)
    raw = {**sc.raw, "duration": duration, **changes}
    return scene_from_mapping(raw)


def run(sim: RigSimulator, block: int = 20, live: bool = False):
    blocks = []
    while not sim.done:
        blocks.append(sim.step(block, live=live))
    return blocks


@pytest.mark.parametrize("leak", [None, 5e6])
def test_rc_circuit_matches_analytic_sine_response(leak):
    """Exact per-sample solution vs the transfer function Y(s) of Fig. 5.2 at 1 kHz, fixed C."""
    fs, f, amp, C, R = 10_000.0, 1000.0, 100.0, 1.7e-9, 2000.0
    n = 2000
    ts = 1 / fs
    k = np.arange(n)
    phase0 = 2 * math.pi * (((k - 1) * ts * f) % 1.0)
    v_a, i_s = np.empty(n), np.empty(n)
    g_l = 0.0 if leak is None else 1 / leak
    rc_block(
        0.0,
        np.zeros(n),
        np.full(n, amp),
        phase0,
        2 * math.pi * f,
        np.full(n, C),
        np.zeros(n),
        np.full(n, R),
        g_l,
        ts,
        0.0,
        v_a,
        i_s,
    )
    w = 2 * math.pi * f
    s = 1j * w
    Y = (s * C + g_l) / (s * C * R + R * g_l + 1)  # (5.1); (5.2) for g_l = 0
    t = k * ts
    expected = np.imag(amp * Y * np.exp(1j * w * t))  # steady state of i for v = amp sin(w t)
    sel = slice(200, None)  # after the (3.4 us) transient, long gone
    err = np.max(np.abs(i_s[sel] - expected[sel])) / (amp * abs(Y))
    assert err < 1e-3
    assert np.max(np.abs(i_s)) == pytest.approx(amp * abs(Y), rel=1e-3)
    assert amp * abs(Y) == pytest.approx(2 * math.pi * f * C * amp, rel=1e-3 if leak is None else 2e-3)


def test_injection_current_amplitude_in_a_scene():
    """In a quiet phase the 1 kHz current amplitude is about 2 pi f_e C 100 V with the true C."""
    sim = RigSimulator(short("manual_pushing", 0.2, outputs=["amplifier", "ground_truth"]), seed=1)
    blocks = run(sim, 100)
    i1 = np.concatenate([b.current[0] for b in blocks]).astype(float)
    c1 = np.concatenate([b.truth["capacitance"][:, 0] for b in blocks]).mean()
    t = np.arange(len(i1)) / 1e4
    X = np.column_stack([np.sin(2 * np.pi * 1e3 * t), np.cos(2 * np.pi * 1e3 * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(X, i1, rcond=None)
    amp = math.hypot(coef[0], coef[1])
    assert amp == pytest.approx(2 * math.pi * 1e3 * c1 * 100.0, rel=0.01)


def test_deterministic_and_block_size_independent():
    sc = short("steps", 0.6)
    a = run(RigSimulator(sc, seed=5), 20)
    b = run(RigSimulator(sc, seed=5), 333)
    c = run(RigSimulator(sc, seed=6), 20)
    va = np.concatenate([x.voltage for x in a], axis=1)
    vb = np.concatenate([x.voltage for x in b], axis=1)
    vc = np.concatenate([x.voltage for x in c], axis=1)
    assert np.array_equal(va, vb)
    assert not np.array_equal(va, vc)
    assert np.array_equal(np.concatenate([x.camera["q"] for x in a]), np.concatenate([x.camera["q"] for x in b]))
    qa = np.concatenate([x.truth["q"] for x in a])
    qc = np.concatenate([x.truth["q"] for x in c])
    assert np.array_equal(qa, qc)  # the noise seed does not change the plant


def test_plant_seed_draws_a_different_robot(genb):
    p1, rec1 = draw_plant(genb, MismatchConfig(), 1)
    p1b, _ = draw_plant(genb, MismatchConfig(), 1)
    p2, _ = draw_plant(genb, MismatchConfig(), 2)
    assert p1 == p1b and p1 != p2
    assert abs(p1.C_1h[0] / genb.C_1h[0] - 1) <= 0.05 and abs(p1.a_1 - genb.a_1) <= 0.2e-3
    assert abs(p1.d_y / genb.d_y - 1) <= 0.10
    assert rec1["plant_seed"] == 1 and rec1["true_params_si"]["C_1h"] == list(p1.C_1h)


def test_only_what_the_scene_needs_is_computed():
    mech_only = RigSimulator(short("sine", 0.1, outputs=["ground_truth"]))
    blocks = run(mech_only)
    assert blocks[0].voltage is None and len(blocks[0].camera_t) == 0
    assert mech_only.calls["electrical"] == 0 and mech_only.calls["camera"] == 0
    assert mech_only.calls["disturbance"] == 0 and mech_only.calls["mechanics"] == len(blocks)
    pushed = RigSimulator(short("manual_pushing", 0.1))
    run(pushed)
    assert pushed.calls["disturbance"] > 0 and pushed.calls["electrical"] > 0 and pushed.calls["camera"] > 0


def test_amplifier_clamps_slews_and_flags():
    sc = short(
        "sine",
        0.3,
        program={"dea1": {"type": "constant", "value": 5000.0}, "dea2": {"type": "constant", "value": -50.0}},
        outputs=["amplifier", "ground_truth"],
    )
    sim = RigSimulator(sc)
    blocks = run(sim, 100)
    assert all(b.status[0] & STATUS_CLAMPED and b.status[1] & STATUS_CLAMPED for b in blocks)
    v_act = np.concatenate([b.truth["actuation_voltage"] for b in blocks])
    assert v_act[:, 0].max() <= 3000.0 + 1e-9 and v_act[-1, 0] == pytest.approx(3000.0, rel=1e-3)
    assert np.min(v_act[:, 1]) >= 0.0
    dv = np.diff(v_act[:, 0]) * 1e3  # truth at 1 kHz -> V/s
    assert np.max(dv) <= sim.amp.slew_rate * 1.0001


def test_live_commands_validated():
    sim = RigSimulator(short("sine", 1.0, outputs=["amplifier", "ground_truth"]))
    assert sim.set_command((float("nan"), 100.0), 0.0) == STATUS_REJECTED
    b = sim.step(20, live=True)
    assert b.status[0] & STATUS_REJECTED
    assert sim.set_command((4000.0, 1000.0), sim.time) == STATUS_CLAMPED
    for _ in range(60):  # a controller re-sending its command every 5 ms
        sim.set_command((4000.0, 1000.0), sim.time)
        b = sim.step(50, live=True)
    assert b.truth["actuation_voltage"][-1] == pytest.approx([3000.0, 1000.0], rel=1e-3)
    for _ in range(40):  # no new command for > 0.25 s: stale, ramps to 0 V
        b = sim.step(100, live=True)
    assert b.status[0] & STATUS_STALE_COMMAND
    assert b.truth["actuation_voltage"][-1] == pytest.approx([0.0, 0.0], abs=1.0)


def test_adc_quantization_and_saturation():
    sim = RigSimulator(short("manual_pushing", 0.05, amplifier={"injection_amplitude": 100.0}))
    b = sim.step(200)
    lsb_v = 2 * 3300.0 / 2**16
    codes = b.voltage.astype(float) / lsb_v
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-3)
    loud = RigSimulator(short("manual_pushing", 0.05, amplifier={"injection_amplitude": 1000.0}))
    assert loud.step(200).status[0] & STATUS_SATURATED  # 1 kV at 1 kHz into ~1.7 nF exceeds 5 mA


def test_injection_off_interval_flagged():
    sim = RigSimulator(short("manual_pushing", 0.1, amplifier={"injection_off": [[0.02, 0.06]]}))
    blocks = run(sim, 100)
    flags = [bool(b.status[0] & STATUS_INJECTION_OFF) for b in blocks]
    assert flags == [False, False, True, True, True, True, False, False, False, False]


def test_sdirk_plant_matches_tight_radau(genb):
    """The rig's fixed-step L-stable SDIRK3 at 100 us vs scipy Radau at rtol 1e-10 over a well switch."""
    p = genb.to_vector()
    well = [e for e in full_critical_points(genb, 0.0) if e.stable][-1]
    x0 = np.r_[well.q, 0.0, 0.0, 0.0]
    n, h = 25_000, 1e-4
    u = np.tile([3000.0**2, 0.0], (n, 1))
    states, lens, rates = np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2))
    x = x0.copy()
    assert advance(x, u, np.zeros((n, 3)), p, h, STATE_SCALE, states, lens, rates) == 0
    t = np.r_[0.0, (np.arange(n) + 1) * h]
    tr = simulate(genb, x0, t, voltage_step(0.0, (0.0, 0.0), (3000.0, 0.0)), rtol=1e-10)
    assert np.max(np.abs(np.degrees(states[:, 2] - tr.x[1:, 2]))) < 1e-3
    assert np.max(np.abs(states[:, 0] - tr.x[1:, 0])) < 1e-6


def test_bad_scenes_give_clear_errors(tmp_path):
    with pytest.raises(SceneError, match="neither a built-in scene"):
        load_scene("no_such_scene")
    with pytest.raises(SceneError, match="missing 'duration'"):
        scene_from_mapping({"name": "x", "program": {}})
    with pytest.raises(SceneError, match="program type 'saw' unknown"):
        scene_from_mapping({"name": "x", "duration": 1, "program": {"dv": {"type": "saw"}}})
    with pytest.raises(SceneError, match="outputs: unknown"):
        scene_from_mapping({"name": "x", "duration": 1, "program": {}, "outputs": ["lidar"]})
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(SceneError, match="not valid YAML"):
        load_scene(bad)
    with pytest.raises(SceneError, match="amplifier: unknown key"):
        RigSimulator(short("sine", 0.1, amplifier={"volume": 11}))


def test_builtin_scenes_switch_wells_as_documented():
    """Each voltage scene moves the platform across both wells; pushing does it without voltage. The default rig's
    reference robot (elastica backbone) has its 0-V wells at -9.8 / +15.9 deg (design notes sec. 12)."""
    for name in ("sine", "modulated_sine", "steps", "stairs", "manual_pushing"):
        sim = RigSimulator(short(name, load_scene(name).duration, outputs=["ground_truth"]))
        alpha = np.degrees(np.concatenate([b.truth["q"][:, 2] for b in run(sim, 500)]))
        assert alpha.min() < -8 and alpha.max() > 12, name


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"amplifier": {"v_max": 10000}}, r"amplifier.v_max: 10000 is outside \(0, 3000\]"),
        ({"amplifier": {"v_max": float("inf")}}, "amplifier.v_max: inf is outside"),
        ({"amplifier": {"slew_rate": float("nan")}}, "amplifier.slew_rate: nan is outside"),
        ({"amplifier": {"bandwidth_hz": float("nan")}}, "amplifier.bandwidth_hz: nan is outside"),
        ({"amplifier": {"bandwidth_hz": 20000}}, r"bandwidth_hz: 20000 is outside \(0, 5000\]"),
        ({"amplifier": {"v_min": "low"}}, "amplifier.v_min: expected a number"),
        ({"adc": {"sample_rate": 0}}, "adc.sample_rate: must be 10000 Hz"),
        ({"camera": {"drop_probability": 1.5}}, "camera.drop_probability"),
        ({"mismatch": {"yeoh_rel": -0.1}}, "mismatch.yeoh_rel"),
        ({"electrical": {"series_resistance": [0, 2000]}}, r"series_resistance\[0\]"),
        (
            {"disturbances": [{"type": "push", "start": 0.1, "duration": 0.1, "force_x": 1e6}]},
            r"disturbances\[0\].force_x: 1e\+06 is outside \[-2, 2\]",
        ),  # fmt: skip
        ({"disturbances": [{"type": "push", "start": 0.1, "duration": 0.1, "force_x": float("nan")}]}, "force_x: nan"),
        ({"program": {"dv": {"type": "constant", "value": "lots"}}}, "program constant: value: expected a number"),
        ({"program": {"dea1": {"type": "sine", "amplitude": 100, "frequency": float("nan")}}}, "frequency: nan"),
        (
            {"program": {"dv": {"type": "constant", "value": 1}, "dea1": {"type": "constant", "value": 1}}},
            "takes either 'dv' or 'dea1'/'dea2'",
        ),  # fmt: skip
        ({"program": {"dea3": {"type": "constant", "value": 1}}}, r"unknown: dea3"),
        ({"program": {"sequence": []}}, "expected a non-empty list of segments"),
        ({"program": {"sequence": [{"dv": {"type": "constant", "value": 1}}]}}, r"sequence\[0\]: a segment is"),
        (
            {"program": {"sequence": [{"duration": 0, "dv": {"type": "constant", "value": 1}}]}},
            r"sequence\[0\].duration: 0 is outside",
        ),  # fmt: skip
        (
            {
                "program": {
                    "sequence": [
                        {"duration": 1, "dv": {"type": "constant", "value": 1}},
                        {"duration": 1, "dv": {"type": "sine", "amplitude": 1}},
                    ]
                }
            },
            r"sequence\[1\].dv: program sine: missing frequency",
        ),  # fmt: skip
    ],
)
def test_no_scene_can_lift_the_hardware_limits_or_pass_a_non_number(changes, message):
    """The amplifier's 0..3 kV and the sanity bounds are constants of the rig; checked when the scene loads."""
    with pytest.raises(SceneError, match=message):
        short("sine", 0.1, **changes)


def test_a_sequence_runs_its_segments_one_after_the_other_each_on_its_own_clock():
    """``program: {sequence: ...}``: segment k's program at t - (its start); dv by (4.29); 0 V after the last."""
    raw = {**load_scene("sine").raw, "duration": 12.0, "program": {"sequence": [
        {"duration": 4.0, "dv": {"type": "sine", "amplitude": 3000.0, "frequency": 0.25}},
        {"duration": 3.0, "dea1": {"type": "ramp", "times": [0, 3], "values": [0, 1500]}},
        {"duration": 2.0, "dv": {"type": "steps", "times": [0, 1], "values": [-2000, 1000]}}]}}  # fmt: skip
    scene = scene_from_mapping(raw)
    t = np.array([0.5, 2.5, 4.0, 5.5, 7.0, 7.5, 8.5, 9.0, 11.0])
    dv = 3000.0 * np.sin(2 * np.pi * 0.25 * t[:2])
    expect = np.array([[max(dv[0], 0), max(-dv[0], 0)], [max(dv[1], 0), max(-dv[1], 0)], [0, 0], [750, 0],
                       [0, 2000], [0, 2000], [1000, 0], [0, 0], [0, 0]])  # fmt: skip
    np.testing.assert_allclose(scene.voltages(t), expect, atol=1e-9)
    cal = load_scene("calibration")  # the documented calibration experiment is one
    v = cal.voltages(np.array([22.0, 27.0, 37.0, 41.0, 47.0]))
    assert v[0].tolist() == [3000.0, 0.0] and v[1].tolist() == [0.0, 3000.0] and v[2].tolist() == [0.0, 2000.0]
    assert np.all(v[3:] > 0), "both DEAs driven at once in the last segment"


def test_bad_scene_leaves_no_partial_bag(tmp_path):
    bad = tmp_path / "bad.yaml"
    raw = {**load_scene("sine").raw, "program": {"dv": {"type": "constant", "value": "lots"}}}
    bad.write_text(yaml.safe_dump(raw))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "tplat_sim.cli", "sim", str(bad), "--out", str(out)],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and "value: expected a number" in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]

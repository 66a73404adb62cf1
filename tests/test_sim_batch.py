"""The simulator's batch path: bulk CDR encoding, whole batches of blocks, the bag it writes, the mechanics grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tplat_sensing.bag import cdr
from tplat_sensing.models.stiff import STATE_SCALE, advance
from tplat_sim.offline import simulate_per_block, simulate_to_bag
from tplat_sim.outputs import batch_messages, block_messages
from tplat_sim.plant import RigSimulator
from tplat_sim.scene import load_scene

FIXED = ["tplat_msgs/msg/AmplifierBlock", "tplat_msgs/msg/PlantState", "tplat_msgs/msg/TrackedLengths",
         "geometry_msgs/msg/PoseWithCovarianceStamped", "tplat_msgs/msg/VoltageCommand", "tplat_msgs/msg/DeaEstimate",
         "tplat_msgs/msg/EstimatorHealth"]  # fmt: skip


def _random_fields(msgtype: str, n: int, rng: np.random.Generator) -> dict:
    fields = {}
    for name, kind in cdr.TYPES[msgtype]:
        if kind == "header":
            fields[name] = rng.integers(0, 2**31 * 10**9, n)
        elif kind in ("u64", "u32"):
            fields[name] = rng.integers(0, 2**31, n)
        elif kind == "f64":
            fields[name] = rng.normal(size=n)
        elif kind.startswith("f64["):
            fields[name] = rng.normal(size=(n, int(kind[4:-1])))
        elif kind.startswith("u32[") and kind != "u32[]":
            fields[name] = rng.integers(0, 2**32, (n, int(kind[4:-1])))
        elif kind == "f32[]":
            fields[name] = rng.normal(size=(n, 6)).astype(np.float32)
        elif kind == "u32[]":
            fields[name] = rng.integers(0, 2**32, (n, 3))
    return fields


@pytest.mark.parametrize("msgtype", FIXED)
@pytest.mark.parametrize("frame_id", ["", "a", "base_link", "ns1/base_link"])
def test_encode_many_equals_encode(msgtype: str, frame_id: str) -> None:
    rng = np.random.default_rng(len(frame_id))
    n = 5
    fields = _random_fields(msgtype, n, rng)
    rows = cdr.encode_many(msgtype, n, fields, frame_id)
    for i in range(n):
        msg = {k: (v[i] if k != "header" else {"stamp_ns": int(v[i]), "frame_id": frame_id}) for k, v in fields.items()}
        assert rows[i].tobytes() == cdr.encode(msgtype, msg)


FIXED_WITH_STRINGS = [t for t, layout in cdr.TYPES.items() if not any(k.endswith("[]") for _n, k in layout)]


@pytest.mark.parametrize("msgtype", FIXED_WITH_STRINGS)
@pytest.mark.parametrize("frame_id", ["", "a", "ns1/base_link"])
def test_fixed_encoder_equals_encode(msgtype: str, frame_id: str) -> None:
    rng = np.random.default_rng(len(frame_id) + len(msgtype))
    strings = {n: "x" * (len(n) % 5) + n[:3] for n, k in cdr.TYPES[msgtype] if k == "string"}
    enc = cdr.FixedEncoder(msgtype, frame_id, strings)
    for _ in range(4):
        msg: dict = {}
        for name, kind in cdr.TYPES[msgtype]:
            if kind == "header":
                msg[name] = {"stamp_ns": int(rng.integers(0, 2**31 * 10**9)), "frame_id": frame_id}
            elif kind == "string":
                msg[name] = strings[name]
            elif kind == "bool":
                msg[name] = bool(rng.integers(0, 2))
            elif kind in ("u64", "u32"):
                msg[name] = int(rng.integers(0, 2**31))
            elif kind == "i32":
                msg[name] = int(rng.integers(-(2**31), 2**31))
            elif kind == "f64":
                msg[name] = float(rng.normal())
            elif kind.startswith("f64["):
                msg[name] = rng.normal(size=int(kind[4:-1]))
            else:
                msg[name] = rng.integers(0, 2**32, int(kind[4:-1]))
        assert enc.encode(msg) == cdr.encode(msgtype, msg)
    if "header" in msg:  # the frame is the encoder's
        with pytest.raises(cdr.CdrError, match="frame_id"):
            enc.encode({**msg, "header": {"stamp_ns": 1, "frame_id": frame_id + "z"}})


def test_fixed_encoder_refuses_sequences_and_wrong_sizes() -> None:
    with pytest.raises(cdr.CdrError, match="no fixed layout"):
        cdr.FixedEncoder("tplat_msgs/msg/AmplifierBlock", "base_link")
    enc = cdr.FixedEncoder("tplat_msgs/msg/VoltageCommand", "b")
    with pytest.raises(cdr.CdrError, match="expected 2 values"):
        enc.encode({"header": {"stamp_ns": 0, "frame_id": "b"}, "voltage": [1.0, 2.0, 3.0]})
    with pytest.raises(cdr.CdrError, match="VoltageCommand"):  # outside int32 seconds
        enc.encode({"header": {"stamp_ns": 2**31 * 10**9, "frame_id": "b"}, "voltage": [1.0, 2.0]})


def test_encode_many_refuses_what_it_cannot_lay_out() -> None:
    with pytest.raises(cdr.CdrError, match="expected 2 values"):
        cdr.encode_many("tplat_msgs/msg/VoltageCommand", 3, {"header": np.zeros(3), "voltage": np.zeros((3, 3))})
    with pytest.raises(cdr.CdrError, match="not supported"):  # a string per message: no fixed layout
        cdr.encode_many("nav_msgs/msg/Odometry", 1, {"header": np.zeros(1), "child_frame_id": ["x"]})
    with pytest.raises(cdr.CdrError, match="int32 seconds"):
        cdr.encode_many("tplat_msgs/msg/VoltageCommand", 1, {"header": [2**31 * 10**9], "voltage": np.zeros((1, 2))})


def _blocks(sim: RigSimulator, size: int) -> list:
    out = []
    while not sim.done:
        out.append(sim.step(size))
    return out


def test_step_blocks_gives_the_blocks_of_step() -> None:
    sc = load_scene("manual_pushing").with_duration(0.8)  # realistic rig, pushes, camera
    per_block = _blocks(RigSimulator(sc, seed=3), 20)
    sim = RigSimulator(sc, seed=3)
    batches = [sim.step_blocks(13, 20), sim.step_blocks(27, 20)]
    rest = _blocks(sim, 20)
    v = np.concatenate([b.voltage for b in batches] + [b.voltage for b in rest], axis=1)
    assert np.array_equal(v, np.concatenate([b.voltage for b in per_block], axis=1))
    i = np.concatenate([b.current for b in batches] + [b.current for b in rest], axis=1)
    assert np.array_equal(i, np.concatenate([b.current for b in per_block], axis=1))
    status = np.concatenate([b.status for b in batches] + [b.status[None] for b in rest])
    assert np.array_equal(status, np.array([b.status for b in per_block]))
    for key in ("q", "q_dot", "dea_length", "capacitance", "hysteresis_force", "external_force"):
        got = np.concatenate([b.truth[key] for b in batches] + [b.truth[key] for b in rest])
        assert np.array_equal(got, np.concatenate([b.truth[key] for b in per_block])), key
    cam = np.concatenate([b.camera["q"] for b in batches] + [b.camera["q"] for b in rest])
    assert len(cam) > 50 and np.array_equal(cam, np.concatenate([b.camera["q"] for b in per_block]))


def test_batched_bag_equals_the_per_block_bag(tmp_path) -> None:
    """Same bytes: the batch path changes only how fast the bag is made (0.7013 s: a last, shorter block)."""
    sc = load_scene("manual_pushing").with_duration(0.7013)
    assert "ground_truth" in sc.outputs and sc.needs_camera
    simulate_per_block(sc, tmp_path / "a", seed=4)
    summary = simulate_to_bag(sc, tmp_path / "b", seed=4)
    assert summary["blocks"] == math.ceil(7013 / 20)
    assert (tmp_path / "a" / "a_0.mcap").read_bytes() == (tmp_path / "b" / "b_0.mcap").read_bytes()


def test_batch_messages_of_one_block_equal_block_messages() -> None:
    sc = load_scene("sine").with_duration(0.2)
    a, b = RigSimulator(sc, seed=1), RigSimulator(sc, seed=1)
    for seq in range(10):
        per = list(block_messages(a, a.step(20), seq))
        groups = batch_messages(b, b.step_blocks(1, 20), seq)
        flat = sorted((g.topic, int(s), int(p), g.payload[i].tobytes()) for g in groups
                      for i, (s, p) in enumerate(zip(g.stamp_ns, g.publish_ns, strict=True)))  # fmt: skip
        assert flat == sorted(per)


def test_mechanics_grid_of_one_sample_is_the_per_sample_integrator() -> None:
    """mechanics_substeps=1: every sample's state is stiff.advance's, bit for bit (ideal rig: no hysteresis)."""
    sc = load_scene("steps").with_duration(0.3).with_fidelity("ideal")
    sim = RigSimulator(sc, mechanics_substeps=1)
    x0 = sim.x.copy()
    blocks = _blocks(sim, 20)
    q = np.concatenate([b.truth["q"] for b in blocks])
    t = np.arange(3000) * 1e-4
    u = np.ascontiguousarray(sim_input(sim, sc, t))
    n = len(t)
    states, lens, rates = np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2))
    advance(x0, u, np.zeros((n, 3)), sim.p, 1e-4, STATE_SCALE, states, lens, rates)
    before = np.vstack([sim_start(sc), states[:-1]])  # the state at each sample time
    assert np.array_equal(q, before[::10, :3])


def sim_start(sc) -> np.ndarray:
    return RigSimulator(sc).x.copy()


def sim_input(sim: RigSimulator, sc, t: np.ndarray) -> np.ndarray:
    """The mean-square amplifier output per interval, as the simulator computes it."""
    probe = RigSimulator(sc, mechanics_substeps=1)
    part = probe._generate(len(t), False)
    return (part["v_act"] ** 2).T + probe.amp.injection_amplitude**2 / 2.0


@pytest.mark.parametrize("scene", ["sine", "manual_pushing"])
def test_mechanics_grid_converges_to_the_per_sample_steps(scene: str) -> None:
    """The default 0.5 ms grid against 100 us steps on the realistic rig (hysteresis, pushes): docs sec. 18."""
    sc = load_scene(scene).with_duration(3.0)
    fine = _blocks(RigSimulator(sc, mechanics_substeps=1), 2000)
    coarse = _blocks(RigSimulator(sc), 2000)
    dq = np.abs(np.concatenate([b.truth["q"] for b in fine]) - np.concatenate([b.truth["q"] for b in coarse]))
    dl = np.abs(
        np.concatenate([b.truth["dea_length"] for b in fine]) - np.concatenate([b.truth["dea_length"] for b in coarse])
    )
    assert dq[:, 0].max() < 5e-6 and dq[:, 2].max() < 2e-4  # m, rad (0.011 deg)
    assert dl.max() < 2e-6
    assert dq[:, 2].max() > 0  # a real difference: the grids differ


@pytest.mark.parametrize("block_size", [20, 3])  # 3 samples: most blocks carry no truth sample
def test_messages_per_block_of_a_batch_equal_the_per_block_path(block_size: int) -> None:
    """The hardware node's scene mode: a batch simulated and bulk-encoded at once, split into the blocks'
    message lists, equals stepping and encoding block by block (samples, truth, camera frames, order)."""
    from tplat_sim.outputs import messages_per_block

    scene = load_scene("sine").with_duration(0.6)
    a, b = RigSimulator(scene, seed=3), RigSimulator(scene, seed=3)
    count = 50
    kw = {"epoch_ns": 1_700_000_000_123_456_789, "frame_prefix": "tplat2/"}
    seq, per_block, batched = 0, [], []
    for _ in range(3):
        batched += messages_per_block(b, b.step_blocks(count, block_size), seq, **kw)
        per_block += [list(block_messages(a, a.step(block_size), seq + i, **kw)) for i in range(count)]
        seq += count
    assert per_block == batched
    topics = {m[0] for msgs in batched for m in msgs}
    assert topics == {"amplifier/samples", "ground_truth/state", "camera/pose", "camera/dea_lengths"}
    frames = sum(1 for msgs in batched for m in msgs if m[0] == "camera/pose")
    assert frames >= 120 * seq * block_size / 1e4 - 1  # 120 fps over the simulated time (10 kHz samples)

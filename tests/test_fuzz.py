"""Property-based fuzzing (Hypothesis) of every parser of untrusted input: the answer is a result or one clear error.

Covered: the CDR codec, the bag reader (damaged bags), the calibration and scene loaders, ``--set``
and the amplifier's handling of voltage commands. In ``make test`` each property runs a bounded
number of examples with a fixed seed (profile ``ci``, derandomized); the long run is

    HYPOTHESIS_PROFILE=fuzz .venv/bin/python -m pytest tests/test_fuzz.py -q -p no:randomly

with 50x the examples (README, "Tests"). Failing examples found by either are kept as ``@example``.
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tplat_sensing.bag import cdr
from tplat_sensing.bag.data import load_bag
from tplat_sensing.bag.reader import BagError, bag_info
from tplat_sensing.calibration import Calibration, CalibrationError
from tplat_sensing.params import ParameterError, load_params
from tplat_sim.offline import simulate_to_bag
from tplat_sim.plant import STATUS_CLAMPED, STATUS_REJECTED, RigSimulator
from tplat_sim.rig_config import V_LIMIT
from tplat_sim.scene import SceneError, load_scene, scene_from_mapping

settings.register_profile("ci", max_examples=60, derandomize=True, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])  # fmt: skip
settings.register_profile("fuzz", max_examples=3000, derandomize=False, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])  # fmt: skip
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

BAGS = Path(__file__).parents[1] / "bags"
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_float = st.floats(width=64)
u32 = st.integers(0, 2**32 - 1)
stamp = st.integers(0, 2**31 * 1_000_000_000 - 1)
frame = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=40)


# --------------------------------------------------------------------------- CDR
@st.composite
def amplifier_blocks(draw):
    n = draw(st.integers(0, 40))
    f32 = st.floats(width=32, allow_nan=False)
    return {"header": {"stamp_ns": draw(stamp), "frame_id": draw(frame)}, "sequence": draw(st.integers(0, 2**64 - 1)),
            "sample_rate": draw(finite), "num_channels": 2, "samples_per_channel": n,
            "voltage": np.array(draw(st.lists(f32, min_size=2 * n, max_size=2 * n)), np.float32),
            "current": np.array(draw(st.lists(f32, min_size=2 * n, max_size=2 * n)), np.float32),
            "status": np.array(draw(st.lists(u32, min_size=2, max_size=2)), np.uint32)}  # fmt: skip


@given(amplifier_blocks())
@example({"header": {"stamp_ns": 0, "frame_id": "odd"}, "sequence": 0, "sample_rate": 1.0, "num_channels": 2,
          "samples_per_channel": 0, "voltage": np.zeros(0, np.float32), "current": np.zeros(0, np.float32),
          "status": np.zeros(2, np.uint32)})  # odd frame_id length, empty arrays: alignment  # fmt: skip
def test_cdr_amplifier_block_round_trips(msg):
    back = cdr.decode("tplat_msgs/msg/AmplifierBlock", cdr.encode("tplat_msgs/msg/AmplifierBlock", msg))
    assert back["header"] == msg["header"] and back["sequence"] == msg["sequence"]
    for k in ("voltage", "current", "status"):
        np.testing.assert_array_equal(back[k], msg[k])


@given(st.sampled_from(sorted(cdr.TYPES)), st.binary(max_size=600))
@example("tplat_msgs/msg/AmplifierBlock", b"\x00\x01\x00\x00" + b"\x00" * 8 + b"\xff\xff\xff\x7f")  # huge frame_id
def test_cdr_decode_of_any_bytes_is_a_message_or_a_cdr_error(msgtype, data):
    try:
        cdr.decode(msgtype, data)
    except cdr.CdrError:
        pass


@given(st.sampled_from(sorted(cdr.TYPES)), st.data())
def test_cdr_decode_of_a_cut_or_mutated_valid_payload(msgtype, data):
    raw = bytearray(cdr.encode(msgtype, _example_message(msgtype)))
    cut = data.draw(st.integers(0, len(raw)))
    flips = data.draw(st.lists(st.tuples(st.integers(0, max(0, len(raw) - 1)), st.integers(1, 255)), max_size=4))
    for i, x in flips:
        if i < len(raw):
            raw[i] ^= x
    try:
        cdr.decode(msgtype, bytes(raw[:cut]))
    except cdr.CdrError:
        pass


def _example_message(msgtype: str) -> dict:
    msg = {}
    for name, kind in cdr.TYPES[msgtype]:
        if kind == "header":
            msg[name] = {"stamp_ns": 123_456_789, "frame_id": "base_link"}
        elif kind == "string":
            msg[name] = "top_plate"
        elif kind in ("u64", "u32", "i32"):
            msg[name] = 7
        elif kind == "bool":
            msg[name] = True
        elif kind == "f64":
            msg[name] = 1.5
        elif kind in ("f32[]", "u32[]"):
            msg[name] = np.arange(40)
        else:
            msg[name] = np.arange(int(kind[4:-1]))
    return msg


# --------------------------------------------------------------------------- bags
@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz") / "bag"
    simulate_to_bag(load_scene("steps").with_duration(0.3), out, seed=2)
    return out


@given(st.data())
def test_a_damaged_bag_reads_as_data_or_one_bag_error(small_bag, tmp_path_factory, data):
    mcap = small_bag / "bag_0.mcap"
    raw = bytearray(mcap.read_bytes())
    cut = data.draw(st.integers(0, len(raw)))
    flips = data.draw(st.lists(st.tuples(st.integers(0, len(raw) - 1), st.integers(1, 255)), max_size=8))
    for i, x in flips:
        raw[i] ^= x
    bag = tmp_path_factory.mktemp("damaged") / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(bytes(raw[:cut]))
    (bag / "metadata.yaml").write_bytes((small_bag / "metadata.yaml").read_bytes())
    damaged = cut < len(raw) or bool(flips)
    try:
        d = load_bag(bag, allow_truncated=True)
        assert np.all(np.isfinite(d.voltage)) or d.truncated  # NaN samples only come with a damage report
    except BagError as exc:
        assert "\n" not in str(exc)
    try:
        info = bag_info(bag)
        assert info["truncated"] or info["metadata_matches_messages"] or damaged
    except BagError:
        pass
    try:  # without --allow-truncated: refused, or read whole (a flip that spared everything the reader checks)
        assert not load_bag(bag).truncated
    except BagError as exc:
        assert "\n" not in str(exc)


# --------------------------------------------------------------------------- calibration files
def _mutations():
    leaf = st.one_of(st.none(), st.booleans(), any_float, st.integers(-(10**12), 10**12), st.text(max_size=8),
                     st.lists(any_float, max_size=7))  # fmt: skip
    return st.lists(st.tuples(st.integers(0, 10**6), leaf), min_size=1, max_size=4)


def _paths(doc, prefix=()):
    """Every (path) into a nested dict/list document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


def _mutate(doc, mutations):
    doc = copy.deepcopy(doc)
    paths = [p for p in _paths(doc) if p]
    for pick, value in mutations:
        path = paths[pick % len(paths)]
        node = doc
        try:
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            pass
    return doc


@pytest.fixture(scope="module")
def reference_calibration() -> dict:
    return Calibration.load().as_dict()


@given(_mutations())
@example([(0, float("nan"))])
@example([(830, [])])  # noise.configs[1].estimator: [] (found by the long run: TypeError, unhashable list; the leaf's
# index moves when the reference is refitted: test_calibration's invalid-values table holds the same case by path)
def test_a_mutated_calibration_loads_or_names_its_error(reference_calibration, mutations):
    doc = _mutate(reference_calibration, mutations)
    try:
        cal = Calibration.from_dict(doc, "fuzzed.yaml")
    except CalibrationError as exc:
        assert str(exc).startswith("fuzzed.yaml") and "\n" not in str(exc)
        return
    genb = load_params("genb")
    try:  # what loads is usable: finite parameters, a map that gives finite lengths
        p = cal.apply_to(genb)
    except CalibrationError:
        return
    assert all(math.isfinite(v) for v in p.to_vector())
    if cal.length_map is not None:
        assert np.all(np.isfinite(cal.length_map(np.array([[1.1e-9, 1.1e-9]]), np.array([[1500.0, 0.0]]))))
    for e in cal.noise:  # an augmented entry's inactive states have zero noise (EkfConfig.active)
        assert all(v > 0 and math.isfinite(v) for v in e.s_f[:4] + e.s_h)
        assert all(v >= 0 and math.isfinite(v) for v in e.s_f)


@given(st.text(max_size=200))
def test_any_calibration_text_loads_or_names_its_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cal") / "c.yaml"
    path.write_text(text)
    try:
        Calibration.load(path)
    except CalibrationError as exc:
        assert "\n" not in str(exc)


# --------------------------------------------------------------------------- scenes
@pytest.fixture(scope="module")
def sine_scene() -> dict:
    return load_scene("sine").raw


@given(_mutations())
@example([(0, "lots")])
@example([(29, None)])  # params: None (found by this test: it failed when the simulator started)
@example([(36, [])])  # outputs: [[]] (found: TypeError)
@example([(33, [])])  # a sine amplitude that is a list (found: TypeError mid-run)
@example([(81, "\n")])  # params: a newline (found by the long run: a two-line error)
@example([(10, "\n")])  # outputs: [newline] (found by the long run: a two-line error)
def test_a_mutated_scene_loads_or_names_its_error(sine_scene, mutations):
    doc = _mutate({**sine_scene, "duration": 0.05}, mutations)
    try:
        scene = scene_from_mapping(doc, "fuzzed.yaml")
    except SceneError as exc:
        assert "\n" not in str(exc)
        return
    if scene.duration > 0.05:
        return  # a long scene is valid, but too slow to simulate here
    try:
        sim = RigSimulator(scene)
    except SceneError:
        return  # e.g. a parameter set that cannot be loaded or a plant with no stable well
    while not sim.done:
        b = sim.step(20)
        assert (b.voltage is None or np.all(np.isfinite(b.voltage))) and np.all(np.isfinite(sim.x))


# --------------------------------------------------------------------------- --set
@given(st.sampled_from(["l_cr1", "L_1", "C_1h", "L_1[0]", "L_1[7]", "L_1[x]", "E", "alpha_e", "nope", "tau_y"]),
       st.one_of(st.text(max_size=20), finite.map(repr), any_float.map(str),
                 st.lists(any_float, min_size=1, max_size=4).map(lambda xs: ",".join(map(str, xs))),
                 st.sampled_from(["3mm", "2 kPa", "1e300", "-1", "0", "nan", "inf", "5 kV"])))  # fmt: skip
def test_set_overrides_give_finite_parameters_or_a_parameter_error(name, value):
    try:
        p = load_params("genb").with_overrides({name: value})
    except ParameterError as exc:
        assert "\n" not in str(exc)
        return
    assert all(math.isfinite(v) for v in p.to_vector())


# --------------------------------------------------------------------------- voltage commands
@pytest.fixture(scope="module")
def live_sim():
    return RigSimulator(load_scene("steps").with_duration(600.0))


@given(st.lists(st.tuples(any_float, any_float), min_size=1, max_size=5))
@example([(float("nan"), 1e308)])
@example([(1e4, -1e4)])
@example([(8.988465674311579e307, 8.98846567431158e307)])  # found by the long run (the test summed them to inf)
def test_no_command_leaves_the_amplifier_range(live_sim, commands):
    flags = 0
    for v in commands:
        flags |= live_sim.set_command(v, live_sim.time)
    b = live_sim.step(20, live=True)
    bad = [not (math.isfinite(a) and math.isfinite(c)) for a, c in commands]
    out_of_range = [not (0 <= a <= V_LIMIT and 0 <= c <= V_LIMIT) for a, c in commands
                    if math.isfinite(a) and math.isfinite(c)]  # fmt: skip
    assert bool(flags & STATUS_REJECTED) == any(bad)
    assert bool(flags & STATUS_CLAMPED) == any(out_of_range)
    assert np.all(np.isfinite(b.voltage)) and np.all(np.isfinite(live_sim.x))
    # the actuation (without the +-100 V injection) stays within 0..3 kV
    inj = live_sim.amp.injection_amplitude
    assert np.all(b.voltage <= V_LIMIT + inj + 5.0) and np.all(b.voltage >= -inj - 5.0)


# --------------------------------------------------------------------------- fidelity
_fid_keys = st.sampled_from(["level", "hysteresis", "hysteresis_scale", "parasitic_fraction", "parasitic_drift",
                             "drift_time_s", "resistance_stretch_exponent", "cap_direction", "wide_draw", "assembly",
                             "backbone", "nope"])  # fmt: skip
_fid_values = st.one_of(
    st.none(),
    st.booleans(),
    any_float,
    st.integers(-5, 5),
    st.text(max_size=12),
    st.sampled_from(["ideal", "realistic", "lab"]),
    st.lists(st.integers(), max_size=2),
)


@given(st.one_of(_fid_values, st.dictionaries(_fid_keys, _fid_values, max_size=5)))
def test_any_fidelity_entry_is_a_config_or_one_line_error(spec):
    """The scene's ``fidelity`` entry: a checked FidelityConfig, or a SceneError on one line naming it."""
    from tplat_sim.rig_config import FidelityConfig, fidelity_from

    try:
        cfg = fidelity_from(spec, "fuzzed.yaml: fidelity")
    except SceneError as exc:
        assert "\n" not in str(exc) and "fidelity" in str(exc)
        return
    assert isinstance(cfg, FidelityConfig) and cfg.level in ("ideal", "realistic")
    assert all(math.isfinite(v) for v in (cfg.hysteresis_scale, cfg.parasitic_fraction, cfg.drift_time_s))

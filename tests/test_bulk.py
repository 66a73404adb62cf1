"""Bulk bag reading (tplat_sensing.bag.bulk): equal to the per-message path, on any layout and on damage."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tplat_sensing.bag import bulk, cdr
from tplat_sensing.bag.data import load_bag
from tplat_sensing.bag.reader import BagError, BagReader
from tplat_sensing.bag.writer import BagWriter
from tplat_sim.offline import simulate_to_bag
from tplat_sim.scene import load_scene

TYPES = sorted(cdr.TYPES)
_text = st.text(st.characters(min_codepoint=33, max_codepoint=126), max_size=13)  # odd lengths move the alignment
_f64 = st.floats(allow_nan=True, allow_infinity=True, width=64)
_f32 = st.floats(allow_nan=False, width=32)


def _value(kind: str) -> st.SearchStrategy:
    if kind == "header":
        return st.fixed_dictionaries({"stamp_ns": st.integers(0, 2**31 * 10**9 - 1), "frame_id": _text})
    if kind == "string":
        return _text
    if kind in ("u64", "u32", "i32"):
        return {"u64": st.integers(0, 2**64 - 1), "u32": st.integers(0, 2**32 - 1), "i32": st.integers(-(2**31), 2**31 - 1)}[kind]  # fmt: skip
    if kind == "bool":
        return st.booleans()
    if kind == "f64":
        return _f64
    if kind in ("f32[]", "u32[]"):
        return st.lists(_f32 if kind == "f32[]" else st.integers(0, 2**32 - 1), max_size=7)
    base, n = kind[:-1].split("[")
    return st.lists(_f64 if base == "f64" else st.integers(0, 2**32 - 1), min_size=int(n), max_size=int(n))


def _message(msgtype: str) -> st.SearchStrategy:
    return st.fixed_dictionaries({name: _value(kind) for name, kind in cdr.TYPES[msgtype]})


@st.composite
def _payloads(draw) -> tuple[str, list[bytes]]:
    """Payloads of one type: valid messages of mixed layouts, some cut short or with a bad header."""
    msgtype = draw(st.sampled_from(TYPES))
    out = []
    for msg in draw(st.lists(_message(msgtype), min_size=1, max_size=12)):
        raw = cdr.encode(msgtype, msg)
        damage = draw(st.sampled_from(["none"] * 4 + ["cut", "encapsulation", "length"]))
        if damage == "cut":
            raw = raw[: draw(st.integers(0, len(raw) - 1))]
        elif damage == "encapsulation":
            raw = b"\x01\x00" + raw[2:]
        elif damage == "length" and len(raw) >= 16:  # the first length field (frame_id or string) made implausible
            raw = raw[:12] + (5000 if msgtype != "std_msgs/msg/String" else 0).to_bytes(4, "little") + raw[16:]
        out.append(raw)
    return msgtype, out


def _same(a, b) -> bool:
    if isinstance(b, dict):
        return a == b
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(b).dtype.kind == "f")


@settings(max_examples=150, deadline=None)
@given(_payloads(), st.integers(0, 7))
def test_bulk_decode_equals_the_per_message_decoder(case, pad):
    """Field by field, on odd frame_id lengths, unaligned buffer offsets, mixed layouts and damaged payloads."""
    msgtype, payloads = case
    buf, starts = bytearray(b"\xaa" * pad), []
    for p in payloads:
        starts.append(len(buf))
        buf += p + b"\xaa" * 3  # payloads not 8-aligned in the buffer, with bytes between them
    fields, bad = bulk.decode_many(msgtype, np.frombuffer(bytes(buf), np.uint8), np.array(starts),
                                   np.array([len(p) for p in payloads]))  # fmt: skip
    for i, p in enumerate(payloads):
        try:
            ref = cdr.decode(msgtype, p)
        except cdr.CdrError:
            assert bad[i], f"message {i}: the per-message decoder refuses it, the bulk decoder does not"
            continue
        assert not bad[i], f"message {i}: the bulk decoder refuses a message that decodes"
        for name, value in ref.items():
            if name == "header":
                got = {"stamp_ns": int(fields["header.stamp_ns"][i]), "frame_id": fields["header.frame_id"][i]}
            else:
                got = fields[name][i]
            assert _same(got, value), (msgtype, name, got, value)
    # without frame ids (the replay's read): the same fields and refusals, less header.frame_id
    lean, lean_bad = bulk.decode_many(msgtype, np.frombuffer(bytes(buf), np.uint8), np.array(starts),
                                      np.array([len(p) for p in payloads]), frame_ids=False)  # fmt: skip
    assert np.array_equal(lean_bad, bad) and set(lean) == set(fields) - {"header.frame_id"}
    for name, value in lean.items():
        assert all(_same(value[i], fields[name][i]) for i in np.flatnonzero(~bad)), (msgtype, name)


def test_unknown_type_is_a_cdr_error():
    with pytest.raises(cdr.CdrError, match="no CDR layout"):
        bulk.decode_many("foo_msgs/msg/Bar", np.zeros(8, np.uint8), np.array([0]), np.array([8]))


@pytest.fixture(scope="module")
def small_sim_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("bulk") / "pushing"
    simulate_to_bag(load_scene("manual_pushing").with_duration(1.5).with_fidelity("ideal"), out, seed=2)
    return out


def test_batches_hold_the_messages_of_the_per_message_reader(small_sim_bag, tmp_path):
    """Same topics, payloads, log times and counts; in small chunks, and one topic only."""
    small = tmp_path / "small"
    with BagWriter(small, chunk_size=4096) as w:
        for m in BagReader(small_sim_bag).messages():
            w.add_topic(m.topic, m.msgtype)
            w.write(m.topic, m.log_time_ns, m.data)
    for bag in (small_sim_bag, small):
        per: dict[str, list] = {}
        for m in BagReader(bag).messages():
            per.setdefault(m.topic, []).append((m.log_time_ns, m.data))
        reader = BagReader(bag)
        got: dict[str, list] = {}
        for b in reader.batches():
            got.setdefault(b.topic, []).extend(
                zip(b.log_time_ns.tolist(), [b.payload(i) for i in range(len(b))], strict=True)
            )
        assert got == per and reader.counts == {t: len(v) for t, v in per.items()}
        only = [b.topic for b in BagReader(bag).batches(["/tplat/camera/pose"])]
        assert set(only) == {"/tplat/camera/pose"}


def test_load_bag_reads_a_bag_as_the_per_message_decoder_does(small_sim_bag):
    """load_bag's arrays against a per-message decode of the same bag."""
    data = load_bag(small_sim_bag)
    blocks = [m.decode() for m in BagReader(small_sim_bag).messages(["/tplat/amplifier/samples"])]
    n = data.samples_per_block
    assert n == blocks[0]["samples_per_channel"] and len(data.sequence) == len(blocks)
    np.testing.assert_array_equal(data.voltage, np.concatenate([b["voltage"].reshape(2, n) for b in blocks], axis=1))
    np.testing.assert_array_equal(data.current, np.concatenate([b["current"].reshape(2, n) for b in blocks], axis=1))
    np.testing.assert_array_equal(data.block_stamp, [b["header"]["stamp_ns"] for b in blocks])
    truth = [m.decode() for m in BagReader(small_sim_bag).messages(["/tplat/ground_truth/state"])]
    np.testing.assert_array_equal(data.truth["q"], [t["q"] for t in truth])
    poses = [m.decode() for m in BagReader(small_sim_bag).messages(["/tplat/camera/pose"])]
    np.testing.assert_array_equal(
        data.camera_q[:, 2], [2 * np.arctan2(p["orientation"][2], p["orientation"][3]) for p in poses]
    )
    lean = load_bag(small_sim_bag, truth=False)
    assert not len(lean.truth_stamp) and np.array_equal(lean.voltage, data.voltage)
    assert np.array_equal(lean.camera_q, data.camera_q) and not lean.truncated


def test_a_bad_block_in_a_bag_is_named_and_the_rest_kept(small_sim_bag, tmp_path):
    """One cut amplifier block: the bag is damaged (an error naming the message), or read without it if allowed."""
    bad = tmp_path / "bad"
    k = 0
    with BagWriter(bad) as w:
        for m in BagReader(small_sim_bag).messages():
            w.add_topic(m.topic, m.msgtype)
            k += m.topic == "/tplat/amplifier/samples"
            w.write(m.topic, m.log_time_ns, m.data[:40] if m.topic.endswith("samples") and k == 20 else m.data)
    with pytest.raises(BagError, match="amplifier/samples message 20: .*payload truncated"):
        load_bag(bad)
    data, full = load_bag(bad, allow_truncated=True), load_bag(small_sim_bag)
    assert data.truncated and len(data.sequence) == len(full.sequence) - 1
    assert 19 not in data.sequence.tolist() and np.array_equal(data.camera_q, full.camera_q)

"""rosbag2 MCAP bags: layout, what tplat sim writes, truncated and corrupt bags."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from tplat_sensing.bag import cdr
from tplat_sensing.bag.reader import BagError, BagReader, bag_info
from tplat_sensing.bag.schemas import schema_text
from tplat_sensing.bag.writer import BagWriteError, BagWriter
from tplat_sim.offline import simulate_to_bag
from tplat_sim.plant import SIM_EPOCH_NS
from tplat_sim.scene import load_scene

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("bags") / "steps"
    summary = simulate_to_bag(load_scene("steps").with_duration(2.0), out, seed=3)
    return out, summary


def test_cdr_roundtrip_and_errors():
    msg = {"header": {"stamp_ns": 12 * 10**9 + 5, "frame_id": "base_link"}, "sequence": 7, "sample_rate": 1e4,
           "num_channels": 2, "samples_per_channel": 2, "voltage": [1, 2, 3, 4], "current": [0.1, 0.2, 0.3, 0.4],
           "status": [0, 16]}  # fmt: skip
    data = cdr.encode("tplat_msgs/msg/AmplifierBlock", msg)
    back = cdr.decode("tplat_msgs/msg/AmplifierBlock", data)
    assert back["header"] == msg["header"] and back["sequence"] == 7
    np.testing.assert_allclose(back["current"], msg["current"], rtol=1e-7)
    with pytest.raises(cdr.CdrError, match="truncated"):
        cdr.decode("tplat_msgs/msg/AmplifierBlock", data[:-3])
    with pytest.raises(cdr.CdrError, match="not a little-endian CDR"):
        cdr.decode("tplat_msgs/msg/AmplifierBlock", b"\x01\x00\x00\x00junk")


def test_schema_text_has_dependencies():
    text = schema_text("geometry_msgs/msg/PoseWithCovarianceStamped")
    blocks = text.split("=" * 80 + "\n")
    assert blocks[0].startswith("# This expresses an estimated pose")
    assert [b.splitlines()[0] for b in blocks[1:]] == [
        "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time", "MSG: geometry_msgs/PoseWithCovariance",
        "MSG: geometry_msgs/Pose", "MSG: geometry_msgs/Point", "MSG: geometry_msgs/Quaternion",
    ]  # fmt: skip
    assert "uint32 STATUS_SATURATED = 16" in schema_text("tplat_msgs/msg/AmplifierBlock")


def test_sim_bag_layout(sim_bag):
    out, summary = sim_bag
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 8 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["steps_0.mcap"] and (out / "steps_0.mcap").is_file()
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert set(topics) == {
        "/tplat/amplifier/samples",
        "/tplat/camera/pose",
        "/tplat/camera/dea_lengths",
        "/tplat/ground_truth/state",
    }
    qos = yaml.safe_load(topics["/tplat/amplifier/samples"]["topic_metadata"]["offered_qos_profiles"])
    assert qos[0]["reliability"] == 2  # best effort, as published
    assert meta["message_count"] == sum(summary["messages"].values())
    from mcap.reader import make_reader

    with open(out / "steps_0.mcap", "rb") as fh:
        r = make_reader(fh)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        assert {sc.encoding for sc in s.schemas.values()} == {"ros2msg"}
        assert {ch.message_encoding for ch in s.channels.values()} == {"cdr"}
        assert all("offered_qos_profiles" in ch.metadata for ch in s.channels.values())
        assert {c.compression for c in s.chunk_indexes} == {"zstd"}
    # every summary offset points at a group that is there (an empty attachment-index group was
    # reported by MCAP validators as SUMMARY_OFFSET_WITHOUT_GROUP)
    from mcap.records import SummaryOffset
    from mcap.stream_reader import StreamReader

    with open(out / "steps_0.mcap", "rb") as fh:
        offsets = [r for r in StreamReader(fh, skip_magic=False).records if isinstance(r, SummaryOffset)]
    assert offsets and all(o.group_length > 0 for o in offsets), offsets


def test_sim_bag_contents(sim_bag):
    out, _ = sim_bag
    info = bag_info(out)
    amp = info["topics"]["/tplat/amplifier/samples"]
    assert amp["count"] == 1000 and amp["lost_blocks"] == 0 and amp["duplicated_or_reordered_blocks"] == 0
    assert amp["rate_hz"] == pytest.approx(500.0, rel=1e-3)
    assert info["topics"]["/tplat/ground_truth/state"]["rate_hz"] == pytest.approx(1000.0, rel=1e-3)
    assert info["topics"]["/tplat/camera/pose"]["rate_hz"] == pytest.approx(120.0, rel=0.03)
    assert not info["truncated"] and info["metadata_matches_messages"]
    reader = BagReader(out)
    last = 0
    for i, m in enumerate(reader.messages(["/tplat/amplifier/samples"])):
        assert m.log_time_ns >= last
        last = m.log_time_ns
        d = m.decode()
        assert d["sequence"] == i
        assert d["header"]["stamp_ns"] == SIM_EPOCH_NS + i * 20 * 100_000  # stamp = time of the first sample
        assert d["samples_per_channel"] == 20 and d["voltage"].shape == (40,)
    custom = reader.custom_data()
    assert custom["plant"]["plant_seed"] == 1 and custom["run"]["seed"] == 3
    assert custom["run"]["scene"]["name"] == "steps"
    times = [m.log_time_ns for m in BagReader(out).messages()]
    assert times == sorted(times)  # log times monotonic across topics


def test_sim_bag_deterministic(sim_bag, tmp_path):
    out, _ = sim_bag
    again = tmp_path / "again"
    simulate_to_bag(load_scene("steps").with_duration(2.0), again, seed=3)
    a = [(m.topic, m.log_time_ns, m.data) for m in BagReader(out).messages()]
    b = [(m.topic, m.log_time_ns, m.data) for m in BagReader(again).messages()]
    assert a == b


def test_truncated_bag_reads_up_to_the_cut(sim_bag, tmp_path):
    """A writer killed mid-run leaves no summary and half a chunk: all complete chunks stay readable."""
    out, _ = sim_bag
    cut = tmp_path / "cut"
    reader = BagReader(out)
    with BagWriter(cut, chunk_size=16 * 1024) as w:  # small chunks, as the live recorder flushes them
        for m in reader.messages():
            w.add_topic(m.topic, m.msgtype)
            w.write(m.topic, m.log_time_ns, m.data)
    full = bag_info(cut)["message_count"]
    f = cut / "cut_0.mcap"
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.6)])
    (cut / "metadata.yaml").unlink()
    info = bag_info(cut)
    assert info["truncated"] and 0.4 * full < info["message_count"] < 0.7 * full
    for m in BagReader(cut).messages():
        m.decode()  # every message that is returned is complete
    proc = subprocess.run([*TPLAT, "bag", "info", str(cut)], capture_output=True, text=True)
    assert proc.returncode == 0 and "truncated:  yes" in proc.stdout and "Traceback" not in proc.stderr


@pytest.mark.parametrize("kind", ["garbage", "missing", "empty_dir"])
def test_corrupt_or_missing_bag_is_a_clear_error(tmp_path, kind):
    if kind == "garbage":
        target = tmp_path / "g"
        target.mkdir()
        (target / "g_0.mcap").write_bytes(b"this is not an mcap file at all" * 10)
        expect, status = "not an MCAP file", 1  # damaged data
    elif kind == "missing":
        target = tmp_path / "nothing"
        expect, status = "no such bag", 2  # not a bag at all: a usage error
    else:
        target = tmp_path / "e"
        target.mkdir()
        expect, status = "no .mcap file", 2
    with pytest.raises(BagError, match=expect):
        bag_info(target)
    proc = subprocess.run([*TPLAT, "bag", "info", str(target)], capture_output=True, text=True)
    assert proc.returncode == status and expect in proc.stderr and "Traceback" not in proc.stderr


def test_writer_refuses_to_overwrite(tmp_path):
    d = tmp_path / "b"
    with BagWriter(d) as w:
        w.add_topic("/x", "std_msgs/msg/String")
        w.write("/x", 1, cdr.encode("std_msgs/msg/String", {"data": "hi"}))
        with pytest.raises(BagWriteError, match="not registered"):
            w.write("/y", 2, b"")
    with pytest.raises(BagWriteError, match="exists; not overwriting"):
        BagWriter(d)
    BagWriter(d, overwrite=True).close()


def test_tplat_sim_cli_json(tmp_path):
    out = tmp_path / "s"
    proc = subprocess.run(
        [*TPLAT, "sim", "sine", "--out", str(out), "--duration", "0.5", "--json"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["messages"]["/tplat/amplifier/samples"] == 250 and d["real_time_factor"] > 0
    proc = subprocess.run(
        [*TPLAT, "sim", "sine", "--out", str(out), "--duration", "0.5"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "exists; not overwriting" in proc.stderr
    proc = subprocess.run([*TPLAT, "sim", "nope", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert proc.returncode == 2 and "neither a built-in scene" in proc.stderr


def _small_chunk_copy(src, dst):
    """A copy of a bag written in 16 kB chunks, so that a cut or a flipped byte spares most of it."""
    with BagWriter(dst, chunk_size=16 * 1024) as w:
        for m in BagReader(src).messages():
            w.add_topic(m.topic, m.msgtype)
            w.write(m.topic, m.log_time_ns, m.data)
    return dst


@pytest.mark.parametrize("damage", ["cut", "flip"])
def test_replay_and_calibration_refuse_a_damaged_bag_unless_allowed(sim_bag, tmp_path, damage):
    out, _ = sim_bag
    bag = _small_chunk_copy(out, tmp_path / "bag")
    f = bag / "bag_0.mcap"
    raw = bytearray(f.read_bytes())
    if damage == "cut":  # a killed writer: half the file, metadata from an earlier flush
        f.write_bytes(raw[: len(raw) // 2])
    else:  # 100 flipped bytes in the middle of the data
        rng = np.random.default_rng(5)
        for i in rng.integers(len(raw) // 3, len(raw) // 2, 100):
            raw[i] ^= 0xFF
        f.write_bytes(bytes(raw))
    for cmd in (["replay", str(bag), "--json"], ["replay", str(bag), "--stage", "lengths", "--json"],
                ["calibrate", "lengths", str(bag), "-o", str(tmp_path / "cal.yaml")]):  # fmt: skip
        proc = subprocess.run([*TPLAT, *cmd], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 1, (cmd, proc.stderr)
        assert "truncated or damaged" in proc.stderr and "--allow-truncated" in proc.stderr
        assert "Traceback" not in proc.stderr
    assert not (tmp_path / "cal.yaml").exists()
    proc = subprocess.run([*TPLAT, "replay", str(bag), "--stage", "lengths", "--json", "--allow-truncated"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["truncated"] is True and 0 < res["data_seconds"] < 1.9 and "WARNING" in proc.stderr


def test_only_the_files_that_metadata_names_are_the_bag(sim_bag, tmp_path):
    out, _ = sim_bag
    bag = _small_chunk_copy(out, tmp_path / "bag")
    stray = bag / "unrelated_0.mcap"
    _small_chunk_copy(out, tmp_path / "other")
    stray.write_bytes((tmp_path / "other" / "other_0.mcap").read_bytes())
    info = bag_info(bag)
    assert info["message_count"] == bag_info(out)["message_count"] and info["ignored_files"] == [str(stray)]
    assert info["metadata_matches_messages"]
    # --force replaces the bag's own files only
    BagWriter(bag, overwrite=True).close()
    assert stray.is_file() and bag_info(bag)["message_count"] == 0
    # metadata naming a missing file is an error, and so is a directory that is not a bag
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["gone_0.mcap"]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match="metadata.yaml names gone_0.mcap, which is missing"):
        BagReader(bag)
    notabag = tmp_path / "notabag"
    notabag.mkdir()
    (notabag / "precious.txt").write_text("keep me")
    with pytest.raises(BagWriteError, match="is not a bag"):
        BagWriter(notabag, overwrite=True)
    assert (notabag / "precious.txt").read_text() == "keep me"


def test_an_atomic_writer_that_fails_leaves_the_old_bag(sim_bag, tmp_path):
    out, _ = sim_bag
    bag = _small_chunk_copy(out, tmp_path / "bag")
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(RuntimeError, match="killed"), BagWriter(bag, overwrite=True, atomic=True) as w:
        w.add_topic("/x", "std_msgs/msg/String")
        w.write("/x", 1, cdr.encode("std_msgs/msg/String", {"data": "new"}))
        raise RuntimeError("killed")
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]  # no staging directory left
    with BagWriter(bag, overwrite=True, atomic=True) as w:  # a writer that finishes replaces it
        w.add_topic("/x", "std_msgs/msg/String")
        w.write("/x", 1, cdr.encode("std_msgs/msg/String", {"data": "new"}))
    assert bag_info(bag)["message_count"] == 1 and sorted(p.name for p in tmp_path.iterdir()) == ["bag"]

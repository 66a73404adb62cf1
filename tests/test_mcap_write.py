"""The bulk MCAP writer: the bytes of mcap's own Writer, one message at a time or many per call."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from tplat_sensing.bag.mcap_write import McapWriter
from tplat_sensing.bag.writer import BagWriter


def _reference(chunk_size: int) -> tuple[io.BytesIO, Writer]:
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=chunk_size, compression=CompressionType.ZSTD,
               index_types=IndexType.CHUNK | IndexType.MESSAGE | IndexType.METADATA)  # fmt: skip
    return buf, w


def _script(seed: int, n: int) -> list[tuple]:
    """A random sequence of writer calls: schemas and channels (also late ones), messages, metadata, flushes."""
    rng = np.random.default_rng(seed)
    ops: list[tuple] = [
        ("schema", "pkg/msg/A", b"float64 x"),
        ("channel", "/a", 1, {"k": "v"}),
        ("schema", "pkg/msg/B", b""),
    ]
    channels = 1
    t = 1_000
    for i in range(n):
        r = rng.random()
        if r < 0.005:
            ops.append(("channel", f"/late{i}", 2, {}))
            channels += 1
        elif r < 0.008:
            ops.append(("metadata", f"m{i}", {"value": "x" * int(rng.integers(0, 50))}))
        elif r < 0.01:
            ops.append(("flush",))
        else:
            t += int(rng.integers(0, 3)) * 1000  # equal stamps too
            size = int(rng.choice([0, 7, 64, 400, 3000]))
            ops.append(("message", int(rng.integers(1, channels + 1)), t, rng.bytes(size), t + 5, i))
    return ops


def _run(writer, ops: list[tuple], *, bulk: bool) -> None:
    writer.start(profile="ros2", library="tplat")
    pending: list[tuple] = []

    def drain() -> None:
        if not pending:
            return
        data = b"".join(p[3] for p in pending)
        lengths = np.array([len(p[3]) for p in pending], np.int64)
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        writer.add_messages(np.array([p[1] for p in pending]), np.array([p[2] for p in pending], np.int64),
                            np.array([p[4] for p in pending], np.int64), np.array([p[5] for p in pending]),
                            np.frombuffer(data, np.uint8) if data else np.zeros(1, np.uint8), offsets, lengths)  # fmt: skip
        pending.clear()

    for op in ops:
        if op[0] == "message" and bulk:
            pending.append(op)
            continue
        drain()
        if op[0] == "schema":
            writer.register_schema(op[1], "ros2msg", op[2])
        elif op[0] == "channel":
            writer.register_channel(op[1], "cdr", op[2], op[3])
        elif op[0] == "metadata":
            writer.add_metadata(op[1], op[2])
        elif op[0] == "flush":
            writer.flush()
        else:
            writer.add_message(op[1], log_time=op[2], data=op[3], publish_time=op[4], sequence=op[5])
    drain()
    writer.finish()


@pytest.mark.parametrize("chunk_size", [1 << 20, 5000, 40])
@pytest.mark.parametrize("seed", [0, 1])
def test_same_bytes_as_mcap_writer(chunk_size: int, seed: int) -> None:
    ops = _script(seed, 1500)
    ref_buf, ref = _reference(chunk_size)
    _run(ref, ops, bulk=False)
    for bulk in (False, True):
        buf = io.BytesIO()
        _run(McapWriter(buf, chunk_size=chunk_size), ops, bulk=bulk)
        assert buf.getvalue() == ref_buf.getvalue(), f"bulk={bulk}"
    # and mcap's reader reads it back, indexes included
    msgs = list(make_reader(io.BytesIO(ref_buf.getvalue())).iter_messages())
    assert len(msgs) == sum(op[0] == "message" for op in ops)


def test_empty_file_and_no_messages() -> None:
    ref_buf, ref = _reference(1 << 20)
    ref.start(profile="ros2", library="tplat")
    ref.register_schema("pkg/msg/A", "ros2msg", b"x")
    ref.register_channel("/a", "cdr", 1, {})
    ref.finish()
    buf = io.BytesIO()
    w = McapWriter(buf)
    w.start(profile="ros2", library="tplat")
    w.register_schema("pkg/msg/A", "ros2msg", b"x")
    w.register_channel("/a", "cdr", 1, {})
    w.finish()
    assert buf.getvalue() == ref_buf.getvalue()


def test_bag_writer_write_many_equals_write(tmp_path) -> None:
    rng = np.random.default_rng(3)
    topics = ["/x/a", "/x/b"]
    n = 3000
    which = rng.integers(0, 2, n)
    t = np.cumsum(rng.integers(0, 2, n)) * 1000 + 10**18
    payloads = [rng.bytes(int(k)) for k in rng.integers(0, 200, n)]
    for mode in ("one", "many"):
        with BagWriter(tmp_path / mode) as bag:
            bag.add_topic("/x/a", "std_msgs/msg/String")
            bag.add_topic("/x/b", "tplat_msgs/msg/VoltageCommand")
            if mode == "one":
                for i in range(n):
                    bag.write(topics[which[i]], int(t[i]), payloads[i], int(t[i]) + 7)
            else:
                for part in np.array_split(np.arange(n), 7):
                    lengths = np.array([len(payloads[i]) for i in part], np.int64)
                    data = np.frombuffer(b"".join(payloads[i] for i in part) + b"\0", np.uint8)
                    bag.write_many(topics, which[part], t[part], t[part] + 7, data,
                                   np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths)  # fmt: skip
            counts = bag.counts
        assert counts == {"/x/a": int((which == 0).sum()), "/x/b": int((which == 1).sum())}
    assert (tmp_path / "one" / "one_0.mcap").read_bytes() == (tmp_path / "many" / "many_0.mcap").read_bytes()
    assert (tmp_path / "one" / "metadata.yaml").read_text().replace("one_0", "X") == (
        tmp_path / "many" / "metadata.yaml"
    ).read_text().replace("many_0", "X")

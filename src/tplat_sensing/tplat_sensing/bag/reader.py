"""Read rosbag2 MCAP bags without ROS, including truncated ones.

The reader streams the MCAP records in file order, so a bag whose writer was
killed (no summary, last chunk cut off) is read up to the last complete chunk.
:attr:`BagReader.truncated` tells, and nothing raises. A file that is not an
MCAP bag at all raises :class:`BagError` with a one-line reason, never a
traceback.

:func:`bag_info` summarises a bag: messages, rate and duration per topic, and
the gaps in the sequence counters of amplifier sample blocks.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from tplat_sensing.bag import bulk, cdr
from tplat_sensing.fileio import read_yaml

__all__ = ["BagError", "NotABagError", "BagReader", "BagMessage", "bag_info", "format_info"]


class BagError(RuntimeError):
    """The bag's content is damaged or inconsistent; the message says why (command-line exit status 1)."""

    exit_status = 1


class NotABagError(BagError):
    """The path is not a bag at all: missing, or a directory with no bag in it (exit status 2, a usage error)."""

    exit_status = 2


def _bag_files(path: Path) -> tuple[list[Path], dict[str, Any] | None, list[Path]]:
    """The .mcap files of a bag directory, its metadata and the .mcap files that are not the bag's.

    With a ``metadata.yaml`` (rosbag2), exactly the files it names, each of which must exist;
    without one, the directory's only .mcap file.
    """
    meta_file = path / "metadata.yaml"
    present = sorted(path.glob("*.mcap"))
    if not meta_file.is_file():
        if not present:
            raise NotABagError(f"{path}: no .mcap file in the bag directory")
        if len(present) > 1:
            raise BagError(f"{path}: no metadata.yaml and {len(present)} .mcap files: which of them are the bag "
                           "is unknown")  # fmt: skip
        return present, None, []
    try:
        info = read_yaml(meta_file.read_text())["rosbag2_bagfile_information"]
        names = [str(n) for n in info["relative_file_paths"]]
    except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError, OSError) as exc:
        raise BagError(f"{meta_file}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})") from None
    if info.get("storage_identifier", "mcap") != "mcap":
        raise BagError(f"{path}: storage {info.get('storage_identifier')!r}; tplat reads MCAP bags only")
    files = []
    for name in names:
        f = path / name
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise BagError(f"{meta_file}: file {name!r} is outside the bag directory")
        if not f.is_file():
            raise BagError(f"{path}: metadata.yaml names {name}, which is missing")
        files.append(f)
    if not files:
        raise BagError(f"{meta_file}: names no data file")
    return files, info, [f for f in present if f not in files]


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes

    def decode(self) -> dict[str, Any]:
        """Decode with tplat's CDR layouts (:mod:`tplat_sensing.bag.cdr`)."""
        return cdr.decode(self.msgtype, self.data)


@dataclass
class BagReader:
    """Sequential reader of one bag directory (or a single .mcap file)."""

    path: Path
    mcap_files: list[Path] = field(default_factory=list)
    truncated: bool = False
    problem: str = ""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise NotABagError(f"{self.path}: no such bag")
        self.bag_metadata: dict[str, Any] | None = None  # rosbag2's metadata.yaml, if the bag has one
        self.ignored_files: list[Path] = []  # .mcap files in the directory that metadata.yaml does not name
        if self.path.is_dir():
            self.mcap_files, self.bag_metadata, self.ignored_files = _bag_files(self.path)
        else:
            self.mcap_files = [self.path]
        for f in self.mcap_files:
            with open(f, "rb") as fh:
                head = fh.read(8)
            if head != b"\x89MCAP0\r\n":
                raise BagError(f"{f}: not an MCAP file (bad magic {head[:8]!r})")
        self.truncated = False
        self.problem = ""
        self.metadata: dict[str, str] = {}
        self.topics: dict[str, str] = {}
        self._read_all = False  # a full pass has collected all metadata records
        self._total_bytes = sum(f.stat().st_size for f in self.mcap_files)
        self._done_bytes = 0
        self._fh = None

    @property
    def fraction_read(self) -> float:
        """How far :meth:`messages` has got through the bag's files (0..1, by bytes)."""
        pos = self._done_bytes + (self._fh.tell() if self._fh is not None and not self._fh.closed else 0)
        return min(1.0, pos / self._total_bytes) if self._total_bytes else 1.0

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """All complete messages in file order (optionally of some topics only)."""
        wanted = None if topics is None else set(topics)
        self._done_bytes = 0
        for f in self.mcap_files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, Channel] = {}
            with open(f, "rb") as fh:
                self._fh = fh
                reader = StreamReader(fh, skip_magic=False, emit_chunks=False, validate_crcs=True)
                try:
                    for rec in reader.records:
                        if isinstance(rec, Schema):
                            schemas[rec.id] = rec
                        elif isinstance(rec, Channel):
                            channels[rec.id] = rec
                            sch = schemas.get(rec.schema_id)
                            self.topics[rec.topic] = sch.name if sch else ""
                        elif isinstance(rec, Metadata):
                            self.metadata[rec.name] = rec.metadata.get("value", json.dumps(rec.metadata))
                        elif isinstance(rec, Message):
                            ch = channels.get(rec.channel_id)
                            if ch is None:
                                continue
                            if wanted is not None and ch.topic not in wanted:
                                continue
                            yield BagMessage(ch.topic, self.topics[ch.topic], rec.log_time, rec.publish_time, rec.data)
                except Exception as exc:  # McapError, EOF, CRC, and zstd or struct errors from a cut-off chunk
                    self._stopped_at(f, exc)
            self._done_bytes += f.stat().st_size
            self._fh = None
        self._read_all = True

    def batches(self, topics: Iterable[str] | None = None, *,
                select: Callable[[str], bool] | None = None) -> Iterator[bulk.MessageBatch]:  # fmt: skip
        """The messages of ``topics`` (all if None), a chunk at a time: one :class:`~.bulk.MessageBatch` per topic.

        The bulk path of :meth:`messages` (same messages, same damage handling: a cut-off or corrupt
        chunk ends the read with :attr:`truncated` set). Within a topic, batches come in file order.
        ``select(topic)`` filters further. :attr:`counts` ends with the messages of every topic read.
        """
        names = None if topics is None else set(topics)
        wanted = None if names is None and select is None else (
            lambda t: (names is None or t in names) and (select is None or select(t)))  # fmt: skip
        self.counts: dict[str, int] = {}
        self._done_bytes = 0
        for f in self.mcap_files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, tuple[str, str]] = {}
            add = functools.partial(self._add_record, schemas, channels)
            with open(f, "rb") as fh:
                self._fh = fh
                try:
                    for op, body in bulk.file_records(fh):
                        if op == 0x06:  # chunk
                            buf = bulk.parse_chunk(body)
                            ops, starts, lens = bulk.chunk_records(buf)
                            for i in np.flatnonzero((ops == 0x03) | (ops == 0x04)):
                                add(bulk.read_record(int(ops[i]), buf[starts[i] : starts[i] + lens[i]].tobytes()))
                            yield from bulk.split_messages(
                                buf, ops, starts, lens, channels, wanted, self.counts
                            ).values()
                            continue
                        rec = bulk.read_record(op, body)
                        if isinstance(rec, (Schema, Channel)):
                            add(rec)
                        elif isinstance(rec, Metadata):
                            self.metadata[rec.name] = rec.metadata.get("value", json.dumps(rec.metadata))
                        elif isinstance(rec, Message) and rec.channel_id in channels:
                            topic, msgtype = channels[rec.channel_id]
                            self.counts[topic] = self.counts.get(topic, 0) + 1
                            if wanted is None or wanted(topic):
                                raw = np.frombuffer(rec.data, np.uint8)
                                one = np.zeros(1, np.int64)
                                yield bulk.MessageBatch(topic, msgtype, raw, one, one + len(raw), one + rec.log_time,
                                                        one + rec.publish_time)  # fmt: skip
                except Exception as exc:  # McapError, EOF, CRC, and zstd or struct errors from a cut-off chunk
                    self._stopped_at(f, exc)
            self._done_bytes += f.stat().st_size
            self._fh = None
        self._read_all = True

    def _stopped_at(self, f: Path, exc: Exception) -> None:
        """A read ends at damage: a killed writer leaves no summary and possibly half a chunk; all before it stands."""
        self.truncated = True
        what = (
            "an incomplete or corrupt"
            if isinstance(exc, (McapError, ValueError, EOFError, OSError))
            else "an unreadable"
        )
        self.problem = f"{f.name}: stopped at {what} record ({type(exc).__name__}: {exc})"

    def _add_record(self, schemas: dict[int, Schema], channels: dict[int, tuple[str, str]],
                    rec: Schema | Channel) -> None:  # fmt: skip
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        else:
            sch = schemas.get(rec.schema_id)
            self.topics[rec.topic] = sch.name if sch else ""
            channels[rec.id] = (rec.topic, self.topics[rec.topic])

    @property
    def expected_counts(self) -> dict[str, int] | None:
        """Messages per topic as metadata.yaml records them (None without metadata)."""
        if self.bag_metadata is None:
            return None
        try:
            return {t["topic_metadata"]["name"]: int(t["message_count"])
                    for t in self.bag_metadata.get("topics_with_message_count") or []}  # fmt: skip
        except (KeyError, TypeError, ValueError):
            return None

    def check_counts(self, counts: dict[str, int]) -> str:
        """After a full read: '' if the messages read match metadata.yaml, else what differs."""
        expected = self.expected_counts
        if expected is None:
            return ""
        diff = [f"{t}: {counts.get(t, 0)} of {n}" for t, n in sorted(expected.items()) if counts.get(t, 0) != n]
        diff += [f"{t}: {n}, not in metadata.yaml" for t, n in sorted(counts.items()) if t not in expected]
        return "messages read differ from metadata.yaml (" + "; ".join(diff[:4]) + ")" if diff else ""

    def peek_custom_data(self) -> dict[str, Any]:
        """:meth:`custom_data` before reading the messages: from metadata.yaml, or a pass over the metadata records only.

        The pass seeks over chunks and indexes, so it costs little even on a long bag. A damaged
        file gives what precedes the damage (the message read reports the damage itself).
        """
        custom = (self.bag_metadata or {}).get("custom_data")
        if isinstance(custom, dict) and custom:
            return {str(k).removeprefix("tplat."): _json_or_text(v) for k, v in custom.items()}
        found: dict[str, str] = {}
        for f in self.mcap_files:
            with open(f, "rb") as fh:
                try:
                    for _op, body in bulk.file_records(fh, keep=frozenset({0x0C})):
                        rec = bulk.read_record(0x0C, body)
                        found[rec.name] = rec.metadata.get("value", json.dumps(rec.metadata))
                except (ValueError, EOFError, OSError, McapError):
                    pass
        return {k.removeprefix("tplat."): _json_or_text(v) for k, v in found.items()}

    def custom_data(self) -> dict[str, Any]:
        """tplat's custom data (plant draw, scene) from the MCAP metadata records, parsed as JSON."""
        if not self._read_all:
            for _ in self.messages(topics=()):
                pass
        out = {}
        for k, v in self.metadata.items():
            key = k.removeprefix("tplat.")
            try:
                out[key] = json.loads(v)
            except json.JSONDecodeError:
                out[key] = v
        return out


def _json_or_text(v: Any) -> Any:
    if not isinstance(v, str):
        return v
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def bag_info(path: str | Path) -> dict[str, Any]:
    """Per topic: type, messages, first/last log time, rate; sequence gaps of sample blocks."""
    reader = BagReader(path)
    stats: dict[str, dict[str, Any]] = {}
    seqs: dict[str, list[int]] = {}
    for m in reader.messages():
        s = stats.setdefault(
            m.topic, {"type": m.msgtype, "count": 0, "first_ns": m.log_time_ns, "last_ns": m.log_time_ns}
        )
        s["count"] += 1
        s["first_ns"] = min(s["first_ns"], m.log_time_ns)
        s["last_ns"] = max(s["last_ns"], m.log_time_ns)
        if m.msgtype == "tplat_msgs/msg/AmplifierBlock":
            try:
                seqs.setdefault(m.topic, []).append(int(cdr.decode(m.msgtype, m.data)["sequence"]))
            except cdr.CdrError:
                s["undecodable"] = s.get("undecodable", 0) + 1
    for t, s in stats.items():
        dur = (s["last_ns"] - s["first_ns"]) / 1e9
        s["duration_s"] = dur
        s["rate_hz"] = (s["count"] - 1) / dur if dur > 0 else None
        if t in seqs:
            q = np.asarray(seqs[t], dtype=np.int64)
            d = np.diff(q)
            s["sequence_first"], s["sequence_last"] = int(q[0]), int(q[-1])
            s["lost_blocks"] = int(np.sum(d[d > 1] - 1))
            s["duplicated_or_reordered_blocks"] = int(np.sum(d <= 0))
            s["gaps"] = [[int(q[i]), int(q[i + 1])] for i in np.flatnonzero(d > 1)][:20]
    all_first = min((s["first_ns"] for s in stats.values()), default=0)
    all_last = max((s["last_ns"] for s in stats.values()), default=0)
    counts = {t: s["count"] for t, s in stats.items()}
    mismatch = reader.check_counts(counts)
    return {
        "path": str(reader.path),
        "files": [str(f) for f in reader.mcap_files],
        "size_bytes": sum(f.stat().st_size for f in reader.mcap_files),
        "duration_s": (all_last - all_first) / 1e9,
        "start_ns": all_first,
        "message_count": sum(s["count"] for s in stats.values()),
        "topics": stats,
        "truncated": reader.truncated,
        "problem": reader.problem,
        "metadata_matches_messages": reader.bag_metadata is not None and not mismatch,
        "metadata_problem": mismatch if reader.bag_metadata is not None else "no metadata.yaml",
        "ignored_files": [str(f) for f in reader.ignored_files],
    }


def format_info(info: dict[str, Any]) -> str:
    """Human-readable summary (like ``ros2 bag info``), with sequence gaps."""
    lines = [
        f"bag:        {info['path']}",
        f"size:       {info['size_bytes'] / 1e6:.2f} MB in {len(info['files'])} file(s)",
        f"duration:   {info['duration_s']:.3f} s",
        f"messages:   {info['message_count']}",
    ]
    if info["truncated"]:
        lines.append(f"truncated:  yes - {info['problem']} (all complete messages before it are listed)")
    if not info["metadata_matches_messages"]:
        lines.append(f"metadata:   {info['metadata_problem']}; counts below are from the MCAP data")
    elif info["truncated"]:
        lines.append("metadata:   matches the messages read: the writer did not close (killed), the data up to its "
                     "last flush is complete")  # fmt: skip
    for f in info.get("ignored_files", []):
        lines.append(f"ignored:    {f} (not named by metadata.yaml)")
    lines.append("topics:")
    for t, s in sorted(info["topics"].items()):
        rate = "n/a" if s["rate_hz"] is None else f"{s['rate_hz']:.1f} Hz"
        line = f"  {t:34s} {s['type']:42s} {s['count']:8d} msgs  {rate:>10s}"
        if "lost_blocks" in s:
            line += f"  seq {s['sequence_first']}..{s['sequence_last']}, lost {s['lost_blocks']}, dup/reordered {s['duplicated_or_reordered_blocks']}"
        lines.append(line)
    return "\n".join(lines)

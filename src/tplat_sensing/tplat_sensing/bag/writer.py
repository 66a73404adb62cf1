"""rosbag2-compatible MCAP bags, written without ROS.

Layout as rosbag2's MCAP storage writes it: a directory holding ``<name>_0.mcap``
(profile ``ros2``, one ``ros2msg`` schema per type, ``cdr`` channels whose
metadata carries ``offered_qos_profiles``, zstd-compressed chunks) and a
``metadata.yaml`` (rosbag2 metadata version 8, readable by Humble through Kilted).
Log time is the receive (or, offline, publish) time; publish time the send time.

Durability: :meth:`BagWriter.flush` closes the chunk in progress and flushes the
file, and the writer does so at least every ``flush_interval`` seconds of wall
time. ``metadata.yaml`` is rewritten at each flush, so a writer killed by SIGKILL
loses at most the last interval, and the rest stays readable.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from tplat_sensing.bag.mcap_write import McapWriter
from tplat_sensing.bag.schemas import schema_text

__all__ = ["BagWriter", "BagWriteError", "QOS_SENSOR_DATA", "QOS_RELIABLE"]


class BagWriteError(RuntimeError):
    """The bag cannot be written (target exists, unknown topic, ...)."""


def _qos_yaml(reliability: int, depth: int, durability: int = 2) -> str:
    inf = "    sec: 2147483647\n    nsec: 4294967295"
    return (
        f"- history: 1\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n"
        f"  deadline:\n{inf}\n  lifespan:\n{inf}\n  liveliness: 1\n  liveliness_lease_duration:\n{inf}\n"
        "  avoid_ros_namespace_conventions: false"
    )


#: rclpy's qos_profile_sensor_data: keep last 5, best effort, volatile.
QOS_SENSOR_DATA = _qos_yaml(reliability=2, depth=5)
#: keep last 10, reliable, volatile (rclpy's default).
QOS_RELIABLE = _qos_yaml(reliability=1, depth=10)


@dataclass
class _Topic:
    name: str
    msgtype: str
    channel_id: int
    qos: str
    count: int = 0


class BagWriter:
    """Write a rosbag2 MCAP bag directory.

    >>> with BagWriter("out/bag") as bag:                       # doctest: +SKIP
    ...     bag.add_topic("/tplat/voltage_command", "tplat_msgs/msg/VoltageCommand")
    ...     bag.write("/tplat/voltage_command", t_ns, cdr_bytes)
    """

    def __init__(self, directory: str | Path, *, overwrite: bool = False, chunk_size: int = 1 << 20,
                 flush_interval: float | None = None, atomic: bool = False) -> None:  # fmt: skip
        """``overwrite`` replaces an existing bag (only its own files: those its metadata.yaml names).

        ``atomic``: write into a hidden staging directory beside the target and move the files in
        at :meth:`close`, so that a killed writer leaves an existing bag as it was (offline
        writers). Without it the bag grows in place and stays readable up to the last flush
        (the recorder).
        """
        self.dir = Path(directory)
        self._old_files = self._existing_bag_files(overwrite)
        self.file_name = f"{self.dir.name}_0.mcap"
        self._atomic = atomic
        if atomic:
            self.dir.parent.mkdir(parents=True, exist_ok=True)
            self._stage = Path(tempfile.mkdtemp(prefix=f".{self.dir.name}.partial-", dir=self.dir.parent))
        else:
            for old in self._old_files:
                old.unlink(missing_ok=True)
            self.dir.mkdir(parents=True, exist_ok=True)
            self._stage = self.dir
        self._fh = open(self._stage / self.file_name, "wb")
        # the bytes of mcap's Writer (zstd chunks; chunk, message and metadata indexes) with a bulk path.
        # No attachment index: a bag has no attachments, and an empty index group leaves a summary
        # offset pointing at nothing (validators report SUMMARY_OFFSET_WITHOUT_GROUP)
        self._mcap = McapWriter(self._fh, chunk_size=chunk_size)
        self._mcap.start(profile="ros2", library="tplat")
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._custom: dict[str, str] = {}
        self._t_min: int | None = None
        self._t_max: int | None = None
        self._flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self._closed = False
        self._write_metadata()

    def _existing_bag_files(self, overwrite: bool) -> list[Path]:
        """The files of the bag already at the target that ``overwrite`` may remove; refuses anything else."""
        if not self.dir.exists():
            return []
        if not overwrite:
            raise BagWriteError(f"{self.dir} exists; not overwriting (use --force / overwrite=True)")
        if not self.dir.is_dir():
            raise BagWriteError(f"{self.dir} exists and is not a directory")
        meta = self.dir / "metadata.yaml"
        if not meta.is_file():
            if any(self.dir.iterdir()):
                raise BagWriteError(f"{self.dir} exists and is not a bag (no metadata.yaml); not deleting anything")
            return []
        try:
            names = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]["relative_file_paths"]
        except (yaml.YAMLError, KeyError, TypeError, OSError, UnicodeDecodeError):
            raise BagWriteError(f"{meta}: unreadable; not deleting anything in {self.dir}") from None
        own = [self.dir / str(n) for n in names if not Path(str(n)).is_absolute() and ".." not in Path(str(n)).parts]
        return [*own, meta]

    def add_topic(self, topic: str, msgtype: str, qos: str = QOS_SENSOR_DATA) -> None:
        """Register a topic of ``pkg/msg/Type`` (idempotent for the same type)."""
        if topic in self._topics:
            if self._topics[topic].msgtype != msgtype:
                raise BagWriteError(f"{topic}: already registered as {self._topics[topic].msgtype}")
            return
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._mcap.register_schema(msgtype, "ros2msg", schema_text(msgtype).encode())
        cid = self._mcap.register_channel(topic, "cdr", self._schemas[msgtype], {"offered_qos_profiles": qos})
        self._topics[topic] = _Topic(topic, msgtype, cid, qos)

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message."""
        try:
            t = self._topics[topic]
        except KeyError:
            raise BagWriteError(f"{topic}: not registered (add_topic first)") from None
        self._mcap.add_message(t.channel_id, log_time=int(log_time_ns), data=data,
                               publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                               sequence=t.count)  # fmt: skip
        t.count += 1
        self._t_min = log_time_ns if self._t_min is None else min(self._t_min, log_time_ns)
        self._t_max = log_time_ns if self._t_max is None else max(self._t_max, log_time_ns)
        if self._flush_interval is not None and time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def write_many(self, topics: list[str], topic_index: NDArray[np.integer], log_time_ns: NDArray[np.int64],
                   publish_time_ns: NDArray[np.int64], data: NDArray[np.uint8], offset: NDArray[np.int64],
                   length: NDArray[np.int64]) -> None:  # fmt: skip
        """Append messages i = 0..n-1 in this order: the bytes of n :meth:`write` calls.

        Message i is on ``topics[topic_index[i]]`` with payload ``data[offset[i] : offset[i] + length[i]]``.
        """
        n = len(topic_index)
        if n == 0:
            return
        try:
            ts = [self._topics[t] for t in topics]
        except KeyError as exc:
            raise BagWriteError(f"{exc.args[0]}: not registered (add_topic first)") from None
        idx = np.asarray(topic_index)
        channel = np.empty(n, np.uint16)
        seq = np.empty(n, np.int64)
        for k, t in enumerate(ts):
            sel = np.flatnonzero(idx == k)
            channel[sel] = t.channel_id
            seq[sel] = t.count + np.arange(len(sel))
            t.count += len(sel)
        log = np.asarray(log_time_ns, np.int64)
        self._mcap.add_messages(channel, log, publish_time_ns, seq, data, offset, length)
        lo, hi = int(log.min()), int(log.max())
        self._t_min = lo if self._t_min is None else min(self._t_min, lo)
        self._t_max = hi if self._t_max is None else max(self._t_max, hi)
        if self._flush_interval is not None and time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def set_custom_data(self, key: str, value: str | dict) -> None:
        """Key/value stored in metadata.yaml's custom_data and as an MCAP metadata record."""
        text = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
        self._custom[key] = text
        self._mcap.add_metadata(f"tplat.{key}", {"value": text})

    def flush(self) -> None:
        """Close the chunk in progress, flush the file and rewrite metadata.yaml."""
        self._mcap.flush()
        self._fh.flush()
        self._write_metadata()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._closed:
            return
        self._mcap.finish()
        self._fh.close()
        self._write_metadata()
        if self._atomic:  # the new bag is complete: only now does it replace the old one
            self.dir.mkdir(parents=True, exist_ok=True)
            keep = {self.dir / self.file_name, self.dir / "metadata.yaml"}
            for old in self._old_files:
                if old not in keep:
                    old.unlink(missing_ok=True)
            os.replace(self._stage / self.file_name, self.dir / self.file_name)
            os.replace(self._stage / "metadata.yaml", self.dir / "metadata.yaml")  # last: it makes the bag
            shutil.rmtree(self._stage, ignore_errors=True)
        self._closed = True

    def abort(self) -> None:
        """Stop without finishing: an atomic writer removes its staging directory, the old bag stays."""
        if self._closed:
            return
        self._fh.close()
        if self._atomic:
            shutil.rmtree(self._stage, ignore_errors=True)
        self._closed = True

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None or not self._atomic:
            self.close()  # in place: keep what was written (the recorder's kill safety)
        else:
            self.abort()

    @property
    def counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    def _write_metadata(self) -> None:
        start = self._t_min or 0
        duration = (self._t_max - self._t_min) if self._t_min is not None and self._t_max is not None else 0
        total = sum(t.count for t in self._topics.values())
        info = {
            "version": 8,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.file_name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": t.qos,
                        "type_description_hash": "",
                    },
                    "message_count": t.count,
                }  # fmt: skip
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],  # fmt: skip
            "custom_data": dict(self._custom),
            "ros_distro": "kilted",
        }
        tmp = self._stage / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self._stage / "metadata.yaml")

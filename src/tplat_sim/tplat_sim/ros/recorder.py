"""Recorder node: live topics to a rosbag2 MCAP bag, raw (no deserialization).

Discovers the topics under its namespace and ``/diagnostics`` (or the ones named), subscribes with
``raw=True`` using the publishers' reliability and durability, and writes the
CDR bytes as received, with log time = receive time. The bag is flushed every
0.5 s (chunk closed, file flushed, metadata.yaml rewritten), so a recorder
killed with SIGKILL loses at most the last half second. SIGINT/SIGTERM close
the bag cleanly. The latched ``rig/info`` message (scene, seeds, plant draw) is
stored in the bag's custom data as well, as ``tplat sim`` does. It publishes its own status on
``/diagnostics`` (1 Hz: messages written, topics, topics of a type it cannot record;
:func:`tplat_sensing.diagnostics.recorder_status`), which it records too.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from tplat_sensing.bag import cdr
from tplat_sensing.bag.schemas import schema_text
from tplat_sensing.bag.writer import QOS_RELIABLE, QOS_SENSOR_DATA, BagWriteError, BagWriter
from tplat_sensing.diagnostics import recorder_status
from tplat_sensing.ros import EXECUTORS
from tplat_sensing.ros.diagnostics_pub import DiagnosticsPublisher
from tplat_sensing.ros.spin import new_executor

IGNORED = ("/rosout", "/parameter_events")
#: topics outside the namespace that a recording of a platform keeps: /diagnostics (every node's status
#: by ROS convention; with several platforms it holds all of theirs, told apart by name and hardware id)
SHARED = ("/diagnostics",)


def _msg_class(msgtype: str):
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class Recorder(Node):
    def __init__(self, out: Path, *, topics: list[str] | None, overwrite: bool) -> None:
        super().__init__("recorder")
        self.bag = BagWriter(out, overwrite=overwrite, chunk_size=256 * 1024, flush_interval=0.5)
        ns = self.get_namespace().rstrip("/")
        self.prefix = ns + "/" if ns else "/"
        self.wanted = None if not topics else {t if t.startswith("/") else f"{self.prefix}{t}" for t in topics}
        self.subs: dict[str, object] = {}
        self.count = 0
        self.create_timer(0.2, self._discover)
        self.diag = DiagnosticsPublisher(self)
        self._diag_count = 0
        self.create_timer(1.0, self._diagnostics)
        self._discover()

    def _diagnostics(self) -> None:
        """/diagnostics: what was written in the last second (tplat_sensing.diagnostics.recorder_status)."""
        fields = {"messages": self.count - self._diag_count, "messages_total": self.count,
                  "topics": sum(s is not None for s in self.subs.values()),
                  "skipped_topics": sum(s is None for s in self.subs.values())}  # fmt: skip
        self._diag_count = self.count
        self.diag.publish([recorder_status(fields, name=self.diag.name("bag"), hardware_id=self.diag.hardware_id)])

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or name.endswith(IGNORED) or not types:
                continue
            if self.wanted is not None and name not in self.wanted:
                continue
            if self.wanted is None and not (name.startswith(self.prefix) or name in SHARED):
                continue
            msgtype = types[0]
            try:
                schema_text(msgtype)
                cls = _msg_class(msgtype)
            except (FileNotFoundError, ModuleNotFoundError, AttributeError) as exc:
                self.get_logger().warning(f"{name}: type {msgtype} cannot be recorded ({exc}); skipped")
                self.subs[name] = None
                continue
            pubs = self.get_publishers_info_by_topic(name)
            if not pubs:
                continue
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
            qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)  # fmt: skip
            self.bag.add_topic(name, msgtype, QOS_RELIABLE if reliable else QOS_SENSOR_DATA)
            self.subs[name] = self.create_subscription(
                cls, name, lambda data, n=name, t=msgtype: self._on(n, t, data), qos, raw=True
            )
            self.get_logger().info(f"recording {name} [{msgtype}]")

    def _on(self, topic: str, msgtype: str, data: bytes) -> None:
        self.bag.write(topic, time.time_ns(), data)
        self.count += 1
        if topic.endswith("/rig/info") and msgtype == "std_msgs/msg/String":
            try:
                info = json.loads(cdr.decode(msgtype, data)["data"])
                for key in ("plant", "run"):
                    if key in info:
                        self.bag.set_custom_data(key, info[key])
            except (cdr.CdrError, json.JSONDecodeError, KeyError):
                self.get_logger().warning("rig/info is not valid JSON; stored as a message only")

    def close(self) -> None:
        self.bag.close()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ros_args = argv[argv.index("--ros-args") :] if "--ros-args" in argv else []
    own = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    ap = argparse.ArgumentParser(prog="tplat record", description="record live topics into a rosbag2 MCAP bag")
    ap.add_argument("out", help="bag directory to create")
    ap.add_argument("--topics", nargs="*", help="topics to record (default: all under the namespace)")
    ap.add_argument("--force", action="store_true", help="overwrite an existing bag directory")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0 = until interrupted)")
    ap.add_argument("--executor", choices=EXECUTORS, default="events",
                    help="rclpy's EventsExecutor (C++; default) or the SingleThreadedExecutor")  # fmt: skip
    args = ap.parse_args(own)

    stop = threading.Event()

    def _stop(_sig: int, _frame: object) -> None:
        stop.set()

    # SIGINT and SIGTERM end the loop between two callbacks: the bag is closed cleanly and no write is
    # cut in half. rclpy's own SIGINT handler is off: it shut the context down at any point, and a
    # shutdown between the rclpy.ok() check and spin_once made the wait set fail (RCLError, exit 1)
    # instead of a clean close (seen under load in the live tests).
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    rclpy.init(args=["recorder", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = Recorder(Path(args.out), topics=args.topics, overwrite=args.force)
        t_end = time.monotonic() + args.duration if args.duration > 0 else None
        print(f"recorder: writing {args.out}", flush=True)
        # one executor for the whole run: rclpy.spin_once(node) adds the node to the global executor and
        # removes it again on every call, which rebuilds the executor's node set once per message
        executor = new_executor(args.executor)
        executor.add_node(node)
        try:
            while not stop.is_set() and rclpy.ok() and (t_end is None or time.monotonic() < t_end):
                executor.spin_once(timeout_sec=0.1)
        finally:
            executor.remove_node(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagWriteError as exc:
        print(f"tplat record: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.close()
            print(f"recorder: closed {args.out} ({node.count} messages)", flush=True)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

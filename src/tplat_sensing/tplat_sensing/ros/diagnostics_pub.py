"""/diagnostics for a node: :class:`tplat_sensing.diagnostics.Status` as diagnostic_msgs/DiagnosticArray."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from tplat_sensing.diagnostics import Status

__all__ = ["DiagnosticsPublisher"]


class DiagnosticsPublisher:
    """Publishes statuses on the absolute ``/diagnostics`` (ROS convention: one topic for all nodes).

    Status names are ``<namespace>/<node>: <what>`` and the hardware id is the platform's
    namespace, so a monitor tells the platforms and their nodes apart.
    """

    def __init__(self, node: Node, event_callbacks: object | None = None) -> None:
        self.node = node
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10, event_callbacks=event_callbacks)
        ns = node.get_namespace().strip("/")
        self.prefix = f"{ns}/{node.get_name()}" if ns else node.get_name()
        self.hardware_id = ns or "tplat"

    def name(self, what: str) -> str:
        return f"{self.prefix}: {what}"

    def publish(self, statuses: list[Status]) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        for s in statuses:
            msg.status.append(DiagnosticStatus(level=bytes([s.level]), name=s.name, message=s.message,
                                               hardware_id=s.hardware_id,
                                               values=[KeyValue(key=k, value=v) for k, v in s.values.items()]))  # fmt: skip
        self.pub.publish(msg)

"""The ``main`` of every tplat node: init, spin, clean shutdown, clear errors (ros2/examples style)."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from tplat_sensing.calibration import CalibrationError
from tplat_sensing.params import ParameterError

#: Configuration errors a node reports in one line (exit status 2) instead of a traceback.
CONFIG_ERRORS: tuple[type[BaseException], ...] = (ParameterError, CalibrationError, ValueError)


def run_node(factory: Callable[[], Node], name: str, args: list[str] | None = None,
             spin: Callable[[Node], None] = rclpy.spin) -> int:  # fmt: skip
    """Create the node with ``factory`` and spin it until Ctrl-C/SIGTERM; returns the exit status."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        spin(node)
        code = getattr(node, "exit_code", 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except CONFIG_ERRORS as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code

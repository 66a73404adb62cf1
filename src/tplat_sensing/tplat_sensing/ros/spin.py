"""The ``main`` of every tplat node: init, spin, clean shutdown, clear errors (ros2/examples style).

SIGINT and SIGTERM set a stop flag that the spin loop checks between callbacks; rclpy's own
signal handler is off. That handler shut the context down at any moment, and a shutdown
between the executor's ``ok()`` check and building its wait set raised ``RCLError`` (exit 1)
instead of a clean stop. Seen under load in the live tests, in ``rclpy.spin`` itself.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from tplat_sensing.params import ParameterError
from tplat_sensing.ros import EXECUTORS
from tplat_sensing.ros.managed import CONFIG_ERRORS, ManagedNode


class ConfigureFailed(Exception):
    """A managed node started with ``autostart`` could not configure (its message says why)."""


def make_executor(node: Node) -> Executor:
    """The node's executor: its ``executor`` parameter (managed nodes; default ``events``), else single-threaded.

    rclpy's EventsExecutor (experimental, C++) dispatches without rebuilding a wait set in Python per
    wake-up: 17-21 against 127-136 us of CPU per spin_once on the sensing node, and the node's CPU in
    alternating 60 s soaks 0.32-0.39 against 0.51-0.52 of a core (docs/design-notes.md sec. 20).
    """
    kind = node.get_parameter("executor").value if node.has_parameter("executor") else "single"
    return new_executor(kind, node.context)


def new_executor(kind: str, context: Context | None = None) -> Executor:
    """An executor by name (``EXECUTORS``): ``events`` (rclpy's EventsExecutor) or ``single``."""
    if kind not in EXECUTORS:
        raise ParameterError(f"executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin_until_stopped(node: Node, stop: threading.Event, done: Callable[[], bool] = lambda: False) -> None:
    """Run the node's callbacks until ``stop`` is set (a signal), ``done()`` or the context ends."""
    executor = make_executor(node)
    executor.add_node(node)
    try:
        while not stop.is_set() and not done() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)


def run_node(factory: Callable[[], Node], name: str, args: list[str] | None = None,
             spin: Callable[[Node, threading.Event], None] = spin_until_stopped) -> int:  # fmt: skip
    """Create the node with ``factory`` and spin it until Ctrl-C/SIGTERM; returns the exit status.

    A :class:`~tplat_sensing.ros.managed.ManagedNode` with ``autostart`` (the default) is configured
    and activated first; a failed configure ends the node with status 2 and its reason. Without
    ``autostart`` it waits, unconfigured, for a lifecycle manager (``tplat run``).
    """
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _s, _f: stop.set())
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = factory()
        if isinstance(node, ManagedNode) and node.get_parameter("autostart").value:
            if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise ConfigureFailed(node.configure_error or "configure failed")
            node.trigger_activate()
        spin(node, stop)
        code = getattr(node, "exit_code", 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (*CONFIG_ERRORS, ConfigureFailed) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code

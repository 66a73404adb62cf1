"""Drive managed nodes through their lifecycle transitions: what ``tplat run`` and the tests use.

There is no ``ros2 lifecycle`` in the PyPI wheels; this calls the same services
(``<node>/change_state``, ``<node>/get_state``; lifecycle_msgs) from a small node of its own.
Transitions go to several nodes at once (their configures load kernels in parallel).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

__all__ = ["LifecycleClient", "TRANSITIONS", "lifecycle_session", "query"]

#: the transition labels of ROS 2's managed-node state machine that a manager sends
TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")


class LifecycleClient:
    """Service clients of managed nodes, by fully qualified name (e.g. ``/tplat/sensing``).

    ``alive()`` false (a node process died) ends any wait early.
    """

    def __init__(self, node: Node, alive: Callable[[], bool] = lambda: True) -> None:
        self.node, self.alive = node, alive
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self._change: dict[str, object] = {}
        self._get: dict[str, object] = {}

    def _clients(self, fqn: str) -> tuple:
        if fqn not in self._change:
            self._change[fqn] = self.node.create_client(ChangeState, f"{fqn}/change_state")
            self._get[fqn] = self.node.create_client(GetState, f"{fqn}/get_state")
        return self._change[fqn], self._get[fqn]

    def wait_for(self, fqns: list[str], timeout: float) -> list[str]:
        """Wait until every node's lifecycle services are there; returns the ones still missing."""
        deadline = time.monotonic() + timeout
        missing = list(fqns)
        while missing and time.monotonic() < deadline and self.alive():
            missing = [f for f in missing if not all(c.service_is_ready() for c in self._clients(f))]
            if missing:
                self.executor.spin_once(timeout_sec=0.05)
        return missing

    def wait_subscribed(self, topics: list[str], timeout: float) -> list[str]:
        """Wait until every topic has a subscriber on the graph (e.g. the recorder on each node's
        ``transition_event``, which is volatile: a subscriber that joins later misses the transitions);
        returns the topics still without one."""
        deadline = time.monotonic() + timeout
        missing = list(topics)
        while missing and time.monotonic() < deadline and self.alive():
            missing = [t for t in missing if self.node.count_subscribers(t) < 1]
            if missing:
                self.executor.spin_once(timeout_sec=0.05)
        return missing

    def _call(self, requests: dict[str, tuple[object, object]], timeout: float) -> dict[str, object | None]:
        futures = {f: client.call_async(req) for f, (client, req) in requests.items()}
        deadline = time.monotonic() + timeout
        while not all(fut.done() for fut in futures.values()) and time.monotonic() < deadline and self.alive():
            self.executor.spin_once(timeout_sec=0.05)
        return {f: (fut.result() if fut.done() else None) for f, fut in futures.items()}

    def change(self, fqns: list[str], transition: str, timeout: float = 120.0) -> dict[str, bool]:
        """Send ``transition`` (a label of :data:`TRANSITIONS`) to each node; True where it succeeded."""
        if transition not in TRANSITIONS:
            raise ValueError(f"transition must be one of {', '.join(TRANSITIONS)}, got {transition!r}")
        reqs = {}
        for f in fqns:
            req = ChangeState.Request()
            req.transition.label = transition
            reqs[f] = (self._clients(f)[0], req)
        return {f: bool(r is not None and r.success) for f, r in self._call(reqs, timeout).items()}

    def state(self, fqns: list[str], timeout: float = 10.0) -> dict[str, str | None]:
        """The current state label of each node ('unconfigured', 'inactive', 'active', 'finalized'), None if no answer."""
        reqs = {f: (self._clients(f)[1], GetState.Request()) for f in fqns}
        return {f: (r.current_state.label if r is not None else None) for f, r in self._call(reqs, timeout).items()}


@contextmanager
def lifecycle_session(name: str, alive: Callable[[], bool] = lambda: True) -> Iterator[LifecycleClient]:
    """A :class:`LifecycleClient` on a short-lived node ``<name>_<pid>`` in a context of its own (this
    process's signal handlers untouched), torn down on exit: what ``tplat run`` and ``tplat lifecycle`` use."""
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"{name}_{os.getpid()}", context=context)
    client = LifecycleClient(node, alive)
    try:
        yield client
    finally:
        client.executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def query(fqn: str, transition: str | None = None, timeout: float = 10.0) -> tuple[str | None, bool]:
    """``tplat lifecycle``: send ``transition`` (if any) to one node, then read its state.
    Returns (state label or None if the node did not answer, transition succeeded)."""
    with lifecycle_session("tplat_lifecycle") as client:
        if client.wait_for([fqn], timeout):
            return None, False
        ok = client.change([fqn], transition, timeout)[fqn] if transition else True
        return client.state([fqn], timeout)[fqn], ok

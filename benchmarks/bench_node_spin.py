"""Executor cost per wake-up of the sensing node, with and without QoS event handlers (side by side).

usage: python benchmarks/bench_node_spin.py [--spins 10000]
rclpy's SingleThreadedExecutor rebuilds its wait set from every entity of the node on each
wait, in Python: each subscription, service, timer and waitable (a publisher's default QoS
event handlers are two waitables). The sensing node wakes up at least once per amplifier block
(500/s). This builds the sensing node (configured, active) twice, once as it is (no event
handlers on its publishers and subscription: ``stages.quiet_pub``) and once with rclpy's
default handlers, adds an always-ready timer to each, and times ``spin_once``: microseconds of
CPU per wake-up, best of 3 (design notes sec. 16).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import rclpy
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor


def _spin_cost(node, spins: int) -> tuple[float, int]:
    node.create_timer(1e-7, lambda: None)  # always ready: every spin_once waits once and runs it
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    for _ in range(spins // 5):
        ex.spin_once(timeout_sec=0.1)
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        for _ in range(spins):
            ex.spin_once(timeout_sec=0.1)
        best = min(best, (time.process_time() - t0) / spins)
    ex.shutdown()
    n = sum(len(list(x)) for x in (node.subscriptions, node.services, node.timers, node.waitables, node.guards))
    return best * 1e6, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spins", type=int, default=10000)
    ap.add_argument("--out", default="out/bench/bench_node_spin.json")
    args = ap.parse_args()
    from tplat_sensing.ros import stages

    rclpy.init()
    res = {}
    try:
        for label, quiet in (("quiet (as built)", True), ("default event handlers", False)):
            if not quiet:  # the node's helpers hand out rclpy's defaults instead
                stages.quiet_pub = lambda: PublisherEventCallbacks()
                stages.quiet_sub = lambda: SubscriptionEventCallbacks()
            import importlib

            from tplat_sensing.ros import sensing_node

            importlib.reload(sensing_node)
            node = sensing_node.SensingNode()
            node.trigger_configure()
            node.trigger_activate()
            us, n = _spin_cost(node, args.spins)
            node.destroy_node()
            res[label] = {"us_per_spin": us, "wait_set_entities": n}
            print(f"sensing node, {label:24s}: {us:6.1f} us CPU per spin_once, {n} wait-set entities")
    finally:
        rclpy.shutdown()
    a, b = res["quiet (as built)"]["us_per_spin"], res["default event handlers"]["us_per_spin"]
    print(f"ratio default / quiet: {b / a:.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

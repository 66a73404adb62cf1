"""``tplat lifecycle NODE [TRANSITION]``: a managed node's state, and a transition sent to it (as ``ros2 lifecycle``).

There is no ros2cli in the PyPI wheels. This sends the lifecycle_msgs services through
:class:`tplat_sensing.ros.lifecycle_client.LifecycleClient`, in the environment's DDS domain
(``--domain-id`` overrides it), with discovery on this host unless ROS_AUTOMATIC_DISCOVERY_RANGE
says otherwise (:func:`tplat_sensing.network.ros_network_env`, as ``tplat run`` sets it for its nodes).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from tplat_sensing.cli.common import _add_network_args, _number
from tplat_sensing.params import ParameterError


def cmd_lifecycle(args: argparse.Namespace) -> int:
    from tplat_sensing.network import ros_network_env
    from tplat_sensing.ros.lifecycle_client import TRANSITIONS, query

    if args.transition and args.transition not in TRANSITIONS:
        raise ParameterError(f"transition must be one of {', '.join(TRANSITIONS)}, got {args.transition!r}")
    node_name = args.node if args.node.startswith("/") else "/" + args.node
    os.environ.update(ros_network_env(args.domain_id))  # read by rclpy.init in this process
    state, ok = query(node_name, args.transition, args.timeout)
    if state is None:
        print(f"tplat lifecycle: error: no managed node {node_name} answers (its change_state and get_state "
              f"services) within {args.timeout:g} s", file=sys.stderr)  # fmt: skip
        return 1
    print(f"{node_name}: {state}" + ("" if ok else f" ({args.transition} failed: see the node's log)"))
    return 0 if ok else 1


def register(sub: Any, groups: dict[str, Any]) -> None:
    """Add ``lifecycle`` to ``sub``."""
    lc = sub.add_parser("lifecycle", help="a managed node's state, or a transition sent to it (as ros2 lifecycle)")
    lc.add_argument("node", help="fully qualified node name, e.g. /tplat/sensing")
    lc.add_argument("transition", nargs="?", help="configure, activate, deactivate, cleanup or shutdown (none: "
                                                  "print the state)")  # fmt: skip
    lc.add_argument("--timeout", type=_number(0.1, 600.0, unit="s"), default=10.0,
                    help="seconds to wait for the node and its answer (0.1..600)")  # fmt: skip
    _add_network_args(lc)
    lc.set_defaults(func=cmd_lifecycle)

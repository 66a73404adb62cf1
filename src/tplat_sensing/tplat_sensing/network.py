"""The DDS environment of tplat's nodes and tools: discovery on this host unless the user opens it (README, "Network")."""

from __future__ import annotations

import os

__all__ = ["DISCOVERY_DEFAULT", "ros_network_env"]

#: ROS 2's default discovery reaches the whole subnet on domain 0: any host on the LAN could then
#: publish voltage_command to the amplifiers. tplat's launchers and tools keep discovery on this host
#: unless the user's environment says otherwise (README, "Network").
DISCOVERY_DEFAULT = "LOCALHOST"


def ros_network_env(domain_id: int | None = None, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for tplat's nodes: discovery on localhost unless set, and the DDS domain if given."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DISCOVERY_DEFAULT)
    if domain_id is not None:
        if not 0 <= int(domain_id) <= 232:
            raise ValueError(f"ROS domain id must be 0..232, got {domain_id}")
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    return env

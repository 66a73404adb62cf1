"""tplat_sim: simulated T-Platform rig and offline analysis tools."""

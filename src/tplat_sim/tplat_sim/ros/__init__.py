"""ROS 2 nodes of the simulated rig (thin wrappers over the pure-Python core)."""

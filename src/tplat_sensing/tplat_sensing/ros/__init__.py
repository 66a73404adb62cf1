"""ROS 2 nodes of tplat_sensing (thin wrappers over the estimators)."""

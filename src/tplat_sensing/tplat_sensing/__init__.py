"""tplat_sensing: T-Platform physics models (ROS-free core) and self-sensing."""

"""ROS 2 nodes of tplat_sensing (thin wrappers over the estimators).

This package module imports no rclpy: what the CLI needs of the nodes without starting ROS lives here.
"""

#: the executors a node or the recorder can spin in (:func:`tplat_sensing.ros.spin.new_executor`)
EXECUTORS = ("events", "single")

# Parameters of the controller node (tplat_sensing.ros.controller_node): sensorless control of one
# T-Platform on its estimated pose (tplat_sensing/control.py; docs/design-notes.md sec. 13).
# Run it under the platform's namespace, e.g.
#   python -m tplat_sensing.ros.controller_node --ros-args -r __ns:=/tplat --params-file config/controller.yaml
/**/controller:
  ros__parameters:
    # Nominal parameter set and calibration, as the sensing node's (empty calib = the committed one).
    params: genb
    calib: ''
    # sensorless: on pose/odometry (the EKF); camera: on camera/pose (the 120 fps stub, 8 ms latency);
    # openloop: feed-forward and switching voltages only (the pose judges the switch).
    controller: sensorless
    # Reference: a control scene's program (track_steps, track_sine, hold_under_push) or 'constant'
    # (alpha_reference_deg). A geometry_msgs/PoseStamped on pose_reference (alpha = its yaw) overrides it.
    program: track_steps
    alpha_reference_deg: 20.0
    # PI(D) in units of the well's static gain d(Delta v)/d(alpha) at the reference.
    kp: 3.0
    ki: 8.0
    kd: 0.0
    # [s] the camera's latency (controller: camera).
    camera_latency: 0.008
    # [s] a pose older than this on the wall clock when taken (the chain lags) is not acted on; 20 ms without
    # a pose that is acted on, and the watchdog ramps both DEAs to 0 V.
    max_pose_age: 0.1
    # false: start unconfigured and wait for a lifecycle manager (tplat run drives configure and activate);
    # true: configure and activate at start (a node run alone).
    autostart: true
    # The executor that spins the node: events (rclpy's EventsExecutor, C++: a third less CPU
    # in the sensing node) or single (the SingleThreadedExecutor).
    executor: events

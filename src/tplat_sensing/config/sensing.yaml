# Parameters of the sensing node: the lengths node and the pose node in one process
# (actuator-level sec. 5.1.1 + system-level sec. 5.1.2 self-sensing). What `tplat run` starts.
/**/sensing:
  ros__parameters:
    # Nominal parameter set (gena, genb or a YAML file) and calibration (all stages; see
    # `tplat calibrate all`); empty calib = the committed reference-robot calibration.
    params: genb
    calib: ''
    # --- actuator stage (as config/lengths.yaml)
    # true: use the uncalibrated SU map l = L_1 C / C_0 (3.57) instead of the calibrated (5.10).
    physics_map: false
    # RLS forgetting factor lambda; memory 1/(1-lambda) samples (0.98 = 5 ms at 10 kHz).
    forgetting: 0.98
    # RMS current difference [A] below which the RLS freezes (injection missing).
    min_excitation: 5.0e-05
    # Also publish dea/estimates (1 kHz); false saves one message per estimate.
    publish_estimates: true
    # Also publish pose/health (NIS and resets per pose) for the controller node; tplat run --controller sets it.
    publish_health: false
    # --- system stage (as config/pose.yaml)
    # ekf2: reduced 2-DoF model (4.26); ekf3: full 3-DoF model (4.19).
    estimator: ekf2
    # EKF2's optional random-walk states (design notes sec. 14): calibration (the calibration's
    # noise.ekf2_states, the states it chose for its robot), none, or a comma-separated subset of
    # force (d_x on q_x), moment (d_alpha on alpha: pushes, hysteresis), bias (each DEA's length).
    augment: calibration
    # Prediction integrator: euler, rk4, rk45, or sdirk (L-stable; use it for ekf3 at 1 kHz).
    integrator: rk4
    # Integration rate [Hz]; the filter sub-steps between the 1 kHz length estimates.
    rate_hz: 1000.0
    # Normalised innovation squared above which an update is rejected (20 in a row re-acquire).
    gate: 50.0
    # Noise diagonals S_f (4 values for ekf2, 6 for ekf3) and S_h [m^2] (2 values) of (5.5);
    # [0.0] takes the values tuned for this configuration in the calibration (tplat tune).
    s_f: [0.0]
    s_h: [0.0]
    # Frames (REP 105): fixed platform base and the moving top plate.
    frame_id: base_link
    child_frame_id: top_plate
    # Write a JSON run summary (latency percentiles, CPU, counts) here at shutdown; '' = none (tplat soak sets it).
    summary_file: ''
    # false: start unconfigured and wait for a lifecycle manager (tplat run drives configure and activate);
    # true: configure and activate at start (a node run alone).
    autostart: true
    # The executor that spins the node: events (rclpy's EventsExecutor, C++: a third less CPU
    # in the sensing node) or single (the SingleThreadedExecutor).
    executor: events

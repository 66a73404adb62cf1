# Parameters of the pose node (system-level self-sensing, thesis sec. 5.1.2).
/**/pose:
  ros__parameters:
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
    # Nominal parameter set and calibration (all stages); empty calib = reference robot.
    params: genb
    calib: ''
    # Frames (REP 105): fixed platform base and the moving top plate.
    frame_id: base_link
    child_frame_id: top_plate

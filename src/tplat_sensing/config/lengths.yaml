# Parameters of the lengths node (actuator-level self-sensing, thesis sec. 5.1.1).
/**/lengths:
  ros__parameters:
    # Nominal parameter set: gena, genb or a parameter YAML file.
    params: genb
    # Calibration YAML with a length_map (5.10); empty = the committed reference-robot calibration.
    calib: ''
    # true: use the uncalibrated SU map l = L_1 C / C_0 (3.57) instead.
    physics_map: false
    # RLS forgetting factor lambda; memory 1/(1-lambda) samples (0.98 = 5 ms at 10 kHz).
    forgetting: 0.98
    # RMS current difference [A] below which the RLS freezes (injection missing).
    min_excitation: 5.0e-05
    # Publish every n-th injection period (1 = 1 kHz).
    output_decimation: 1
    # Frame id of the output header.
    frame_id: base_link

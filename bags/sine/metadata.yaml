rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  relative_file_paths:
  - sine_0.mcap
  duration:
    nanoseconds: 29998000000
  starting_time:
    nanoseconds_since_epoch: 1767225600002000000
  message_count: 52130
  topics_with_message_count:
  - topic_metadata:
      name: /tplat/amplifier/samples
      type: tplat_msgs/msg/AmplifierBlock
      serialization_format: cdr
      offered_qos_profiles: "- history: 1\n  depth: 5\n  reliability: 2\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: ''
    message_count: 15000
  - topic_metadata:
      name: /tplat/camera/dea_lengths
      type: tplat_msgs/msg/TrackedLengths
      serialization_format: cdr
      offered_qos_profiles: "- history: 1\n  depth: 5\n  reliability: 2\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: ''
    message_count: 3565
  - topic_metadata:
      name: /tplat/camera/pose
      type: geometry_msgs/msg/PoseWithCovarianceStamped
      serialization_format: cdr
      offered_qos_profiles: "- history: 1\n  depth: 5\n  reliability: 2\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: ''
    message_count: 3565
  - topic_metadata:
      name: /tplat/ground_truth/state
      type: tplat_msgs/msg/PlantState
      serialization_format: cdr
      offered_qos_profiles: "- history: 1\n  depth: 10\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: ''
    message_count: 30000
  compression_format: ''
  compression_mode: ''
  files:
  - path: sine_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600002000000
    duration:
      nanoseconds: 29998000000
    message_count: 52130
  custom_data:
    plant: '{"acceptance": {"accepted": true, "adjustments_tried": 89, "bistable":
      true, "sweep": {"holds_at_0v": [true, true], "switch_v": [2700.0, 2137.4550000000004]},
      "switch_from_negative_v": -2385.9375, "switch_from_positive_v": 1893.75, "wells_deg":
      [-13.945435397928689, 19.55878208790762]}, "adjustment_m": {"l_cr1": -5e-05,
      "l_cr2": 0.00025}, "attempt": 0, "bcm_params_si": {"A": 1.8629542625822508e-06,
      "C_1h": [382199.859199835, 87609.9485902289, -51088.72494501953], "C_2h": [256678.54251320733,
      115124.9227629577, -19.502584648592446], "E": 208541933988.11896, "I": 3.6647481571556805e-15,
      "J_H": 2.357058713418778e-06, "L_1": [0.02583234216986973, 0.025407281913405955],
      "L_3": [4.910876964389969e-05, 5.081678993481229e-05], "R_i": [0.0, 0.0], "R_o":
      [0.001602731217760218, 0.0015955374396313094], "a_1": 0.005134551320377644,
      "a_2": 0.0054132222540347365, "alpha_e": [0.768935619594716, 0.7660017579878011],
      "b_1": 0.007002976024683988, "b_2": 0.007049123303504469, "b_top": 0.0050584248027783964,
      "d_alpha": 9.094132340666704e-05, "d_x": 9.705207313463017e-05, "d_y": 107.19353741018539,
      "eps_0": 8.849999999999999e-12, "eps_r": 2.8, "eta_b": 0.7251925480012932, "eta_h":
      [19788.318511587873, 20054.222613732087], "g": 9.81, "l_b": 0.05340580418800461,
      "l_cr1": 0.0027682724615445, "l_cr2": 0.0022893881104500942, "m_H": 0.012081222609534141,
      "name": "genb-plant1", "tau_y": -13.37, "v_1": 0.008042265797378415, "v_2":
      0.008254080338999652, "w_1": 0.009803395296304605, "w_2": 0.009598580249070718},
      "elastica": {"bcm_switch_v": [-2385.9375, 1893.75], "bcm_wells_deg": [-13.945435397928689,
      19.55878208790762], "ei_scale": 2.123, "evaluations": 4, "initial_well_q": [-0.007520728487205557,
      -0.0013636521162730543, 0.2772184957399768], "l_cr_shift_m": [-0.00011369463457716935,
      -8.457694855376464e-05], "segments": 20, "switch_v": [-2410.9375, 1914.0625],
      "wells_deg": [-9.783371522944817, 15.883449808866002]}, "elastica_rejected":
      [], "fidelity": {"assembly": true, "backbone": "elastica", "cap_direction":
      0.005, "drift_time_s": 600.0, "elastica_ei_scale": 2.123, "hysteresis": true,
      "hysteresis_scale": 1.0, "level": "realistic", "parasitic_drift": 0.005, "parasitic_fraction":
      0.03, "resistance_stretch_exponent": 2.0, "wide_draw": true}, "hysteresis":
      {"per_dea": [{"area_m2": 8.069957823741511e-06, "eta_p_pa": 27414.031484427545,
      "eta_v_pa_s": 194256806.8191699, "k_p_pa": 169600.5071584571, "k_v_pa": 0.02881104036880936},
      {"area_m2": 7.997677206278588e-06, "eta_p_pa": 18410.76985367209, "eta_v_pa_s":
      130459373.14577569, "k_p_pa": 113900.64632172514, "k_v_pa": 0.019348975862098796}],
      "scale": 1.0, "source": "Table 3.6, Maxwell-Lion column"}, "mismatch": {"damping_rel":
      0.1, "offset": 0.0002, "yeoh_rel": 0.05}, "nominal": "genb", "plant_seed": 1,
      "raw_acceptance": {"accepted": false, "bistable": false, "switch_from_negative_v":
      null, "switch_from_positive_v": null, "wells_deg": [-22.950397303604742]}, "raw_params_si":
      {"A": 1.8629542625822508e-06, "C_1h": [382199.859199835, 87609.9485902289, -51088.72494501953],
      "C_2h": [256678.54251320733, 115124.9227629577, -19.502584648592446], "E": 208541933988.11896,
      "I": 3.6647481571556805e-15, "J_H": 2.357058713418778e-06, "L_1": [0.02583234216986973,
      0.025407281913405955], "L_3": [4.910876964389969e-05, 5.081678993481229e-05],
      "R_i": [0.0, 0.0], "R_o": [0.001602731217760218, 0.0015955374396313094], "a_1":
      0.005134551320377644, "a_2": 0.0054132222540347365, "alpha_e": [0.768935619594716,
      0.7660017579878011], "b_1": 0.007002976024683988, "b_2": 0.007049123303504469,
      "b_top": 0.0050584248027783964, "d_alpha": 9.094132340666704e-05, "d_x": 9.705207313463017e-05,
      "d_y": 107.19353741018539, "eps_0": 8.849999999999999e-12, "eps_r": 2.8, "eta_b":
      0.7251925480012932, "eta_h": [19788.318511587873, 20054.222613732087], "g":
      9.81, "l_b": 0.05340580418800461, "l_cr1": 0.0028182724615445002, "l_cr2": 0.0020393881104500944,
      "m_H": 0.012081222609534141, "name": "genb-plant1", "tau_y": -13.37, "v_1":
      0.008042265797378415, "v_2": 0.008254080338999652, "w_1": 0.009803395296304605,
      "w_2": 0.009598580249070718}, "tolerance_draw": {"A": 1.8629542625822508e-06,
      "E": 208541933988.11896, "I": 3.6647481571556805e-15, "J_H": 2.357058713418778e-06,
      "L_1": [0.02583234216986973, 0.025407281913405955], "L_3": [4.910876964389969e-05,
      5.081678993481229e-05], "R_o": [0.001602731217760218, 0.0015955374396313094],
      "alpha_e": [0.768935619594716, 0.7660017579878011], "b_top": 0.0050584248027783964,
      "eta_b": 0.7251925480012932, "l_b": 0.05340580418800461, "l_cr1": 0.0028182724615445002,
      "l_cr2": 0.0020393881104500944, "m_H": 0.012081222609534141}, "true_params_si":
      {"A": 1.8629542625822508e-06, "C_1h": [382199.859199835, 87609.9485902289, -51088.72494501953],
      "C_2h": [256678.54251320733, 115124.9227629577, -19.502584648592446], "E": 208541933988.11896,
      "I": 3.6647481571556805e-15, "J_H": 2.357058713418778e-06, "L_1": [0.02583234216986973,
      0.025407281913405955], "L_3": [4.910876964389969e-05, 5.081678993481229e-05],
      "R_i": [0.0, 0.0], "R_o": [0.001602731217760218, 0.0015955374396313094], "a_1":
      0.005134551320377644, "a_2": 0.0054132222540347365, "alpha_e": [0.768935619594716,
      0.7660017579878011], "b_1": 0.007002976024683988, "b_2": 0.007049123303504469,
      "b_top": 0.0050584248027783964, "d_alpha": 9.094132340666704e-05, "d_x": 9.705207313463017e-05,
      "d_y": 107.19353741018539, "eps_0": 8.849999999999999e-12, "eps_r": 2.8, "eta_b":
      0.7251925480012932, "eta_h": [19788.318511587873, 20054.222613732087], "g":
      9.81, "l_b": 0.05340580418800461, "l_cr1": 0.002654577826967331, "l_cr2": 0.0022048111618963298,
      "m_H": 0.012081222609534141, "name": "genb-plant1", "tau_y": -13.37, "v_1":
      0.008042265797378415, "v_2": 0.008254080338999652, "w_1": 0.009803395296304605,
      "w_2": 0.009598580249070718}}'
    run: '{"adc": {"current_bits": 16, "current_noise": 1e-06, "current_range": 0.005,
      "sample_rate": 10000.0, "voltage_bits": 16, "voltage_noise": 0.5, "voltage_range":
      3300.0}, "amplifier": {"bandwidth_hz": 500.0, "command_timeout": 0.25, "injection_amplitude":
      100.0, "injection_frequency": 1000.0, "injection_off": [], "slew_rate": 200000.0,
      "v_max": 3000.0, "v_min": 0.0}, "block_size": 20, "camera": {"dot_baseline":
      0.0193, "drop_probability": 0.01, "latency": 0.008, "mm_per_px": 0.2, "noise_px":
      0.1, "rate": 120.0}, "electrical": {"cap_deviation": [0.0, 0.02, 0.0], "cap_deviation_vref":
      3000.0, "leakage_resistance": null, "series_resistance": [2000.0, 2000.0]},
      "epoch_ns": 1767225600000000000, "fidelity": {"assembly": true, "backbone":
      "elastica", "cap_direction": 0.005, "drift_time_s": 600.0, "elastica_ei_scale":
      2.123, "hysteresis": true, "hysteresis_scale": 1.0, "level": "realistic", "parasitic_drift":
      0.005, "parasitic_fraction": 0.03, "resistance_stretch_exponent": 2.0, "wide_draw":
      true}, "namespace": "tplat", "plant_seed": 1, "raw_draw": false, "scene": {"description":
      "Calibration sine, Delta v = 3 kV sin(2 pi 0.1 Hz t), 30 s", "duration": 30.0,
      "fidelity": "realistic", "name": "sine", "outputs": ["amplifier", "camera",
      "ground_truth"], "params": "genb", "program": {"dv": {"amplitude": 3000.0, "frequency":
      0.1, "type": "sine"}}}, "seed": 0}'
  ros_distro: kilted

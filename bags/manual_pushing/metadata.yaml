rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  relative_file_paths:
  - manual_pushing_0.mcap
  duration:
    nanoseconds: 21998000000
  starting_time:
    nanoseconds_since_epoch: 1767225600002000000
  message_count: 38232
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
    message_count: 11000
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
    message_count: 2616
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
    message_count: 2616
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
    message_count: 22000
  compression_format: ''
  compression_mode: ''
  files:
  - path: manual_pushing_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600002000000
    duration:
      nanoseconds: 21998000000
    message_count: 38232
  custom_data:
    plant: '{"mismatch": {"damping_rel": 0.1, "offset": 0.0002, "yeoh_rel": 0.05},
      "nominal": "genb", "plant_seed": 1, "true_params_si": {"A": 1.8799999999999998e-06,
      "C_1h": [382199.859199835, 87609.9485902289, -51088.72494501953], "C_2h": [256678.54251320733,
      115124.9227629577, -19.502584648592446], "E": 210000000000.0, "I": 3.52e-15,
      "J_H": 2.37e-06, "L_1": [0.02561, 0.02561], "L_3": [4.9999999999999996e-05,
      4.9999999999999996e-05], "R_i": [0.0, 0.0], "R_o": [0.00158, 0.00158], "a_1":
      0.005134551320377644, "a_2": 0.0054132222540347365, "alpha_e": [0.78, 0.78],
      "b_1": 0.007002976024683988, "b_2": 0.007049123303504469, "b_top": 0.005, "d_alpha":
      9.094132340666704e-05, "d_x": 9.705207313463017e-05, "d_y": 107.19353741018539,
      "eps_0": 8.849999999999999e-12, "eps_r": 2.8, "eta_b": 0.74, "eta_h": [19788.318511587873,
      20054.222613732087], "g": 9.81, "l_b": 0.05332, "l_cr1": 0.0027400000000000002,
      "l_cr2": 0.0020499999999999997, "m_H": 0.012, "name": "genb-plant1", "tau_y":
      -13.37, "v_1": 0.008042265797378415, "v_2": 0.008254080338999652, "w_1": 0.009803395296304605,
      "w_2": 0.009598580249070718}}'
    run: '{"adc": {"current_bits": 16, "current_noise": 1e-06, "current_range": 0.005,
      "sample_rate": 10000.0, "voltage_bits": 16, "voltage_noise": 0.5, "voltage_range":
      3300.0}, "amplifier": {"bandwidth_hz": 500.0, "command_timeout": 0.25, "injection_amplitude":
      100.0, "injection_frequency": 1000.0, "injection_off": [], "slew_rate": 200000.0,
      "v_max": 3000.0, "v_min": 0.0}, "block_size": 20, "camera": {"dot_baseline":
      0.0193, "drop_probability": 0.01, "latency": 0.008, "mm_per_px": 0.2, "noise_px":
      0.1, "rate": 120.0}, "electrical": {"cap_deviation": [0.0, 0.02, 0.0], "cap_deviation_vref":
      3000.0, "leakage_resistance": null, "series_resistance": [2000.0, 2000.0]},
      "epoch_ns": 1767225600000000000, "namespace": "tplat", "plant_seed": 1, "scene":
      {"description": "No voltage; horizontal pushes of +0.15, -0.15, +0.04, -0.04,
      +0.15 N (2 s each), 22 s", "disturbances": [{"duration": 2.0, "force_x": 0.15,
      "start": 1.0, "type": "push"}, {"duration": 2.0, "force_x": -0.15, "start":
      5.0, "type": "push"}, {"duration": 2.0, "force_x": 0.04, "start": 9.0, "type":
      "push"}, {"duration": 2.0, "force_x": -0.04, "start": 13.0, "type": "push"},
      {"duration": 2.0, "force_x": 0.15, "start": 17.0, "type": "push"}], "duration":
      22.0, "name": "manual_pushing", "outputs": ["amplifier", "camera", "ground_truth"],
      "params": "genb", "program": {"dv": {"type": "constant", "value": 0.0}}}, "seed":
      0}'
  ros_distro: kilted

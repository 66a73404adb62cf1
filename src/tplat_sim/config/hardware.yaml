# Parameters of the hardware node (simulated HV amplifiers). Use with:
#   python -m tplat_sim.ros.hardware_node --ros-args -r __ns:=/tplat --params-file src/tplat_sim/config/hardware.yaml
# Keyed "/**/hardware": the node named hardware in any namespace (a bare "hardware" matches only /hardware).
/**/hardware:
  ros__parameters:
    # Built-in scene name (sine, modulated_sine, steps, stairs, manual_pushing) or path to a scene YAML.
    scene: sine
    # Noise seed of the run (ADC and camera noise). Same scene + seeds = identical samples.
    seed: 0
    # Rig fidelity: '' (the scene's own), 'ideal' (the estimator's model) or 'realistic' (design notes sec. 12).
    fidelity: ''
    # Realistic rig: draw the robot without the assembly step (raw tolerances).
    raw_draw: false
    # Seed of the plant draw around the nominal parameters; 1 is the reference robot of the bags.
    plant_seed: 1
    # Override of the scene duration in seconds; 0.0 keeps the scene's own.
    duration: 0.0
    # Samples per AmplifierBlock message (10 kHz): 20 = 2 ms, see docs/design-notes.md sec. 6.
    block_size: 20
    # 'scene' follows the scene's voltage program; 'topic' follows <ns>/voltage_command
    # (clamped to 0..3 kV, NaN rejected, stale after 0.25 s: output ramps to 0 V).
    command_source: scene
    # Prefix of frame ids, e.g. 'tplat1/' for several platforms.
    frame_prefix: ''
    # true: publish camera/pose and camera/dea_lengths from the simulator's own camera stub
    # (what `tplat run` does); false: a camera node fed by ground_truth/state publishes them.
    camera: false
    # Seconds to wait before the first sample (after warming up the kernels).
    start_delay: 0.5
    # Start the sample clock only once amplifier/samples and ground_truth/state have this many subscribers.
    wait_for_subscribers: 0
    wait_for_truth_subscribers: 0
    # ... and these 'topic:count' subscriptions (e.g. the recorder on the other nodes' outputs; tplat run sets it).
    wait_for_topics: ['']
    # Seconds to wait for those subscribers; if they are still missing then, the node exits
    # with status 1 instead of starting a run without its consumers (tplat run passes 120).
    subscriber_timeout: 15.0
    # Voltage commands accepted per second (plus a burst of 50); a flood beyond it is dropped,
    # counted and logged once, so that it cannot delay the sample blocks.
    max_command_rate: 2000.0
    # false: start unconfigured and wait for a lifecycle manager (tplat run drives configure and activate);
    # true: configure and activate at start (a node run alone).
    autostart: true
    # The executor that spins the node: events (rclpy's EventsExecutor, C++: a third less CPU
    # in the sensing node) or single (the SingleThreadedExecutor).
    executor: events

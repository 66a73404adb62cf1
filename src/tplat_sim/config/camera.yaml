# Parameters of the camera node (optical tracking stub, 120 fps; evaluation only).
/**/camera:
  ros__parameters:
    # Scene (for its camera settings) and seeds: must match the hardware node's.
    scene: sine
    seed: 0
    plant_seed: 1
    # Rig fidelity and raw draw, as the hardware node's.
    fidelity: ''
    raw_draw: false
    # Prefix of frame ids, e.g. 'tplat1/'.
    frame_prefix: ''

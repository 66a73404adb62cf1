# Validation experiment ("Modulated Sine", Fig. 5.7a): a multi-modal sine on
# Delta v, the slow component switching the wells, the fast one (0.31 Hz)
# exciting the in-well dynamics; clipped to the 3 kV amplifier range.
name: modulated_sine
description: Multi-sine Delta v = 2.7 kV sin(2 pi 0.08 t) + 0.8 kV sin(2 pi 0.31 t), 30 s
duration: 30.0
params: genb
program:
  dv: {type: multisine, amplitudes: [2700.0, 800.0], frequencies: [0.08, 0.31], phases: [0.0, 0.7], clip: 3000.0}
outputs: [amplifier, camera, ground_truth]

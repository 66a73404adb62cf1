# Calibration experiment ("Sine", thesis Table 5.1, Fig. 4.12 row a): a slow
# alternating sine on the scalar input Delta v (4.29). At 0.1 Hz each half period
# (5 s) is long enough for the platform to switch wells (about 1.5 s, see
# docs/design-notes.md sec. 3), and the program sweeps both DEAs over 0..3 kV,
# which the length map (5.10) and the kinematic calibration need.
name: sine
description: Calibration sine, Delta v = 3 kV sin(2 pi 0.1 Hz t), 30 s
duration: 30.0
params: genb
program:
  dv: {type: sine, amplitude: 3000.0, frequency: 0.1}
outputs: [amplifier, camera, ground_truth]

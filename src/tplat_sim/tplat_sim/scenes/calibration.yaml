# A richer calibration experiment than `sine` (issue 10, part 1), for `tplat calibrate all`.
# `sine` alone has two gaps, both measured on drawn robots (docs/design-notes.md sec. 17):
# * high voltage only ever on a long DEA: at +-3 kV the platform is already in the well that DEA
#   pulls to, so the length map (5.10) is never seen at high voltage on a short DEA (a step from
#   the other well), and extrapolates there;
# * at 0.1 Hz the voltage stays above 2.5 kV for about 1.1 s per half period; a robot whose switch
#   takes longer (robot 3 of the ideal draw: 2.5 s at 3 kV) never reaches its other well, which is
#   then never calibrated.
# So: the sine of `sine` (20 s), then steps with 4 s holds at +-3 kV (both switches, both wells at
# 0 V held still, 3 kV on the short DEA) and partial steps within the wells (20 s), then both DEAs
# driven at once by sines of unrelated frequencies (each DEA's length moves at a fixed voltage of
# its own; 15 s). Measured across drawn robots: better than `sine` on the ideal rig (EKF2 p90 on the
# voltage scenes 0.21 mm / 0.18 deg against 0.31 / 0.24), worse in the median on the realistic rig
# (q_x 0.43-0.48 against 0.31-0.37 mm), so `sine` stays the default calibration scene; use this one
# when `calibrate all` warns that `sine` left a well unvisited.
name: calibration
description: Calibration experiment, 55 s - the sine of `sine` (20 s), +-3 kV steps held 4 s and +-2 kV steps (20 s), both DEAs driven independently (15 s)
duration: 55.0
params: genb
program:
  sequence:
    - {duration: 20.0, dv: {type: sine, amplitude: 3000.0, frequency: 0.1}}
    - duration: 20.0
      dv: {type: steps, times: [0, 4, 6, 10, 12, 14, 16, 18], values: [3000, 0, -3000, 0, 2000, 0, -2000, 0]}
    - duration: 15.0
      dea1: {type: sine, offset: 1500.0, amplitude: 1500.0, frequency: 0.13, phase: -1.5707963}
      dea2: {type: sine, offset: 1500.0, amplitude: 1500.0, frequency: 0.21, phase: -1.5707963}
outputs: [amplifier, camera, ground_truth]

# "Steps" (Fig. 5.7b): full and partial voltage steps on either DEA, 3 s each
# (twice the switching time). 2 kV is below the switching voltage of Table B.2
# (+2.5 / -1.9 kV), so the 2 kV steps move the platform within a well only
# (DEA 1) or switch it (DEA 2).
name: steps
description: Delta v steps 0, +3, 0, -3, 0, +2, 0, -2, +3 kV, 3 s each, 27 s
duration: 27.0
params: genb
program:
  dv: {type: steps, times: [0, 3, 6, 9, 12, 15, 18, 21, 24], values: [0, 3000, 0, -3000, 0, 2000, 0, -2000, 3000]}
outputs: [amplifier, camera, ground_truth]

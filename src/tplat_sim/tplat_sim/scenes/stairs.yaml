# "Stairs" (Fig. 5.7c): Delta v climbs to +3 kV, descends to -3 kV and back to 0
# in 750 V stairs of 1.5 s, crossing both switching voltages on the way.
name: stairs
description: Delta v staircase 0 -> +3 -> -3 -> 0 kV in 0.75 kV stairs of 1.5 s, 25.5 s
duration: 25.5
params: genb
program:
  dv:
    type: steps
    times: [0, 1.5, 3, 4.5, 6, 7.5, 9, 10.5, 12, 13.5, 15, 16.5, 18, 19.5, 21, 22.5, 24]
    values: [0, 750, 1500, 2250, 3000, 2250, 1500, 750, 0, -750, -1500, -2250, -3000, -2250, -1500, -750, 0]
outputs: [amplifier, camera, ground_truth]

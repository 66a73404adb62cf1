# "Manual Pushing" (Fig. 5.7d, 5.9): no voltage; a tool pushes the top plate.
# Each push is a 2 s raised-cosine pulse of horizontal force at the top plate's
# centre of mass. With Table B.2 a push of about 0.1 N is enough to flip the
# platform between its wells (our check), so +-0.15 N pulses switch it and the
# 0.04 N pulse only deflects it within a well. The open-loop model sees none of this.
name: manual_pushing
description: No voltage; horizontal pushes of +0.15, -0.15, +0.04, -0.04, +0.15 N (2 s each), 22 s
duration: 22.0
params: genb
program:
  dv: {type: constant, value: 0.0}
disturbances:
  - {type: push, start: 1.0, duration: 2.0, force_x: 0.15}
  - {type: push, start: 5.0, duration: 2.0, force_x: -0.15}
  - {type: push, start: 9.0, duration: 2.0, force_x: 0.04}
  - {type: push, start: 13.0, duration: 2.0, force_x: -0.04}
  - {type: push, start: 17.0, duration: 2.0, force_x: 0.15}
outputs: [amplifier, camera, ground_truth]

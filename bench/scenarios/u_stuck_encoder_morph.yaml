# Unforeseen fault (never in training): the left winch's encoder sticks in the circle, then the robot morphs to
# the rover, the sphere and back. The frame follows the winches; the tendon length input does not.
name: u_stuck_encoder_morph
kind: morph
description: "The left winch encoder sticks at 2 s; morphs circle -> rover -> sphere -> circle, standing still."
duration_s: 60
start_shape: circle
events:
  - {at_s: 2.0, fault: {stuck_encoder: left}}
  - {at_s: 5, morph: rover}
  - {at_s: 25, morph: sphere}
  - {at_s: 45, morph: circle}

# Morphing transitions, the paper's Fig. 6: rover to sphere and back, through the circle, standing still.
name: morph_rover_sphere
kind: morph
description: "Rover -> sphere -> rover -> circle -> sphere -> circle -> rover, standing still."
duration_s: 120
start_shape: rover
events:
  - {at_s: 3, morph: sphere}
  - {at_s: 23, morph: rover}
  - {at_s: 43, morph: circle}
  - {at_s: 63, morph: sphere}
  - {at_s: 83, morph: circle}
  - {at_s: 103, morph: rover}

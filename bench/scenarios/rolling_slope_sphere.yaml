# Rolling down a slope as a sphere: the circle stands on a 10 degree slope (+x downhill) with its wheels held,
# then curls into the sphere and rolls.
name: rolling_slope_sphere
kind: dynamic
description: "Circle on a 10 degree slope morphs into the sphere and rolls downhill."
duration_s: 30
ground_slope_deg: 10
start_shape: circle
events:
  - {at_s: 2, morph: sphere}

# Table I row (B) Static Rover: Both tendons reeled in to the rover shape, held still.
name: b_static_rover
kind: static
label: "(B) Static Rover"
description: "Both tendons reeled in to the rover shape, held still."
duration_s: 60
start_shape: rover

# Table I row (C) Static Sphere: Tendons reeled in to the sphere, held still.
name: c_static_sphere
kind: static
label: "(C) Static Sphere"
description: "Tendons reeled in to the sphere, held still."
duration_s: 60
start_shape: sphere

# Table I row (D) Static Intermediate w/ Tendon: An intermediate shape between rover and sphere, held still.
name: d_static_intermediate
kind: static
label: "(D) Static Intermediate w/ Tendon"
description: "An intermediate shape between rover and sphere, held still."
duration_s: 60
start_shape: intermediate

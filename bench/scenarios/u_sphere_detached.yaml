# Unforeseen fault (never in training): the sphere's right tendon comes off the frame; the frame half opens while
# the winch encoder still reports the sphere's length.
name: u_sphere_detached
kind: static
description: "Sphere shape whose right tendon detaches after 2 s; the encoder keeps the sphere's length."
duration_s: 60
start_shape: sphere
events:
  - {at_s: 2.0, fault: {detach_tendon: right}}

# Unforeseen fault (never in training): the rover's left tendon comes off the frame. The rover's tendons hold the
# frame far from its rest shape, so the frame springs much further than in Table I's (E), while the winch encoder
# still reports the rover's length. Scored against the ungated ablation in goatd eval.
name: u_rover_detached
kind: static
description: "Rover shape whose left tendon detaches after 2 s; the encoder keeps the rover's length."
duration_s: 60
start_shape: rover
events:
  - {at_s: 2.0, fault: {detach_tendon: left}}

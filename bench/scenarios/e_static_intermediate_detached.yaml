# Table I row (E): the intermediate shape of (D), then the left tendon comes off the frame. The winch encoder
# still reports the intermediate length while the frame springs back towards the circle: the case the belief
# encoder's gate exists for.
name: e_static_intermediate_detached
kind: static
label: "(E) Static Intermediate w/o Tendon"
description: "Intermediate shape whose left tendon detaches after 2 s; the encoder keeps the old length."
duration_s: 60
start_shape: intermediate
events:
  - {at_s: 2.0, fault: {detach_tendon: left}}

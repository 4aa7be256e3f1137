# Unforeseen fault (never in training, whose efficacies skip 0.45-0.65): the rear-left wheel delivers half of its
# goals, in the rover driving straight and in the circle turning on the spot.
name: u_wheel_half
kind: dynamic
description: "Rear-left wheel at 0.5: rover straight runs, then circle turns both ways."
duration_s: 60
start_shape: rover
events:
  - {at_s: 0, fault: {wheel_scale: {wheel: rear_left, factor: 0.5}}}
  - {at_s: 2, drive: {lin_m_s: 0.3}}
  - {at_s: 12, drive: {lin_m_s: 0.0}}
  - {at_s: 14, drive: {lin_m_s: -0.3}}
  - {at_s: 24, drive: {lin_m_s: 0.0}}
  - {at_s: 26, morph: circle}
  - {at_s: 36, drive: {yaw_rad_s: 0.8}}
  - {at_s: 46, drive: {yaw_rad_s: -0.8}}
  - {at_s: 56, drive: {yaw_rad_s: 0.0}}

# Unforeseen fault (never in training): both left wheels deliver 70 % of their goals. Driving straight, the
# robot curves right while the commands say straight; turning, it turns at another rate than commanded.
name: u_weak_side_forward
kind: dynamic
description: "Rover with both left wheels at 0.7: straight runs and turns; the motion is not what was commanded."
duration_s: 60
start_shape: rover
events:
  - {at_s: 0, fault: {wheel_scale: {wheel: front_left, factor: 0.7}}}
  - {at_s: 0, fault: {wheel_scale: {wheel: rear_left, factor: 0.7}}}
  - {at_s: 2, drive: {lin_m_s: 0.3}}
  - {at_s: 12, drive: {lin_m_s: 0.0}}
  - {at_s: 14, drive: {lin_m_s: -0.3}}
  - {at_s: 24, drive: {lin_m_s: 0.0}}
  - {at_s: 26, morph: circle}
  - {at_s: 36, drive: {yaw_rad_s: 0.6}}
  - {at_s: 46, drive: {yaw_rad_s: -0.6}}
  - {at_s: 56, drive: {yaw_rad_s: 0.0}}

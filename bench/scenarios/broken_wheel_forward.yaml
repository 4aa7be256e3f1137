# The paper's malfunctioning front-right motor: every velocity goal of that wheel is scaled by 0.75 while the
# robot drives straight (the 300 % travel experiment).
name: broken_wheel_forward
kind: dynamic
description: "Rover driving forward at 0.3 m/s with the front-right wheel delivering 75 % of its goal."
duration_s: 60
start_shape: rover
events:
  - {at_s: 0, fault: {wheel_scale: {wheel: front_right, factor: 0.75}}}
  - {at_s: 2, drive: {lin_m_s: 0.3}}
  - {at_s: 30, drive: {lin_m_s: -0.3}}
  - {at_s: 58, drive: {lin_m_s: 0.0}}

# Yawing in place closed loop: the circle and the rover turning at up to 1 rad/s both ways through the daemon's
# PID, which asks the wheels for more than eq. 4's mix wherever the ring slips (the circle yaws at ~60 % of 2v/W).
name: yaw_closed_loop
kind: dynamic
description: "Circle, then rover, turning on the spot at 0.4-1.0 rad/s both ways, closed loop, with stops."
duration_s: 120
start_shape: circle
closed_loop: true
events:
  - {at_s: 2, drive: {yaw_rad_s: 0.4}}
  - {at_s: 12, drive: {yaw_rad_s: 0.0}}
  - {at_s: 14, drive: {yaw_rad_s: 0.8}}
  - {at_s: 26, drive: {yaw_rad_s: -0.8}}
  - {at_s: 38, drive: {yaw_rad_s: 0.0}}
  - {at_s: 40, drive: {yaw_rad_s: -1.0}}
  - {at_s: 50, drive: {yaw_rad_s: 0.6}}
  - {at_s: 60, drive: {yaw_rad_s: 0.0}}
  - {at_s: 62, morph: rover}
  - {at_s: 74, drive: {yaw_rad_s: 0.8}}
  - {at_s: 86, drive: {yaw_rad_s: -0.8}}
  - {at_s: 98, drive: {lin_m_s: 0.3, yaw_rad_s: 0.4}}
  - {at_s: 108, drive: {lin_m_s: 0.0, yaw_rad_s: 0.0}}

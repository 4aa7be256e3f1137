# Table I row "Yawing in Place": the circle turning on the spot both ways at up to the paper's 1 rad/s.
name: g_yawing_in_place
kind: dynamic
label: "Yawing in Place"
description: "Circle shape turning on the spot, 0.2-1.0 rad/s both ways, with stops."
duration_s: 120
start_shape: circle
events:
  - {at_s: 2, drive: {yaw_rad_s: 0.3}}
  - {at_s: 12, drive: {yaw_rad_s: 0.0}}
  - {at_s: 14, drive: {yaw_rad_s: -0.3}}
  - {at_s: 24, drive: {yaw_rad_s: 0.0}}
  - {at_s: 26, drive: {yaw_rad_s: 0.6}}
  - {at_s: 36, drive: {yaw_rad_s: -0.6}}
  - {at_s: 46, drive: {yaw_rad_s: 0.0}}
  - {at_s: 48, drive: {yaw_rad_s: 1.0}}
  - {at_s: 58, drive: {yaw_rad_s: 0.0}}
  - {at_s: 60, drive: {yaw_rad_s: -1.0}}
  - {at_s: 70, drive: {yaw_rad_s: 0.0}}
  - {at_s: 72, morph: rover}
  - {at_s: 84, drive: {yaw_rad_s: 0.5}}
  - {at_s: 96, drive: {yaw_rad_s: -0.5}}
  - {at_s: 108, drive: {yaw_rad_s: 0.0}}

# Random teleoperation mixing everything: drives, turns, stops and morphs between all shapes, with knocks and a
# tendon that comes off and is put back. Each seed draws another session.
name: teleop_mixed
kind: mixed
description: "Random drive, yaw, stop and morph segments over every shape; knocks, a detached tendon, noise."
duration_s: 300
start_shape: circle
events:
  - {at_s: 60, fault: {knock: {force_n: [0, 40, 0], duration_s: 0.1}}}
  - {at_s: 120, fault: {detach_tendon: right}}
  - {at_s: 150, fault: {reattach_tendon: right}}
  - {at_s: 200, fault: {noise_burst: {scale: 8, duration_s: 3}}}
  - {at_s: 250, fault: {knock: {force_n: [30, -30, 0], duration_s: 0.1}}}
teleop:
  from_s: 1
  segment_min_s: 2
  segment_max_s: 8
  max_lin_m_s: 0.4
  max_yaw_rad_s: 1.0
  shapes: [circle, rover, intermediate, sphere]
  p_still: 0.25
  p_morph: 0.2

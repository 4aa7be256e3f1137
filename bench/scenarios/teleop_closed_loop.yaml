# Random teleoperation as the robot under goatd run is driven: every command through the daemon's PID and wheel
# limits on the true velocities (closed_loop), so the logged wheel commands carry the corrections a closed loop
# adds (the open-loop runs never show a command beyond the scenario's own mix).
name: teleop_closed_loop
kind: mixed
description: "Random drive, yaw, stop and morph segments in the circle, rover and intermediate shapes, closed loop."
duration_s: 300
start_shape: circle
closed_loop: true
events:
  - {at_s: 90, fault: {knock: {force_n: [0, -40, 0], duration_s: 0.1}}}
  - {at_s: 180, fault: {wheel_scale: {wheel: front_right, factor: 0.75}}}
  - {at_s: 240, fault: {wheel_scale: {wheel: front_right, factor: 1.0}}}
teleop:
  from_s: 1
  segment_min_s: 3
  segment_max_s: 10
  max_lin_m_s: 0.4
  max_yaw_rad_s: 1.0
  shapes: [circle, rover, intermediate]
  p_still: 0.2
  p_morph: 0.15

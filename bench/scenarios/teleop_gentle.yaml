# Another mix for the held-out set: slower, longer segments, circle and rover only.
name: teleop_gentle
kind: mixed
description: "Random teleoperation with long, slow segments between circle and rover only."
duration_s: 180
start_shape: rover
teleop:
  from_s: 1
  segment_min_s: 4
  segment_max_s: 12
  max_lin_m_s: 0.25
  max_yaw_rad_s: 0.6
  shapes: [circle, rover]
  p_still: 0.35
  p_morph: 0.15

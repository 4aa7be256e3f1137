# The default mix (bench/mixes/default.yaml) plus closed-loop driving (make train-closed-loop): the generator
# drives teleop_closed_loop and yaw_closed_loop through the daemon's PID and wheel limits, so the estimator sees
# the corrected wheel commands a robot under goatd run sends (beyond the open-loop mix: faster rims, commands that
# differ from the motion). About 71 minutes of training runs, balanced between static cases (~35 min: seven
# seeds each instead of five) and dynamic ones (~27 min open loop, ~9 min closed loop); the held-out set adds a
# closed-loop yaw run (~19 min).
name: closed_loop
train:
  - {scenario: a_static_circle, seeds: [1, 2, 3, 4, 5, 6, 7]}
  - {scenario: b_static_rover, seeds: [1, 2, 3, 4, 5, 6, 7]}
  - {scenario: c_static_sphere, seeds: [1, 2, 3, 4, 5, 6, 7]}
  - {scenario: d_static_intermediate, seeds: [1, 2, 3, 4, 5, 6, 7]}
  - {scenario: e_static_intermediate_detached, seeds: [1, 2, 3, 4, 5, 6, 7]}
  - {scenario: f_driving_forward, seeds: [1, 2]}
  - {scenario: g_yawing_in_place, seeds: [1, 2]}
  - {scenario: h_driving_forward_disturbed, seeds: [1, 2]}
  - {scenario: morph_rover_sphere, seeds: [1, 2]}
  - {scenario: rolling_slope_sphere, seeds: [1, 2]}
  - {scenario: teleop_mixed, seeds: [1, 2]}
  - {scenario: teleop_closed_loop, seeds: [1]}
  - {scenario: yaw_closed_loop, seeds: [1, 2]}
test:
  - {scenario: a_static_circle, seeds: [101]}
  - {scenario: b_static_rover, seeds: [101]}
  - {scenario: c_static_sphere, seeds: [101]}
  - {scenario: d_static_intermediate, seeds: [101]}
  - {scenario: e_static_intermediate_detached, seeds: [101]}
  - {scenario: f_driving_forward, seeds: [101]}
  - {scenario: g_yawing_in_place, seeds: [101]}
  - {scenario: h_driving_forward_disturbed, seeds: [101]}
  - {scenario: morph_rover_sphere, seeds: [101]}
  - {scenario: rolling_slope_sphere, seeds: [101]}
  - {scenario: teleop_gentle, seeds: [101]}
  - {scenario: yaw_closed_loop, seeds: [101]}

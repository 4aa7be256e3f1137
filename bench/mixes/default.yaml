# The default dataset (make data): about 52 minutes of training runs in the paper's balanced mix of static
# (held shapes, no drive: ~25 min) and dynamic cases (driving, yawing, disturbances, morphing, rolling, random
# teleoperation: ~27 min), and a held-out test set of other seeds and other scenario mixes (~17 min).
name: default
train:
  - {scenario: a_static_circle, seeds: [1, 2, 3, 4, 5]}
  - {scenario: b_static_rover, seeds: [1, 2, 3, 4, 5]}
  - {scenario: c_static_sphere, seeds: [1, 2, 3, 4, 5]}
  - {scenario: d_static_intermediate, seeds: [1, 2, 3, 4, 5]}
  - {scenario: e_static_intermediate_detached, seeds: [1, 2, 3, 4, 5]}
  - {scenario: f_driving_forward, seeds: [1, 2]}
  - {scenario: g_yawing_in_place, seeds: [1, 2]}
  - {scenario: h_driving_forward_disturbed, seeds: [1, 2]}
  - {scenario: morph_rover_sphere, seeds: [1, 2]}
  - {scenario: rolling_slope_sphere, seeds: [1, 2]}
  - {scenario: teleop_mixed, seeds: [1, 2]}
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

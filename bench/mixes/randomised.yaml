# The default mix (bench/mixes/default.yaml) with every training run randomised (bench/sim/randomisation.py:
# weak wheels, friction and slip, payload mass, IMU mounting and bias, current noise, slopes, knocks, teleoperation
# yaw up to control.max_yaw_rad_s), so that a wheel command no longer always gives the same motion; plus four
# randomised sessions of teleop_closed_loop (~20 min: random teleoperation with yaw up to 1 rad/s through the
# daemon's PID, and no detached tendon) for fast yaw under weak wheels. About 72 minutes of training runs.
# The held-out split keeps the default's held-out runs unchanged (Table I stays comparable with the default
# dataset's) and adds a randomised run of each of its scenarios with other seeds, reported apart from Table I
# (a randomised scenario is <name>_randomised, without a Table I label): ~34 minutes in all.
# Not in any training run (the evaluation's unforeseen faults): tendons detached in the rover or the sphere, a stuck
# winch encoder, both wheels of one side weak, a wheel at 0.45-0.65.
name: randomised
train:
  - {scenario: a_static_circle, seeds: [1, 2, 3, 4, 5], randomise: {}}
  - {scenario: b_static_rover, seeds: [1, 2, 3, 4, 5], randomise: {}}
  - {scenario: c_static_sphere, seeds: [1, 2, 3, 4, 5], randomise: {}}
  - {scenario: d_static_intermediate, seeds: [1, 2, 3, 4, 5], randomise: {}}
  - {scenario: e_static_intermediate_detached, seeds: [1, 2, 3, 4, 5], randomise: {}}
  - {scenario: f_driving_forward, seeds: [1, 2], randomise: {}}
  - {scenario: g_yawing_in_place, seeds: [1, 2], randomise: {}}
  - {scenario: h_driving_forward_disturbed, seeds: [1, 2], randomise: {}}
  - {scenario: morph_rover_sphere, seeds: [1, 2], randomise: {}}
  - {scenario: rolling_slope_sphere, seeds: [1, 2], randomise: {}}
  - {scenario: teleop_mixed, seeds: [1, 2], randomise: {}}
  - {scenario: teleop_closed_loop, seeds: [1, 2, 3, 4], randomise: {}}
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
  - {scenario: a_static_circle, seeds: [201], randomise: {}}
  - {scenario: b_static_rover, seeds: [201], randomise: {}}
  - {scenario: c_static_sphere, seeds: [201], randomise: {}}
  - {scenario: d_static_intermediate, seeds: [201], randomise: {}}
  - {scenario: e_static_intermediate_detached, seeds: [201], randomise: {}}
  - {scenario: f_driving_forward, seeds: [201], randomise: {}}
  - {scenario: g_yawing_in_place, seeds: [201], randomise: {}}
  - {scenario: h_driving_forward_disturbed, seeds: [201], randomise: {}}
  - {scenario: morph_rover_sphere, seeds: [201], randomise: {}}
  - {scenario: rolling_slope_sphere, seeds: [201], randomise: {}}
  - {scenario: teleop_gentle, seeds: [201], randomise: {}}
  # The unforeseen faults, nominal robot, three seeds each: goatd eval scores them apart, against the ablation.
  - {scenario: u_rover_detached, seeds: [301, 302, 303]}
  - {scenario: u_sphere_detached, seeds: [301, 302, 303]}
  - {scenario: u_stuck_encoder_morph, seeds: [301, 302, 303]}
  - {scenario: u_weak_side_forward, seeds: [301, 302, 303]}
  - {scenario: u_wheel_half, seeds: [301, 302, 303]}

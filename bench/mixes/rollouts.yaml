# DAgger's rollouts (make train): the dynamic scenarios of the randomised mix, each run driven by the daemon's own
# PID, width and wheel mixing on an estimator's outputs (bench/sim/play.py EstimatorDriver), so that training sees
# the states that estimator's own errors lead to in the loop it runs in. `goatd data --estimator PATH` picks the
# estimator (make train: the previous round's); the path below is the default. Other seeds than the randomised
# mix's, no held-out fault (the randomisation keeps them out), no test split: the held-out split is the randomised
# dataset's. About 36 simulated minutes.
name: rollouts
train:
  - {scenario: f_driving_forward, seeds: [11, 12], randomise: {}, estimator: policy/goat_estimator.pt}
  - {scenario: g_yawing_in_place, seeds: [11, 12], randomise: {}, estimator: policy/goat_estimator.pt}
  - {scenario: h_driving_forward_disturbed, seeds: [11, 12], randomise: {}, estimator: policy/goat_estimator.pt}
  - {scenario: teleop_mixed, seeds: [11, 12], randomise: {}, estimator: policy/goat_estimator.pt}
  - {scenario: teleop_closed_loop, seeds: [11, 12], randomise: {}, estimator: policy/goat_estimator.pt}
  - {scenario: yaw_closed_loop, seeds: [11, 12], randomise: {}, estimator: policy/goat_estimator.pt}

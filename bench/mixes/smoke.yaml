# A few seconds of each kind, for tests of the pipeline (not for training).
name: smoke
train:
  - {scenario: a_static_circle, seeds: [1], duration_s: 6}
  - {scenario: g_yawing_in_place, seeds: [1], duration_s: 8}
test:
  - {scenario: e_static_intermediate_detached, seeds: [101], duration_s: 6}

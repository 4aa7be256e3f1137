# Table I row "Driving Forwards w/ dist.": straight runs while the payload is knocked from the sides and the
# front, as a person pushing the robot in the lab would.
name: h_driving_forward_disturbed
kind: dynamic
label: "Driving Forwards w/ dist."
description: "Rover driving forward and back at 0.25 m/s while the payload is knocked."
duration_s: 120
start_shape: rover
events:
  - {at_s: 2, drive: {lin_m_s: 0.25}}
  - {at_s: 5, fault: {knock: {force_n: [0, 40, 0], duration_s: 0.1}}}
  - {at_s: 9, fault: {knock: {force_n: [0, -40, 0], duration_s: 0.1}}}
  - {at_s: 12, drive: {lin_m_s: -0.25}}
  - {at_s: 15, fault: {knock: {force_n: [30, 0, 0], duration_s: 0.2}}}
  - {at_s: 19, fault: {knock: {force_n: [0, 60, 0], duration_s: 0.05}}}
  - {at_s: 22, drive: {lin_m_s: 0.25}}
  - {at_s: 26, fault: {knock: {force_n: [-30, 30, 0], duration_s: 0.1}}}
  - {at_s: 32, drive: {lin_m_s: -0.25}}
  - {at_s: 36, fault: {knock: {force_n: [0, -50, 0], duration_s: 0.1}}}
  - {at_s: 42, drive: {lin_m_s: 0.25}}
  - {at_s: 45, fault: {noise_burst: {scale: 10, duration_s: 2}}}
  - {at_s: 48, fault: {knock: {force_n: [0, 30, 20], duration_s: 0.1}}}
  - {at_s: 52, drive: {lin_m_s: -0.25}}
  - {at_s: 56, fault: {knock: {force_n: [40, 0, 0], duration_s: 0.1}}}
  - {at_s: 62, drive: {lin_m_s: 0.0}}
  - {at_s: 64, fault: {knock: {force_n: [0, 50, 0], duration_s: 0.1}}}
  - {at_s: 68, drive: {lin_m_s: 0.25}}
  - {at_s: 72, fault: {knock: {force_n: [0, -40, 0], duration_s: 0.1}}}
  - {at_s: 78, drive: {lin_m_s: -0.25}}
  - {at_s: 82, fault: {knock: {force_n: [20, 40, 0], duration_s: 0.1}}}
  - {at_s: 88, drive: {lin_m_s: 0.25}}
  - {at_s: 92, fault: {knock: {force_n: [0, -60, 0], duration_s: 0.05}}}
  - {at_s: 98, drive: {lin_m_s: -0.25}}
  - {at_s: 102, fault: {knock: {force_n: [-40, 0, 0], duration_s: 0.1}}}
  - {at_s: 108, drive: {lin_m_s: 0.0}}

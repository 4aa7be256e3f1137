# Table I row "Driving Forwards": the rover driving straight at the paper's speeds, forward and back so that it
# stays inside a capture volume, with stops in between.
name: f_driving_forward
kind: dynamic
label: "Driving Forwards"
description: "Rover shape, straight runs at 0.1-0.4 m/s forward and back, with stops."
duration_s: 120
start_shape: rover
events:
  - {at_s: 2, drive: {lin_m_s: 0.2}}
  - {at_s: 10, drive: {lin_m_s: 0.0}}
  - {at_s: 12, drive: {lin_m_s: -0.2}}
  - {at_s: 20, drive: {lin_m_s: 0.0}}
  - {at_s: 22, drive: {lin_m_s: 0.4}}
  - {at_s: 27, drive: {lin_m_s: 0.0}}
  - {at_s: 29, drive: {lin_m_s: -0.4}}
  - {at_s: 34, drive: {lin_m_s: 0.0}}
  - {at_s: 36, drive: {lin_m_s: 0.1}}
  - {at_s: 50, drive: {lin_m_s: -0.1}}
  - {at_s: 64, drive: {lin_m_s: 0.3}}
  - {at_s: 70, drive: {lin_m_s: 0.0}}
  - {at_s: 72, drive: {lin_m_s: -0.3}}
  - {at_s: 78, drive: {lin_m_s: 0.0}}
  - {at_s: 80, morph: circle}
  - {at_s: 92, drive: {lin_m_s: 0.25}}
  - {at_s: 100, drive: {lin_m_s: -0.25}}
  - {at_s: 108, drive: {lin_m_s: 0.0}}

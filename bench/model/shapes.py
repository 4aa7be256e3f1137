"""The robot's named shapes as winch lengths: what to reel both cables to, and nothing else, to get each one.

The lengths are the winch encoders' paid-out length (the winch actuators' activation). They were measured on this
model (flat ground, at rest, reeled from the circle at full winch speed and left to settle), not on the robot;
bench/model/measure.py has the measures, tests/test_bench_model.py checks each shape against them. The paper's
letters: (A) circle, (B) rover, (C) sphere, (D) intermediate; (E) is (D)'s lengths with one tendon detached,
which is a fault, not a shape, and is left to the simulator.
"""

from __future__ import annotations

from bench.model.mjcf import winch_circle_length_m
from bench.model.params import DEFAULT

SHAPES: dict[str, tuple[float, float]] = {
    # (A) The built ring: cables paid out to their geometric length plus the slack, so the rods alone hold it.
    # W 0.70 m, 1.0 m across, flat (0.04 m tall).
    "circle": (winch_circle_length_m(DEFAULT), winch_circle_length_m(DEFAULT)),
    # (B) Swept in 5 mm steps for W = 0.50 m (1.13 m gave 0.503, 1.12 m 0.499, 1.10 m 0.490). Side nodes pulled
    # in, ring 1.2 m long, its front and back lifted into a shallow sled shape (0.22 m tall).
    "rover": (DEFAULT.winch_rover_length_m, DEFAULT.winch_rover_length_m),
    # (D) Half way, in shape, from rover to sphere: the side nodes are docked on the payload and the front and
    # back lobes stand up in a saddle, 0.9 m front to back and 0.52 m tall, W 0.375 m. Its roundness (0.42) is
    # what distinguishes it from both neighbours (0.18 and 0.85).
    "intermediate": (0.80, 0.80),
    # (C) Swept from 0.85 m down to 0.50 m in 2-5 cm steps for the roundest marker cloud: 0.63 m gave extents
    # 0.55 x 0.52 x 0.46 m (roundness 0.85), 0.48 m tall, the lobes folded over the payload until front and back
    # are 0.24 m apart. The cables pull ~155 N there, three quarters of the winches' stall force.
    "sphere": (0.63, 0.63),
}
"""Winch lengths (left, right) in metres for each named shape."""

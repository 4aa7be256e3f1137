"""Shape measurements of the simulated GOAT, shared by the model's tests and the simulator.

All take a compiled model and its data after mj_forward/mj_step, and read only site positions, i.e. what a
motion-capture system sees of the robot; none depends on the robot's heading, so they hold while it drives.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from bench.model.mjcf import NAMES

SPHERE_MIN_ROUNDNESS = 0.7
"""Smallest/largest principal extent of the 16 markers that counts as a sphere. A flat ring scores ~0.04, the
rover ~0.2 and the saddle between rover and sphere ~0.4; a perfectly round cloud of markers scores 1."""

SPHERE_MIN_HEIGHT_M = 0.4
"""Marker height extent that counts as a sphere: ten times the circle's (~0.04 m), and most of the ball's width,
so that a shape which is round only in its footprint does not pass."""


def site_positions(model: mujoco.MjModel, data: mujoco.MjData, names: tuple[str, ...]) -> NDArray[np.float64]:
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in names]
    return np.array(data.site_xpos[ids], dtype=np.float64)


def motor_width_m(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The paper's W: the distance between the mean of the left motors and the mean of the right motors."""
    fl, rl, rr, fr = site_positions(model, data, NAMES.motor_sites)
    return float(np.linalg.norm((fl + rl) / 2.0 - (fr + rr) / 2.0))


def ring_extents_m(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float]:
    """Front-to-back and left-to-right span of the ring, from the rod markers on its x and y axes."""
    front, back = site_positions(model, data, ("marker_front", "marker_back"))
    # Rod A's markers 1 and 4 sit at 90 and 270 degrees.
    left, right = site_positions(model, data, ("marker_rod_a_1", "marker_rod_a_4"))
    return float(np.linalg.norm(front - back)), float(np.linalg.norm(left - right))


@dataclass(frozen=True)
class MarkerExtents:
    """The 16 markers' spans along their own principal axes, largest first, and their span in world z."""

    principal_m: tuple[float, float, float]
    height_m: float

    @property
    def roundness(self) -> float:
        """Smallest over largest principal extent: 1 for a ball, near 0 for a flat ring."""
        return self.principal_m[2] / self.principal_m[0]


def marker_extents(model: mujoco.MjModel, data: mujoco.MjData) -> MarkerExtents:
    """Principal axes rather than world axes, so that a ball that has rolled or a rover that has turned measures
    the same as one that has not."""
    points = site_positions(model, data, NAMES.markers)
    centred = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    spans = np.ptp(centred @ axes.T, axis=0)
    largest_first = np.sort(spans)[::-1]
    return MarkerExtents(
        principal_m=(float(largest_first[0]), float(largest_first[1]), float(largest_first[2])),
        height_m=float(np.ptp(points[:, 2])),
    )


def is_sphere(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """The sphere criterion: round in all three directions and standing tall (see the two thresholds)."""
    extents = marker_extents(model, data)
    return extents.roundness >= SPHERE_MIN_ROUNDNESS and extents.height_m >= SPHERE_MIN_HEIGHT_M


def payload_clearance_m(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Height of the payload box's lowest corner above z = 0 (flat ground; negative means it is in the floor)."""
    geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, NAMES.payload_body)
    rotation = np.array(data.geom_xmat[geom]).reshape(3, 3)
    half = np.array(model.geom_size[geom])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    return float((np.array(data.geom_xpos[geom]) + corners @ rotation.T)[:, 2].min())

"""Every scenario stays physical for ten simulated minutes: no NaN, no explosion, the frame in one piece, the
payload inside it. The long runs are marked ``long`` and run on their own, on every core (``make test``).

``GOATD_STABILITY_S`` sets the simulated time: 600 s by default and in ``make test-long``; ``make test`` (CI) runs
60 s of each (the whole timeline of most scenarios), which keeps the suite within 15 minutes on a 2-core machine.
"""

from __future__ import annotations

import dataclasses
import os

import mujoco
import numpy as np
import pytest

from bench.model.mjcf import NAMES, ROD_MARKER_AZIMUTHS_DEG
from bench.model.params import DEFAULT
from bench.sim import scenario as scenarios
from bench.sim.play import play_open_loop
from bench.sim.robot import SimRobot

STABILITY_S = float(os.environ.get("GOATD_STABILITY_S", "600"))
MAX_MARKER_SPEED_M_S = 5.0
"""Far above anything the robot does (0.4 m/s driving; a rolling sphere on 10° reaches ~2 m/s); an unstable
step shows up as tens of m/s."""
ROD_SLACK = 1.1
"""Two markers on one rod are never further apart than the length of rod between them while it is whole (in any
shape); a torn weld or a stretched chain spreads them further. 10 % for the welds' softness."""

RING_RADIUS_M = DEFAULT.ring_radius_m
pytestmark = [pytest.mark.long, pytest.mark.timeout(max(120.0, STABILITY_S * 0.7))]


class Watch:
    def __init__(self, robot: SimRobot) -> None:
        m = robot.model
        self.payload = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, NAMES.payload_body)
        self.motors = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in NAMES.motor_sites]
        self.previous: np.ndarray | None = None
        self.checks = 0

    def __call__(self, robot: SimRobot, run_time_s: float) -> None:
        d = robot.data
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)), f"non-finite state at {run_time_s:.0f} s"
        markers = robot.marker_positions_m()
        if self.previous is not None:
            speed = np.linalg.norm(markers - self.previous, axis=1).max() / 1.0
            # Averaged over the check interval, so a high instantaneous speed needs sustained motion to fail.
            assert speed < MAX_MARKER_SPEED_M_S, f"markers moving at {speed:.1f} m/s at {run_time_s:.0f} s"
        self.previous = markers
        for rod, azimuths in ROD_MARKER_AZIMUTHS_DEG.items():
            ring = markers[[NAMES.markers.index(f"marker_rod_{rod}_{i}") for i in range(6)]]
            gaps = np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1)
            rod_between_m = np.radians(np.diff(azimuths, prepend=azimuths[-1] - 360.0)) * RING_RADIUS_M
            assert np.all(gaps < ROD_SLACK * rod_between_m), f"rod {rod} torn ({gaps} m) at {run_time_s:.0f} s"
        centre = d.site_xpos[self.motors].mean(axis=0)
        assert np.linalg.norm(d.xpos[self.payload] - centre) < 0.6, f"payload left the frame at {run_time_s:.0f} s"
        slope = robot.params.ground_slope_rad
        # Signed distance from the (possibly tilted, +x downhill) ground plane through the origin.
        clearance = (markers[:, 0] * np.sin(slope) + markers[:, 2] * np.cos(slope)).min()
        assert clearance > -0.05, f"markers below the ground at {run_time_s:.0f} s"
        self.checks += 1


@pytest.mark.parametrize("name", scenarios.available())
def test_scenario_stays_stable_for_ten_simulated_minutes(name: str) -> None:
    scenario = scenarios.load(name)
    # A random teleoperation keeps drawing segments for the whole run; a timed one holds its last commands.
    scenario = dataclasses.replace(scenario, duration_s=max(scenario.duration_s, STABILITY_S))
    watch: Watch | None = None

    def check(robot: SimRobot, run_time_s: float) -> None:
        nonlocal watch
        watch = watch or Watch(robot)
        watch(robot, run_time_s)

    play_open_loop(scenario, seed=1, seconds=STABILITY_S, check_every_s=1.0, check=check)
    assert watch is not None and watch.checks == round(STABILITY_S)

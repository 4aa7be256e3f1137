"""``python -m bench.render [--out DIR]``: PNG images of the simulated GOAT in each named shape.

Each shape is reached the way the robot reaches it (winches reeled from the circle, then left to settle) and
drawn offscreen by MuJoCo's renderer from an oblique and a top camera. Needs an OpenGL context without a
screen: MUJOCO_GL=egl (set here unless already set) works on this project's machines.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib.image
import mujoco
import numpy as np

from bench.model.measure import marker_extents, motor_width_m
from bench.model.shapes import SHAPES
from bench.sim.robot import SimRobot

VIEWS = {"oblique": (135.0, -25.0, 1.7), "top": (90.0, -89.0, 2.0)}
"""Camera azimuth (deg), elevation (deg), distance (m)."""


def render_shape(shape: str, out_dir: Path, *, detach_left: bool = False) -> list[Path]:
    robot = SimRobot()
    robot.settle_winches(SHAPES[shape], seconds=12.0)
    if detach_left:
        robot.detach_tendon(0)
        for _ in range(500):
            robot.advance(0.01)
    mujoco.mj_forward(robot.model, robot.data)
    name = f"{shape}_left_tendon_detached" if detach_left else shape
    extents = marker_extents(robot.model, robot.data)
    print(f"{name}: W {motor_width_m(robot.model, robot.data):.3f} m, marker extents {extents}", file=sys.stderr)
    paths = []
    # The far ground plane's shadow map speckles at this resolution; the shapes read better without shadows.
    robot.model.light_castshadow[:] = 0
    with mujoco.Renderer(robot.model, 480, 640) as renderer:
        centre = robot.marker_positions_m().mean(axis=0)
        for view, (azimuth, elevation, distance) in VIEWS.items():
            camera = mujoco.MjvCamera()
            camera.lookat[:] = centre
            camera.azimuth, camera.elevation, camera.distance = azimuth, elevation, distance
            renderer.update_scene(robot.data, camera)
            path = out_dir / f"shape_{name}_{view}.png"
            matplotlib.image.imsave(path, np.asarray(renderer.render()))
            paths.append(path)
    return paths


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.render", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/images", help="output directory (default docs/images)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for shape in SHAPES:
        for path in render_shape(shape, out):
            print(path)
    for path in render_shape("intermediate", out, detach_left=True):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Compiles the generated MJCF into a MuJoCo model and gives data that starts in the circle shape."""

from __future__ import annotations

import mujoco

from bench.model.mjcf import NAMES, build_mjcf
from bench.model.params import DEFAULT, GoatParams


def load_model(params: GoatParams = DEFAULT) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf(params))


def make_data(model: mujoco.MjModel) -> mujoco.MjData:
    """Data at the circle keyframe: the built pose with both winches paid out to the circle's cable length.

    Starting from mj_resetData instead would leave the winch activations at zero length, i.e. both winches
    yanking the ring's sides into the payload on the first step.
    """
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, NAMES.circle_keyframe)
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)
    return data

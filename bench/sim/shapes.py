"""The named shapes a scenario or a morph command may ask for, as winch tendon lengths."""

from __future__ import annotations

from bench.model.mjcf import winch_circle_length_m
from bench.model.params import DEFAULT, GoatParams

SHAPE_NAMES: tuple[str, ...] = ("circle", "rover", "sphere", "intermediate")


def tendon_lengths_m(name: str, params: GoatParams = DEFAULT) -> tuple[float, float]:
    """(left, right) paid-out lengths that hold the named shape."""
    circle = winch_circle_length_m(params)
    table = {
        "circle": circle,
        "rover": params.winch_rover_length_m,
        "intermediate": (circle + params.winch_rover_length_m) / 2.0,
        "sphere": params.winch_min_length_m,
    }
    length = table[name]
    return (length, length)

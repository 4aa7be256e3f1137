"""The robot's physics model: documented parameters, the MJCF built from them, and the compiled MjModel."""

from bench.model.build import load_model
from bench.model.params import DEFAULT, GoatParams

__all__ = ["DEFAULT", "GoatParams", "load_model"]

"""The commands the daemon hears, ``goat/<robot.id>/cmd/*``: their schemas and parsing.

* ``cmd/vel`` ``{"lin": m/s, "yaw": rad/s}``: the velocity command (clamped to the limits by the controller);
* ``cmd/morph`` ``{"shape": name}`` or ``{"tendon": [left m, right m]}``: a morph target;
* ``cmd/reset`` (any payload): reset the estimator's hidden state;
* ``cmd/reboot`` ``{"motor": role or ID}``: reboot one motor, which clears its hardware error.

Parsing is strict and separate from acting: a payload that is not exactly what its key's schema says raises
:class:`CommandRejected` here, and the controller counts and logs it without acting. That holds whatever the bytes
are: JSON nested deeper than Python's recursion limit, an integer too large for a float or with more digits than
``int`` parses, anything: no other exception leaves :func:`parse`. Nothing here knows Zenoh, so the rules can be
tested on bytes alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, Final, TypeVar

from goatd.base import jsonsafe
from goatd.base.errors import GoatdError

COMMANDS: Final = ("cmd/vel", "cmd/morph", "cmd/reset", "cmd/reboot")
"""The command keys under ``goat/<robot.id>/``."""
MAX_COMMAND_BYTES: Final = 4096
"""A command is a few dozen bytes; anything this large is not one and is refused unparsed."""


_T = TypeVar("_T")


class CommandRejected(GoatdError):
    """A command message that is not what its key's schema says (logged and counted, never acted on)."""


def parse(parser: Callable[[bytes], _T], payload: bytes) -> _T:
    """``parser(payload)``, with every failure a :class:`CommandRejected`: a payload from the network must never
    raise anything else into the loop (a RecursionError from JSON nested 1000 deep, an OverflowError from a
    400-digit number, a ValueError from one past ``sys.get_int_max_str_digits``)."""
    try:
        return parser(payload)
    except CommandRejected:
        raise
    except (RecursionError, MemoryError) as exc:
        raise CommandRejected(f"not a command: {type(exc).__name__}") from None
    except Exception as exc:
        raise CommandRejected(f"not a command: {type(exc).__name__}: {exc}") from None


def _object(payload: bytes, allowed: frozenset[str]) -> dict[str, Any]:
    if len(payload) > MAX_COMMAND_BYTES:
        raise CommandRejected(f"{len(payload)} bytes, more than {MAX_COMMAND_BYTES}")
    try:
        obj = jsonsafe.loads(payload)
    except (UnicodeDecodeError, ValueError) as exc:
        raise CommandRejected(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise CommandRejected(f"expected a JSON object, found {type(obj).__name__}")
    unknown = sorted(set(obj) - allowed)
    if unknown:
        raise CommandRejected(f"unknown key(s) {unknown} (expected {sorted(allowed)})")
    return obj


def _finite_number(obj: Mapping[str, Any], name: str) -> float:
    value = obj.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandRejected(f"{name!r} must be a finite number, found {short(value)}")
    try:
        number = float(value)  # an int past 1.8e308 raises OverflowError here
    except OverflowError:
        raise CommandRejected(f"{name!r} must be a finite number, found an integer too large for a float") from None
    if not math.isfinite(number):
        raise CommandRejected(f"{name!r} must be a finite number, found {value!r}")
    return number


def short(value: Any, limit: int = 80) -> str:
    """A value for a rejection message, cut short: the message goes to the log and diag."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # an int past the str-digits limit; a structure too deep to print
        return f"a {type(value).__name__}"
    return text if len(text) <= limit else text[:limit] + "..."


def parse_velocity(payload: bytes) -> tuple[float, float]:
    """``{"lin": m/s, "yaw": rad/s}`` -> (lin, yaw); both required and finite. Out-of-range values are clamped by
    the controller (a command just past a limit still drives); everything else is refused."""
    obj = _object(payload, frozenset({"lin", "yaw"}))
    return _finite_number(obj, "lin"), _finite_number(obj, "yaw")


def parse_morph(payload: bytes) -> tuple[str | None, tuple[float, ...] | None]:
    """``{"shape": name}`` or ``{"tendon": [left m, right m]}`` -> (shape, None) or (None, lengths). The names and
    ranges are checked against the config by ControlSettings.morph_target_m on the loop."""
    obj = _object(payload, frozenset({"shape", "tendon"}))
    if ("shape" in obj) == ("tendon" in obj):
        raise CommandRejected('expected exactly one of "shape" or "tendon"')
    if "shape" in obj:
        if not isinstance(obj["shape"], str):
            raise CommandRejected(f'"shape" must be a name, found {short(obj["shape"])}')
        return obj["shape"], None
    tendon = obj["tendon"]
    if not isinstance(tendon, list) or len(tendon) != 2:
        raise CommandRejected(f'"tendon" must be two lengths [left, right] in m, found {short(tendon)}')
    return None, tuple(_finite_number({"tendon": v}, "tendon") for v in tendon)


def parse_reboot(payload: bytes) -> str | int:
    """``{"motor": role}`` (``"wheel.front_left"``, ``"winch.right"``, ...) or ``{"motor": ID}`` -> the role or
    the ID; whether that motor is on the bus is checked by the controller."""
    obj = _object(payload, frozenset({"motor"}))
    motor = obj.get("motor")
    if isinstance(motor, str) or (isinstance(motor, int) and not isinstance(motor, bool)):
        return motor
    raise CommandRejected(f'"motor" must be a role such as "wheel.front_left" or a motor ID, found {short(motor)}')

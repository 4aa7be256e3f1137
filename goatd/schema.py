"""How a configuration field is declared: default, unit, meaning and allowed range, kept beside the field.

Each configuration section is a frozen dataclass that lives next to the code that consumes it (the motor
driver's section in ``drivers/dynamixel/settings.py``, and so on). ``goatd.config`` loads YAML into them using
only what is declared here, so a field's documentation, unit and validation can never disagree.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

_MISSING: Any = dataclasses.MISSING


def setting(
    default: Any = _MISSING,
    *,
    doc: str,
    unit: str = "",
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    choices: Sequence[Any] | None = None,
    pattern: str | None = None,
) -> Any:
    """Declare one configuration field.

    ``default`` omitted makes the key required. ``ge``/``le``/``gt`` bound numbers, ``choices`` lists the only
    accepted values, ``pattern`` is a regular expression a string must match in full. Nested sections default
    to their own defaults when ``default`` is a dataclass *type*.
    """
    meta = {"doc": doc, "unit": unit, "ge": ge, "le": le, "gt": gt, "choices": choices, "pattern": pattern}
    if isinstance(default, type) and dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def exactly_one_field(section: Any, label: str) -> list[tuple[str, str]]:
    """A ``problems()`` for a section that is a choice: exactly one of its fields set (not None), the rest None."""
    given = [f.name for f in dataclasses.fields(section) if getattr(section, f.name) is not None]
    if len(given) == 1:
        return []
    names = ", ".join(f.name for f in dataclasses.fields(section))
    return [(label, f"expected exactly one of {names}, found {given or 'none'}")]

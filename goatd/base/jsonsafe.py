"""JSON for data that may hold non-finite numbers and numpy values: the one encoder goatd writes JSON with, and
the one strict decoder it reads messages and log lines with.

JSON has no NaN or infinity. In goatd a non-finite number means "no valid value" (a sensor gone bad, a metric
with no rows), so it is written as ``null`` rather than refused: a bad reading must never stop telemetry or a log.
numpy scalars and arrays become Python numbers and lists, tuples lists. Mapping keys must be strings (``json``
would silently turn an int key into a string, which does not read back as the same key). Reading is strict the
other way: ``NaN`` and ``Infinity``, which Python's json accepts, are not JSON and are refused, so what goatd
reads it could also have written.

Two writers of the same values. :func:`dumps` (Python's json after a walk) writes every log, report and file:
its text is stable across goatd versions, so a dataset's hash does not change with the encoder.
:func:`dumps_compact` writes what goes out every tick (the daemon's telemetry): orjson, in Rust, 16-18× faster
on a tick's two messages (benchmarks/tick.py), falling back to the walk for whatever orjson refuses, so it
accepts and refuses what :func:`dumps` does (and names the bad value the same way). The two may spell a number
differently (``1e-05`` / ``0.00001``), never its value: both write the shortest text that reads back as the
same double.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any, Final

import orjson

from goatd.base.errors import GoatdError

_ORJSON_OPTIONS: Final = orjson.OPT_PASSTHROUGH_DATACLASS | orjson.OPT_PASSTHROUGH_DATETIME
"""Dataclasses and datetimes go to the hook (and so to the walk, which refuses them), as :func:`dumps` does."""


class NotJsonError(GoatdError, TypeError):
    """A value has no JSON form; ``where`` is its path inside the value (``.key[3]``), ``reason`` what is wrong."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(f"{where}: {reason}" if where else reason)


def plain(value: Any) -> Any:
    """``value`` as JSON-ready data (non-finite numbers None); raises :class:`NotJsonError` naming the path."""
    return _walk(value)


def dumps(value: Any, *, indent: int | None = None, sort_keys: bool = False) -> str:
    """``value`` as JSON text: compact on one line by default, or indented by ``indent``."""
    separators = (",", ":") if indent is None else (",", ": ")
    return json.dumps(
        plain(value), ensure_ascii=False, separators=separators, indent=indent, sort_keys=sort_keys, allow_nan=False
    )


def dumps_compact(value: Any) -> bytes:
    """``value`` as compact JSON, UTF-8 (module docstring: the same values as :func:`dumps`, faster)."""
    try:
        return orjson.dumps(value, default=_numpy_to_plain, option=_ORJSON_OPTIONS)
    except orjson.JSONEncodeError:
        # Non-string keys, big integers, Mappings that are not dicts, sets, lone surrogates...: the walk writes
        # what JSON has and names what it has not; ASCII, so that even a lone surrogate is valid text (escaped).
        return json.dumps(plain(value), separators=(",", ":"), allow_nan=False).encode("ascii")


def _numpy_to_plain(value: Any) -> Any:
    # numpy through tolist(), as the walk does: a float32 is written as the double it is (0.10000000149011612),
    # not as orjson's own numpy path would, as the shortest float32 text (0.1).
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    raise TypeError(type(value).__name__)


def loads(raw: bytes | str) -> Any:
    """Strict JSON text (UTF-8 bytes or str) as Python values; ValueError (UnicodeDecodeError and
    json.JSONDecodeError included) when it is not JSON, ``NaN`` and ``Infinity`` included."""
    text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
    return json.loads(text, parse_constant=_refuse_constant)


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def _walk(value: Any) -> Any:
    # A walk rather than json's default= hook: the hook never sees floats, so it cannot map NaN to null. The path
    # of a bad value is built only on the way out of an error, so the daemon's every-tick messages pay nothing.
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise NotJsonError("", f"key {key!r} is not a string")
            try:
                out[key] = _walk(item)
            except NotJsonError as exc:
                raise NotJsonError(f".{key}{exc.where}", exc.reason) from None
        return out
    if isinstance(value, list | tuple):
        items: list[Any] = []
        for i, item in enumerate(value):
            try:
                items.append(_walk(item))
            except NotJsonError as exc:
                raise NotJsonError(f"[{i}]{exc.where}", exc.reason) from None
        return items
    tolist = getattr(value, "tolist", None)
    if callable(tolist):  # numpy arrays and scalars
        return _walk(tolist())
    raise NotJsonError("", f"{type(value).__name__} is not JSON-serialisable")

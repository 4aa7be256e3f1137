"""goatd.base.jsonsafe: the two writers (dumps for files, dumps_compact for telemetry) write the same values and
refuse the same things; the strict reader refuses what is not JSON."""

from __future__ import annotations

import json
import math
from collections import Counter, OrderedDict
from dataclasses import dataclass
from datetime import datetime
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from goatd.base import jsonsafe
from goatd.base.jsonsafe import NotJsonError

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
_values = st.recursive(
    _scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=4),
        st.tuples(children, children),
        st.dictionaries(st.text(max_size=5), children, max_size=4),
    ),
    max_leaves=25,
)


def _same(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


@settings(max_examples=400, deadline=None)
@given(_values)
def test_both_writers_write_the_same_values(value: Any) -> None:
    compact = jsonsafe.dumps_compact(value)
    assert isinstance(compact, bytes)
    text = compact.decode("utf-8")
    assert "\n" not in text  # one line; and strict JSON, as loads below refuses NaN and Infinity
    assert _same(jsonsafe.loads(compact), jsonsafe.loads(jsonsafe.dumps(value)))
    assert _same(jsonsafe.loads(compact), jsonsafe.plain(value))


def test_numpy_values_are_written_as_the_doubles_they_are() -> None:
    value = {
        "f32": np.float32(0.1),
        "vector": np.array([0.1, np.nan, np.inf], dtype=np.float32),
        "f64": np.float64(-2.5),
        "int": np.int64(7),
        "flag": np.bool_(True),
        "matrix": np.arange(4.0).reshape(2, 2),
    }
    read = jsonsafe.loads(jsonsafe.dumps_compact(value))
    assert read == jsonsafe.loads(jsonsafe.dumps(value))
    assert read["f32"] == float(np.float32(0.1)) != 0.1  # not orjson's shortest float32 text
    assert read["vector"] == [float(np.float32(0.1)), None, None]
    assert read == {
        "f32": read["f32"],
        "vector": read["vector"],
        "f64": -2.5,
        "int": 7,
        "flag": True,
        "matrix": [[0.0, 1.0], [2.0, 3.0]],
    }


def test_what_json_has_but_orjson_refuses_is_still_written() -> None:
    value = {
        "big": 2**70,
        "proxy": MappingProxyType({"a": 1.0}),
        "counter": Counter(x=2),
        "ordered": OrderedDict(b=math.nan),
        "surrogate": "\ud800",
    }
    read = jsonsafe.loads(jsonsafe.dumps_compact(value))
    assert read == {
        "big": 2**70,
        "proxy": {"a": 1.0},
        "counter": {"x": 2},
        "ordered": {"b": None},
        "surrogate": "\ud800",
    }
    jsonsafe.dumps_compact(value).decode("utf-8")  # valid UTF-8: the surrogate is escaped


@dataclass
class _Point:
    x: float


@pytest.mark.parametrize(
    ("value", "where", "reason"),
    [
        ({"a": {1: 2}}, ".a", "key 1 is not a string"),
        ({"a": [0, {1, 2}]}, ".a[1]", "set is not JSON-serialisable"),
        ({"p": _Point(1.0)}, ".p", "_Point is not JSON-serialisable"),
        ({"t": datetime(2026, 1, 1)}, ".t", "datetime is not JSON-serialisable"),
        ([object()], "[0]", "object is not JSON-serialisable"),
    ],
)
def test_both_writers_refuse_the_same_values_and_name_where(value: Any, where: str, reason: str) -> None:
    for write in (jsonsafe.dumps, jsonsafe.dumps_compact):
        with pytest.raises(NotJsonError) as caught:
            write(value)
        assert (caught.value.where, caught.value.reason) == (where, reason)


@pytest.mark.parametrize("text", ["NaN", "[Infinity]", '{"a": -Infinity}', "{", b"\xff"])
def test_the_reader_refuses_what_is_not_json(text: str | bytes) -> None:
    with pytest.raises(ValueError):
        jsonsafe.loads(text)

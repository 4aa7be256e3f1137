"""bench.report_files: the Markdown and strict-JSON pair every experiment writes."""

from __future__ import annotations

import json
import math
from pathlib import Path

from bench.report_files import write_report


def test_writes_the_pair_into_a_new_folder_with_nan_as_null(tmp_path: Path) -> None:
    out = tmp_path / "reports" / "x"
    path = write_report(out, "demo", {"a": math.nan, "b": [1.5]}, "# demo\n", indent=2)
    assert path == out / "demo.md" and path.read_text() == "# demo\n"
    text = (out / "demo.json").read_text()
    assert text.endswith("\n") and "NaN" not in text
    assert json.loads(text) == {"a": None, "b": [1.5]}

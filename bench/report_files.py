"""Where a benchmark's report lands: ``<out>/<stem>.md`` for people, ``<out>/<stem>.json`` for tools.

Every long-running experiment (closed loop, wind-down, live evaluation, fault matrix, soak, tuning) writes the same
pair, so that a reader finds any figure by the experiment's name and a script can diff two runs' JSON.
"""

from __future__ import annotations

from pathlib import Path

from goatd.base import jsonsafe


def write_report(out: Path, stem: str, report: object, text: str, *, indent: int | None = None) -> Path:
    """Write ``text`` (Markdown) and ``report`` (strict JSON, NaN as null) under ``out``, creating it; the
    Markdown file's path."""
    out.mkdir(parents=True, exist_ok=True)
    markdown = out / f"{stem}.md"
    markdown.write_text(text)
    (out / f"{stem}.json").write_text(jsonsafe.dumps(report, indent=indent) + "\n")
    return markdown

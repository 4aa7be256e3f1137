"""``make bench``: run every benchmark in one process and print their Markdown tables."""

from __future__ import annotations

import importlib
import platform
import sys
import time

SUITES = (
    "benchmarks.bus",
    "benchmarks.mti",
    "benchmarks.sim",
    "benchmarks.policy",
    "benchmarks.tick",
    "benchmarks.daemon",
    "benchmarks.bridge",
    "benchmarks.fuzz",
)


def table(rows: list[dict[str, object]]) -> str:
    if not rows:
        return "(no rows)"
    columns = list(rows[0])
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row.get(c, "")) for c in columns) + " |")
    return "\n".join(lines)


def _cell(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"
    return str(value)


def main(argv: list[str]) -> int:
    wanted = [f"benchmarks.{name}" for name in argv] or list(SUITES)
    print(
        f"# goatd benchmarks — {time.strftime('%Y-%m-%d %H:%M')} — {platform.machine()}, "
        f"Python {platform.python_version()}, {platform.processor() or platform.system()}\n"
    )
    for name in wanted:
        module = importlib.import_module(name)
        print(f"## {name}\n")
        doc = (module.__doc__ or "").strip()
        if doc:
            print(doc + "\n")
        print(table(module.run()) + "\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

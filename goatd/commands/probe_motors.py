"""``goatd probe motors``: scan a Dynamixel bus and list every motor in SI units.

Same on a real adapter and on the emulator (``goatd fake motors`` prints the pty path to pass as ``--port``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

from drivers.dynamixel.control_table import MAX_ID
from drivers.dynamixel.settings import SDK_BAUDRATES
from goatd.commands.arguments import motor_ids

_COLUMNS = (
    ("ID", "motor_id", "{}"),
    ("model", "model_number", "{}"),
    ("name", "model_name", "{}"),
    ("firmware", "firmware_version", "{}"),
    ("mode", "operating_mode", "{}"),
    ("torque", "torque_enabled", "{}"),
    ("hardware error", "hardware_error", "{}"),
    ("current A", "current_a", "{:+.3f}"),
    ("velocity rad/s", "velocity_rad_s", "{:+.3f}"),
    ("position rad", "position_rad", "{:+.3f}"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", required=True, help="serial device of the bus, e.g. /dev/dynamixel or /dev/pts/N")
    parser.add_argument("--baud", type=int, default=1_000_000, choices=SDK_BAUDRATES, metavar="B", help="bit/s")
    parser.add_argument("--json", action="store_true", help="one JSON object per motor per line")
    parser.add_argument(
        "--latency-timer-ms",
        type=float,
        default=16.0,
        help="the adapter's USB latency timer; sizes reply timeouts (FTDI default 16; 1 where udev sets it)",
    )
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--ids", type=motor_ids, help="ping only these IDs (comma-separated, e.g. 11,12,21)")
    which.add_argument(
        "--scan-range",
        type=_id_range,
        help="ping every ID in FIRST-LAST (e.g. 0-252) one by one instead of a broadcast ping",
    )


def run(args: argparse.Namespace) -> int:
    from drivers.dynamixel import inventory
    from drivers.dynamixel.link import MotorLink

    link = MotorLink(args.port, args.baud, latency_timer_s=args.latency_timer_ms / 1000.0)
    link.open()
    try:
        found = inventory.find_motors(link, args.ids or args.scan_range)
        reports = [inventory.describe(link, i, model, firmware) for i, (model, firmware) in found.items()]
    finally:
        link.close()
    if not reports:
        print(f"goatd: no motor answered on {args.port} at {args.baud} bit/s", file=sys.stderr)
        return 1
    if args.json:
        for report in reports:
            print(json.dumps(dataclasses.asdict(report)), flush=True)
    else:
        print(_table([dataclasses.asdict(r) for r in reports]))
    return 0


def _table(rows: list[dict[str, Any]]) -> str:
    header = [title for title, _, _ in _COLUMNS] + ["problem"]
    cells = [[_cell(row[key], fmt) for _, key, fmt in _COLUMNS] + [row["problem"] or ""] for row in rows]
    widths = [max(len(str(c)) for c in column) for column in zip(header, *cells, strict=True)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip() for line in [header, *cells]]
    return "\n".join(lines)


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, list | tuple):
        return ", ".join(value) or "none"
    return fmt.format(value)


def _id_range(text: str) -> range:
    first, sep, last = text.partition("-")
    try:
        low, high = int(first), int(last)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a range FIRST-LAST: {text!r}") from None
    if not sep or not 0 <= low <= high <= MAX_ID:
        raise argparse.ArgumentTypeError(f"range must be within 0-{MAX_ID}, FIRST <= LAST: {text!r}")
    return range(low, high + 1)

"""Argument types shared by several subcommands."""

from __future__ import annotations

import argparse

from drivers.dynamixel.control_table import MAX_ID


def motor_ids(text: str) -> tuple[int, ...]:
    """``11,12,21`` → (11, 12, 21): distinct Dynamixel IDs within 0..MAX_ID."""
    try:
        ids = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated motor IDs, got {text!r}") from None
    if not ids or len(set(ids)) != len(ids) or not all(0 <= i <= MAX_ID for i in ids):
        raise argparse.ArgumentTypeError(f"motor IDs must be distinct and within 0..{MAX_ID}, got {text!r}")
    return ids

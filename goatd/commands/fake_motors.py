"""``goatd fake motors``: serve an emulated XM430-W350 bus on a pseudo-terminal until SIGTERM or SIGINT.

The pty path is the first line on stdout, so a script can start this in the background and read where to
point the driver (``motors.port``) or dynamixel-sdk.
"""

from __future__ import annotations

import argparse
import signal
import sys

from goatd.commands.arguments import motor_ids

_DEFAULT_IDS = (11, 12, 13, 14, 21, 22)
_STOP_SIGNALS = {signal.SIGTERM, signal.SIGINT}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--ids",
        type=motor_ids,
        default=_DEFAULT_IDS,
        help="comma-separated motor IDs (default: 11,12,13,14,21,22, the GOAT robot's wheels and winches)",
    )
    parser.add_argument("--baud", type=int, default=1_000_000, help="bit/s the replies are paced at (default 1000000)")
    parser.add_argument(
        "--firmware", type=int, default=46, help="firmware version every motor reports (< 45: no Fast Sync Read)"
    )


def run(args: argparse.Namespace) -> int:
    from drivers.fake.xm430 import FakeXM430Bus

    # Blocked before the serving thread starts, so that it inherits the mask and only sigwait() sees them.
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        with FakeXM430Bus(args.ids, baudrate=args.baud, firmware_version=args.firmware) as bus:
            print(bus.path, flush=True)
            ids = ",".join(str(i) for i in args.ids)
            print(f"goatd: XM430-W350 IDs {ids} at {args.baud} bit/s on {bus.path}", file=sys.stderr, flush=True)
            signal.sigwait(_STOP_SIGNALS)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    return 0

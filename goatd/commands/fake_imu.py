"""``goatd fake imu``: serve an emulated Xsens MTi on a pseudo-terminal until SIGTERM or SIGINT.

The pty path is the first line of stdout, so a script can start this in the background and read where to point
the driver (``goatd probe imu --port "$(head -1 ...)"``).
"""

from __future__ import annotations

import argparse
import signal
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="output rate until reconfigured")
    parser.add_argument("--baud", type=int, default=115200, metavar="B", help="baud rate whose pace is emulated")


def run(args: argparse.Namespace) -> int:
    from drivers.fake.mti import FakeMti

    stop_signals = {signal.SIGINT, signal.SIGTERM}
    # Blocked before the server thread starts, so it inherits the mask and sigwait() alone receives them.
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, stop_signals)
    try:
        with FakeMti(baudrate=args.baud, rate_hz=args.rate) as fake:
            print(fake.path, flush=True)
            print(f"emulating an Xsens MTi at {args.rate:g} Hz, {args.baud} bit/s", file=sys.stderr, flush=True)
            signal.sigwait(stop_signals)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    return 0

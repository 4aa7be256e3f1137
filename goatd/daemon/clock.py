"""The scheduler's time: what time it is, and how the loop waits for a deadline or for the bus thread.

:class:`Clock` is the seam that lets the scheduler run on virtual time in a test (a clock that moves only when the
loop waits, and a bus worker stepped in that time), so that which tick sees a slow bus call finish is decided by
arithmetic rather than by the machine's load. :class:`SystemClock` is the one the daemon runs on.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import time
from typing import Any, Final, Protocol


class Clock(Protocol):
    """Where the loop reads the time and how it waits."""

    def monotonic(self) -> float:
        """Monotonic seconds: the deadlines, the stage times and the IMU's age (ImuSample.t_s is on this clock)."""
        ...

    def unix(self) -> float:
        """Unix seconds, for the messages' ``t``."""
        ...

    async def sleep_until(self, deadline_s: float, wake: asyncio.Future[Any]) -> None:
        """Return at ``deadline_s`` (at once if it is past), or as soon as ``wake`` is done."""
        ...

    async def wait(self, job: concurrent.futures.Future[Any], timeout_s: float) -> bool:
        """Wait for a worker's job at most ``timeout_s``; whether it is done. A job not done is left to finish on
        its own (its outcome is never read)."""
        ...


FINE_WAIT_S: Final = 0.002
"""The last stretch before a deadline, slept in ``time.sleep`` rather than on the loop. asyncio's selector waits in
whole milliseconds rounded up (epoll_wait takes ms), so a loop timer fires late: 0.5-0.7 ms on average, and at
some periods (100 Hz on the 2-core VM) 1.2-1.6 ms late for every tick; 2 ms of margin was early at every rate
from 20 to 200 Hz there (benchmarks/daemon.py's empty loop uses this same wait)."""


class SystemClock:
    """The real clock: ``time.monotonic()`` (asyncio's own loop time) and ``time.time()``; waits on the running
    event loop, so commands and signals are served while the loop waits.

    A deadline is waited for on the loop until :data:`FINE_WAIT_S` before it, then the rest in ``time.sleep`` (the
    kernel's high-resolution timer: ~0.08 ms late): the tick starts on time, and the loop is deaf for at most those
    2 ms (a stop waits them out; commands wait in zenoh's rings anyway; the bus and IMU threads run, as the sleep
    releases the GIL)."""

    def monotonic(self) -> float:
        return time.monotonic()

    def unix(self) -> float:
        return time.time()

    async def sleep_until(self, deadline_s: float, wake: asyncio.Future[Any]) -> None:
        coarse_s = deadline_s - FINE_WAIT_S - time.monotonic()
        if coarse_s > 0.0:
            await asyncio.wait({wake}, timeout=coarse_s)
        if wake.done():
            return
        fine_s = deadline_s - time.monotonic()
        if fine_s > 0.0:
            time.sleep(fine_s)

    async def wait(self, job: concurrent.futures.Future[Any], timeout_s: float) -> bool:
        waiter = asyncio.wrap_future(job)
        # The caller reads the outcome from ``job``, never from this wrapper (nor at all from a job it stopped
        # waiting for): fetch the wrapper's, so that asyncio does not log a failed read as "never retrieved".
        waiter.add_done_callback(_retrieve)
        done, _ = await asyncio.wait({waiter}, timeout=timeout_s)
        return bool(done)


def _retrieve(future: asyncio.Future[Any]) -> None:
    if not future.cancelled():
        future.exception()
